"""Dynamixel Protocol 2.0 packets: CRC-16, byte stuffing, building and stream parsing.

A packet on the wire is `FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L CRC_H` with
LEN = len(params) + 3 (instruction + CRC) counted after stuffing. Inside the instruction and
parameter bytes every `FF FF FD` is followed by an extra `FD`. Status packets carry
INST = 0x55 and put the error byte first in their parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE

PING = 0x01
READ = 0x02
WRITE = 0x03
REBOOT = 0x08
STATUS = 0x55
SYNC_READ = 0x82
SYNC_WRITE = 0x83

# Status error byte: bit 7 flags a latched hardware error; the low 7 bits say why an
# instruction failed.
ALERT = 0x80
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """CRC-16 of Protocol 2.0 (polynomial 0x8005, initial value 0, not reflected)."""
    crc = 0
    for byte in data:
        crc = ((crc << 8) ^ _TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(payload: bytes) -> bytes:
    """Insert an `FD` after every `FF FF FD` run of instruction + parameter bytes."""
    out = bytearray()
    for byte in payload:
        out.append(byte)
        if byte == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes) -> bytes:
    """Remove the `FD` that stuffing inserted after each `FF FF FD`."""
    out = bytearray()
    i = 0
    while i < len(payload):
        out.append(payload[i])
        if payload[i] == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            i += 1  # skip the stuffed FD
        i += 1
    return bytes(out)


def build_packet(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete wire packet (stuffed, with CRC) for one instruction or status."""
    body = stuff(bytes([instruction]) + bytes(params))
    length = len(body) + 2
    head = HEADER + bytes([servo_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def build_status(servo_id: int, error: int, data: bytes = b"") -> bytes:
    """A status packet (INST 0x55) with its error byte and returned data."""
    return build_packet(servo_id, STATUS, bytes([error]) + bytes(data))


@dataclass(frozen=True)
class Packet:
    """One received packet, unstuffed. `params` excludes the instruction byte."""

    servo_id: int
    instruction: int
    params: bytes
    crc_ok: bool = True


class PacketParser:
    """Splits a byte stream into packets, dropping garbage before a header.

    `feed(data)` returns the complete packets found so far; a packet whose CRC does not match
    comes back with `crc_ok=False` (and counts in `crc_errors`).
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self.crc_errors = 0

    def feed(self, data: bytes) -> list[Packet]:
        self._buffer.extend(data)
        packets = []
        while True:
            start = self._buffer.find(HEADER[:3])
            if start < 0:
                del self._buffer[:-2]  # keep a possible partial header
                return packets
            del self._buffer[:start]
            if len(self._buffer) < 7:
                return packets
            length = self._buffer[5] | self._buffer[6] << 8
            if self._buffer[3] != 0 or length < 3:
                del self._buffer[:3]
                continue
            end = 7 + length
            if len(self._buffer) < end:
                return packets
            raw = bytes(self._buffer[:end])
            del self._buffer[:end]
            crc_ok = crc16(raw[:-2]) == (raw[-2] | raw[-1] << 8)
            self.crc_errors += not crc_ok
            body = unstuff(raw[7:-2])
            packets.append(Packet(raw[4], body[0], body[1:], crc_ok))
