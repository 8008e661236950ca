"""Protocol 2.0 framing: CRC, byte stuffing, and agreement with dynamixel-sdk byte for byte."""

from __future__ import annotations

import os
import select
import tty

import dynamixel_sdk as sdk
import pytest

from openhand_driver import protocol as pr


def test_crc_matches_the_manual_examples():
    # e-manual: PING to ID 1 ends in 19 4E; READ of 4 bytes at 132 from ID 1 ends in 1D 15.
    assert pr.build_packet(1, pr.PING) == bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")
    read = pr.build_packet(1, pr.READ, bytes([0x84, 0x00, 0x04, 0x00]))
    assert read == bytes.fromhex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")


def test_crc_agrees_with_the_sdk_on_arbitrary_data():
    ph = sdk.Protocol2PacketHandler()
    data = bytes(range(256)) * 3
    for n in (0, 1, 7, 100, len(data)):
        assert pr.crc16(data[:n]) == ph.updateCRC(0, list(data[:n]), n)


def test_stuffing_inserts_fd_after_every_header_pattern_and_unstuff_restores():
    payload = bytes([0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD])
    stuffed = pr.stuff(payload)
    assert stuffed == bytes([0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x00,
                             0xFF, 0xFF, 0xFD, 0xFD])
    assert pr.unstuff(stuffed) == payload
    packet = pr.build_packet(5, pr.WRITE, payload[1:])
    assert packet[5] | packet[6] << 8 == len(stuffed) + 2  # LEN counts the stuffed bytes


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    tty.setraw(slave)
    port = sdk.PortHandler(os.ttyname(slave))
    assert port.openPort()
    yield master, port
    port.closePort()
    os.close(master)
    os.close(slave)


def _read_all(fd: int) -> bytes:
    out = b""
    while select.select([fd], [], [], 0.2)[0]:
        out += os.read(fd, 4096)
    return out


def test_our_stuffing_equals_the_sdks_add_stuffing():
    ph = sdk.Protocol2PacketHandler()
    params = bytes([116, 0, 0xFF, 0xFF, 0xFD, 0x00])
    sdk_packet = [0, 0, 0, 0, 7, len(params) + 3, 0, pr.WRITE, *params, 0, 0]
    stuffed = ph.addStuffing(sdk_packet)
    ours = pr.build_packet(7, pr.WRITE, params)
    assert bytes(stuffed[4:-2]) == ours[4:-2]  # ID, LEN (now 10) and stuffed body agree


def test_packets_from_the_sdk_equal_ours_and_parse_back(pty_pair):
    master, port = pty_pair
    ph = sdk.PacketHandler(2.0)
    ph.write4ByteTxOnly(port, 7, 116, 3071)
    ph.syncReadTx(port, 126, 10, [10, 11, 12, 13], 4, False)
    wire = _read_all(master)
    expected = (pr.build_packet(7, pr.WRITE, bytes([116, 0]) + (3071).to_bytes(4, "little"))
                + pr.build_packet(pr.BROADCAST_ID, pr.SYNC_READ, bytes([126, 0, 10, 0,
                                                                        10, 11, 12, 13])))
    assert wire == expected
    parser = pr.PacketParser()
    packets = parser.feed(b"\x00\x13" + wire[:5]) + parser.feed(wire[5:])  # garbage, split
    assert [(p.servo_id, p.instruction, p.crc_ok) for p in packets] == [
        (7, pr.WRITE, True), (pr.BROADCAST_ID, pr.SYNC_READ, True)]
    assert packets[0].params == bytes([116, 0]) + (3071).to_bytes(4, "little")


def test_status_packets_we_build_are_read_by_the_sdk(pty_pair):
    master, port = pty_pair
    ph = sdk.PacketHandler(2.0)
    data = bytes([0xFF, 0xFF, 0xFD, 0x01])  # needs stuffing on the way back too
    os.write(master, pr.build_status(3, pr.ALERT | pr.ERR_DATA_LIMIT, data))
    port.setPacketTimeoutMillis(1000)
    packet, result = ph.rxPacket(port, False)
    assert result == sdk.COMM_SUCCESS
    assert packet[4] == 3 and packet[8] == pr.ALERT | pr.ERR_DATA_LIMIT
    assert bytes(packet[9:13]) == data


def test_parser_flags_a_corrupted_crc():
    packet = bytearray(pr.build_packet(1, pr.PING))
    packet[-1] ^= 0x01
    parser = pr.PacketParser()
    bad, good = parser.feed(bytes(packet) + pr.build_packet(2, pr.PING))
    assert not bad.crc_ok and parser.crc_errors == 1
    assert good.crc_ok and good.servo_id == 2
