"""An emulated Dynamixel Protocol 2.0 bus of XM430-W350 servos on a pseudo-terminal.

The emulator owns the master side of a pty; any serial client (dynamixel-sdk's PortHandler, or
the `DynamixelBus` of this package) opens the slave path like a USB adapter. It answers PING,
READ, WRITE, SYNC_READ, SYNC_WRITE and REBOOT, unicast and broadcast, byte for byte.

Run it in-process (`EmulatedBus(ids).start()`, a daemon thread) or as its own process:
`python -m openhand_driver.emulated_bus --ids 10 11 12 13` prints the pty path and serves until
SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import signal
import sys
import threading
import time
import tty
from collections import Counter
from collections.abc import Callable, Iterable

from openhand_driver import control_table as ct
from openhand_driver import protocol as pr
from openhand_driver.emulated_servo import EmulatedServo, ServoFaults


class EmulatedBus:
    """N emulated servos behind one pty. Use `path` as the serial port; `servo(id)` to inspect
    registers and inject faults (hold `lock` for multi-step changes)."""

    def __init__(self, ids: Iterable[int], clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self.servos = {i: EmulatedServo(i) for i in ids}
        self.lock = threading.RLock()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self._fds: tuple[int, ...] = (self._master, self._slave)
        self._parser = pr.PacketParser()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.received: Counter[tuple[int, int]] = Counter()  # (servo id, instruction) -> packets

    def servo(self, servo_id: int) -> EmulatedServo:
        return self.servos[servo_id]

    def register(self, servo_id: int, item: ct.Item) -> int:
        """Present value of one control table item (dynamics advanced to now)."""
        with self.lock:
            servo = self.servos[servo_id]
            servo.advance(self._clock())
            return servo.get(item)

    def latch_error(self, servo_id: int, bits: int) -> None:
        """Inject a hardware error (Hardware Error Status bits) into one servo."""
        with self.lock:
            self.servos[servo_id].latch_error(bits, self._clock())

    def start(self) -> EmulatedBus:
        self._thread = threading.Thread(target=self.serve, name="emulated-bus", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and close the pty (to a client, like unplugging the adapter)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        fds, self._fds = self._fds, ()
        for fd in fds:
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> EmulatedBus:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def clear_faults(self) -> None:
        """Remove every injected fault (not latched hardware errors: those need a REBOOT)."""
        with self.lock:
            for servo in self.servos.values():
                servo.faults = ServoFaults()
                servo.load, servo.obstacle = 0.0, None

    def serve(self) -> None:
        """Answer instruction packets until `close()`."""
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.02)
            if not ready:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:  # the slave side closed under us
                return
            for packet in self._parser.feed(data):
                with self.lock:
                    replies = self.handle(packet)
                for servo_id, reply in replies:
                    self._send(servo_id, reply)

    def _send(self, servo_id: int, reply: bytes) -> None:
        servo = self.servos[servo_id]
        with self.lock:
            faults = servo.faults
            if faults.drop_replies:
                faults.drop_replies -= faults.drop_replies > 0
                return
            if faults.corrupt_replies:
                faults.corrupt_replies -= faults.corrupt_replies > 0
                reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
            delay = faults.reply_delay + servo.table[9] * 2e-6
        if delay > 0:
            time.sleep(delay)
        os.write(self._master, reply)

    def handle(self, packet: pr.Packet) -> list[tuple[int, bytes]]:
        """Apply one instruction packet; return the (servo id, status packet) replies in order."""
        self.received[packet.servo_id, packet.instruction] += 1
        now = self._clock()
        if packet.servo_id == pr.BROADCAST_ID:
            targets = [s for s in self.servos.values() if not s.faults.vanished]
        else:
            servo = self.servos.get(packet.servo_id)
            targets = [servo] if servo is not None and not servo.faults.vanished else []
        for servo in targets:
            servo.touch(now)
        if not packet.crc_ok:
            if packet.servo_id == pr.BROADCAST_ID or not targets:
                return []
            return [(targets[0].servo_id, pr.build_status(
                targets[0].servo_id, targets[0].status_error(pr.ERR_CRC)))]
        inst, params = packet.instruction, packet.params
        if inst == pr.SYNC_WRITE:
            self._sync_write(params, now)
            return []
        if inst == pr.SYNC_READ:
            return self._sync_read(params, now)
        replies = []
        for servo in targets:
            status = self._unicast(servo, inst, params, now)
            if packet.servo_id != pr.BROADCAST_ID or inst == pr.PING:
                replies.append((servo.servo_id, status))
        return replies

    def _unicast(self, servo: EmulatedServo, inst: int, params: bytes, now: float) -> bytes:
        sid = servo.servo_id
        if inst == pr.PING:
            model = servo.table[0:2]
            return pr.build_status(sid, servo.status_error(), model + servo.table[6:7])
        if inst == pr.READ and len(params) == 4:
            address, length = _word(params, 0), _word(params, 2)
            code, data = servo.read(address, length, now)
            return pr.build_status(sid, servo.status_error(code), data)
        if inst == pr.WRITE and len(params) >= 3:
            code = servo.write(_word(params, 0), params[2:], now)
            return pr.build_status(sid, servo.status_error(code))
        if inst == pr.REBOOT:
            status = pr.build_status(sid, servo.status_error())
            servo.reboot(now)
            return status
        if inst in (pr.READ, pr.WRITE):
            return pr.build_status(sid, servo.status_error(pr.ERR_DATA_LENGTH))
        return pr.build_status(sid, servo.status_error(pr.ERR_INSTRUCTION))

    def _sync_read(self, params: bytes, now: float) -> list[tuple[int, bytes]]:
        if len(params) < 5:
            return []
        address, length = _word(params, 0), _word(params, 2)
        replies = []
        for sid in params[4:]:
            servo = self.servos.get(sid)
            if servo is None or servo.faults.vanished:
                continue
            code, data = servo.read(address, length, now)
            replies.append((sid, pr.build_status(sid, servo.status_error(code), data)))
        return replies

    def _sync_write(self, params: bytes, now: float) -> None:
        if len(params) < 4:
            return
        address, length = _word(params, 0), _word(params, 2)
        chunk = 1 + length
        for start in range(4, len(params) - chunk + 1, chunk):
            servo = self.servos.get(params[start])
            if servo is not None and not servo.faults.vanished:
                servo.write(address, params[start + 1:start + chunk], now)


def _word(data: bytes, offset: int) -> int:
    return data[offset] | data[offset + 1] << 8


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ids", type=int, nargs="+", default=[10, 11, 12, 13],
                        help="servo IDs on the bus")
    parser.add_argument("--link", default="", help="also make a symlink to the pty at this path")
    args = parser.parse_args(argv)
    bus = EmulatedBus(args.ids)
    if args.link:
        if os.path.islink(args.link):
            os.unlink(args.link)
        os.symlink(bus.path, args.link)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    bus.start()
    print(bus.path, flush=True)
    print(f"emulating XM430-W350 ids {args.ids} on {bus.path}", file=sys.stderr, flush=True)
    stop.wait()
    bus.close()
    if args.link and os.path.islink(args.link):
        os.unlink(args.link)


if __name__ == "__main__":
    main()
