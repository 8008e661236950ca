"""`DynamixelBus`: Protocol 2.0 transactions over dynamixel-sdk, with faults returned as values.

Every unicast transaction is retried up to `retries` extra times; what still fails comes back as
a `Fault`. One control cycle is one SYNC_READ of the 10-byte present current/velocity/position
block plus one SYNC_WRITE of goal positions. A servo that stops answering is marked missing,
left out of the sync read (so the others keep their cycle time) and probed with one PING
(no retries) after `first_probe` s, then at doubling intervals up to `probe_interval` s, so a
passing glitch costs a few cycles and a vanished servo one ping timeout per `probe_interval`.
"""

from __future__ import annotations

import contextlib
import select
import termios
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import dynamixel_sdk as sdk

from openhand_driver import control_table as ct
from openhand_driver.faults import Fault, FaultKind

ALERT = 0x80
PORT_ERRORS = (OSError, termios.error)  # pyserial's SerialException is an OSError


class Port(sdk.PortHandler):
    """dynamixel-sdk's port with the reply timeout's margin as a parameter: a reply is awaited
    for its bytes' transfer time + 2 x `latency_ms` + 2 ms. The SDK assumes 16 ms, the FTDI
    adapter's default latency timer; with the timer at 1 ms (docs/hardware.md) a few ms do."""

    def __init__(self, path: str, latency_ms: float = 16.0) -> None:
        super().__init__(path)
        self.latency_ms = latency_ms

    def setPacketTimeout(self, packet_length: int) -> None:
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = (self.tx_time_per_byte * packet_length + 2.0 * self.latency_ms
                               + 2.0)


@dataclass(frozen=True)
class Reading:
    """One servo's present values in raw units, and whether its Alert bit was set."""

    position: int  # counts
    velocity: int  # 0.229 rpm units
    current: int  # 2.69 mA units
    alert: bool


@dataclass(frozen=True)
class Health:
    """Slow-changing status of one servo."""

    hardware_error: int  # Hardware Error Status bits
    voltage: float  # V
    temperature: int  # deg C


@dataclass(frozen=True)
class ServoSetup:
    """EEPROM and watchdog settings written with torque off."""

    operating_mode: int = ct.MODE_POSITION
    current_limit: int = 1193  # current units
    position_limits: tuple[int, int] | None = None  # (min, max) counts, position mode only
    return_delay: int = 0  # 2 us units
    watchdog: int = 0  # 20 ms units; 0 disables


class DynamixelBus:
    """One serial port with Dynamixel servos on it (device path or pty path)."""

    def __init__(self, port: str, baud: int = 1_000_000, retries: int = 2,
                 probe_interval: float = 1.0, first_probe: float = 0.05,
                 latency_ms: float = 16.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.port_name = port
        self.baud = baud
        self.retries = retries
        self.probe_interval = probe_interval  # s, longest wait between probes of a missing servo
        self.first_probe = first_probe  # s from marking a servo missing to its first probe
        self._clock = clock
        self._port = Port(port, latency_ms)
        self._ph = sdk.PacketHandler(2.0)
        self._lock = threading.RLock()
        self._missing: dict[int, tuple[float, float]] = {}  # id -> (next probe, interval) s
        self.is_open = False

    def open(self) -> None:
        """Open the port; raises OSError (e.g. no such device) or ValueError (bad baud)."""
        try:
            opened = self._port.openPort()
        except Exception as exc:  # pyserial raises SerialException (an OSError subclass)
            raise OSError(f"cannot open {self.port_name}: {exc}") from exc
        if not opened or not self._port.setBaudRate(self.baud):
            raise ValueError(f"baud rate {self.baud} not supported on {self.port_name}")
        self.is_open = True

    def close(self) -> None:
        with self._lock:
            if self.is_open:
                self.is_open = False
                with contextlib.suppress(*PORT_ERRORS):
                    self._port.closePort()

    def __enter__(self) -> DynamixelBus:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def missing(self) -> set[int]:
        """IDs currently left out of cycles for not answering."""
        return set(self._missing)

    # -- single transactions -----------------------------------------------------------

    def _fault(self, servo_id: int, result: int, error: int) -> Fault | None:
        if result == sdk.COMM_RX_TIMEOUT:
            return Fault(FaultKind.TIMEOUT, servo_id)
        if result != sdk.COMM_SUCCESS:
            kind = FaultKind.CORRUPT if result == sdk.COMM_RX_CORRUPT else FaultKind.PORT
            return Fault(kind, servo_id, self._ph.getTxRxResult(result))
        if error & ~ALERT:
            return Fault(FaultKind.REJECTED, servo_id, self._ph.getRxPacketError(error & ~ALERT))
        return None

    def _transact(self, servo_id: int, call: Callable[..., tuple], *args: object,
                  retry: bool = True
                  ) -> tuple[object, int, Fault | None]:
        """Run an SDK call `(port, id, *args) -> (..., result, error)`, with `retries` more
        attempts if `retry`."""
        fault = None
        for _ in range(self.retries + 1 if retry else 1):
            try:
                with self._lock:
                    self._port.is_using = False  # a transaction cut short (signal) leaves it set
                    *value, result, error = call(self._port, servo_id, *args)
            except PORT_ERRORS as exc:  # adapter unplugged, port closed
                return None, 0, Fault(FaultKind.PORT, servo_id, str(exc))
            fault = self._fault(servo_id, result, error)
            if fault is None or fault.kind is FaultKind.REJECTED:
                break
        if fault is None or fault.kind is FaultKind.REJECTED:
            self._missing.pop(servo_id, None)
        return (value[0] if value else None), error, fault

    def ping(self, servo_id: int, model: int = ct.XM430_W350_MODEL, retry: bool = True
             ) -> Fault | None:
        """PING and check the model number."""
        found, _, fault = self._transact(servo_id, self._ph.ping, retry=retry)
        if fault is None and found != model:
            return Fault(FaultKind.WRONG_MODEL, servo_id, f"model {found}, expected {model}")
        return fault

    def read(self, servo_id: int, item: ct.Item) -> tuple[int | None, Fault | None]:
        """READ one control table item; (value, None) or (None, fault)."""
        data, _, fault = self._transact(servo_id, self._read_bytes, item.address, item.size)
        return (None, fault) if fault else (item.decode(bytes(data)), None)

    def _read_bytes(self, port: sdk.PortHandler, servo_id: int, address: int, size: int
                    ) -> tuple[list[int], int, int]:
        return self._ph.readTxRx(port, servo_id, address, size)

    def write(self, servo_id: int, item: ct.Item, value: int) -> Fault | None:
        """WRITE one control table item and check the servo accepted it."""
        _, _, fault = self._transact(servo_id, self._write_bytes, item.address,
                                     list(item.encode(value)))
        return fault

    def _write_bytes(self, port: sdk.PortHandler, servo_id: int, address: int, data: list[int]
                     ) -> tuple[None, int, int]:
        return None, *self._ph.writeTxRx(port, servo_id, address, len(data), data)

    def set_torque(self, servo_id: int, on: bool) -> Fault | None:
        """Torque Enable; a refused torque-on caused by a latched hardware error comes back as
        a HARDWARE fault naming the error."""
        fault = self.write(servo_id, ct.TORQUE_ENABLE, int(on))
        if on and fault is not None and fault.kind is FaultKind.REJECTED:
            bits, _ = self.read(servo_id, ct.HARDWARE_ERROR_STATUS)
            if bits:
                return Fault(FaultKind.HARDWARE, servo_id,
                             f"torque on refused: {ct.describe_hardware_error(bits)}")
        return fault

    def reboot(self, servo_id: int) -> Fault | None:
        """REBOOT: clears a latched hardware error; the servo comes back with torque off."""
        _, _, fault = self._transact(servo_id, self._reboot)
        return fault

    def _reboot(self, port: sdk.PortHandler, servo_id: int) -> tuple[None, int, int]:
        return None, *self._ph.reboot(port, servo_id)

    def read_health(self, servo_id: int) -> tuple[Health | None, Fault | None]:
        """Hardware Error Status, input voltage and temperature (two READs)."""
        bits, fault = self.read(servo_id, ct.HARDWARE_ERROR_STATUS)
        if fault:
            return None, fault
        data, _, fault = self._transact(servo_id, self._read_bytes,
                                        ct.PRESENT_INPUT_VOLTAGE.address, 3)
        if fault:
            return None, fault
        return Health(bits, (data[0] | data[1] << 8) / 10.0, data[2]), None

    def configure(self, servo_id: int, setup: ServoSetup) -> list[Fault]:
        """Torque off, then the EEPROM settings, then the bus watchdog (cleared first)."""
        writes = [(ct.TORQUE_ENABLE, 0), (ct.RETURN_DELAY_TIME, setup.return_delay),
                  (ct.OPERATING_MODE, setup.operating_mode),
                  (ct.CURRENT_LIMIT, setup.current_limit)]
        if setup.position_limits is not None:
            writes += [(ct.MIN_POSITION_LIMIT, setup.position_limits[0]),
                       (ct.MAX_POSITION_LIMIT, setup.position_limits[1])]
        faults = []
        for item, value in writes:
            fault = self.write(servo_id, item, value)
            if fault:
                faults.append(fault)
                if fault.kind is not FaultKind.REJECTED:
                    return faults
        fault = self.rearm_watchdog(servo_id, setup.watchdog)
        return [*faults, fault] if fault else faults

    def rearm_watchdog(self, servo_id: int, units: int) -> Fault | None:
        """Bus Watchdog := 0 (clears an expired one, which blocks goal writes), then `units`
        (20 ms each; 0 leaves it off)."""
        return self.write(servo_id, ct.BUS_WATCHDOG, 0) or (
            self.write(servo_id, ct.BUS_WATCHDOG, units) if units else None)

    def estop(self) -> None:
        """Broadcast Torque Enable = 0 to every servo (no replies; sent twice)."""
        with self._lock, contextlib.suppress(*PORT_ERRORS):  # nothing to do without a port
            self._port.is_using = False
            for _ in range(2):
                self._ph.write1ByteTxOnly(self._port, sdk.BROADCAST_ID,
                                          ct.TORQUE_ENABLE.address, 0)

    # -- the control cycle -----------------------------------------------------------------

    def read_states(self, ids: list[int]) -> dict[int, Reading | Fault]:
        """SYNC_READ the present current/velocity/position block of `ids`.

        Servos whose reply is lost or corrupt are read again one by one; those that still do
        not answer are marked missing and get a `MISSING` fault without costing the others a
        timeout every cycle.
        """
        now = self._clock()
        out: dict[int, Reading | Fault] = {}
        active = [i for i in ids if i not in self._missing]
        for sid in ids:
            if sid in self._missing and now >= self._missing[sid][0]:
                if self.ping(sid, retry=False) is None:
                    active.append(sid)
                else:
                    self._mark_missing(sid, now)
            if sid in self._missing:
                out[sid] = Fault(FaultKind.MISSING, sid, "not answering")
        try:
            replies = self._sync_read(active) if active else {}
        except PORT_ERRORS:  # the single reads below report it per servo
            replies = {}
        for sid in active:
            packet = replies.get(sid)
            if packet is None:
                data, error, fault = self._transact(sid, self._read_bytes,
                                                    ct.STATE_BLOCK_ADDRESS, ct.STATE_BLOCK_SIZE)
                if fault:
                    self._mark_missing(sid, now)
                    out[sid] = Fault(FaultKind.MISSING, sid, "not answering")
                    continue
                packet = (bytes(data), error)
            out[sid] = _decode_state(*packet)
        return {sid: out[sid] for sid in ids}

    def _mark_missing(self, servo_id: int, now: float) -> None:
        """Leave a servo out of cycles until its next probe (intervals double)."""
        interval = self._missing.get(servo_id, (0.0, self.first_probe / 2))[1] * 2
        interval = min(interval, max(self.probe_interval, self.first_probe))
        self._missing[servo_id] = (now + interval, interval)

    def _sync_read(self, ids: list[int]) -> dict[int, tuple[bytes, int]]:
        """One SYNC_READ; collects the status packets that arrive, by ID (data, error byte)."""
        size = ct.STATE_BLOCK_SIZE
        got: dict[int, tuple[bytes, int]] = {}
        with self._lock:
            self._port.is_using = False
            result = self._ph.syncReadTx(self._port, ct.STATE_BLOCK_ADDRESS, size, ids,
                                         len(ids), False)
            if result != sdk.COMM_SUCCESS:
                self._port.is_using = False
                return got
            while len(got) < len(ids):
                self._wait_readable()
                packet, result = self._ph.rxPacket(self._port, False)
                if result == sdk.COMM_RX_CORRUPT:
                    continue
                if result != sdk.COMM_SUCCESS:
                    break
                sid, error = packet[4], packet[8]
                if sid in ids and len(packet) >= 11 + size:
                    got[sid] = (bytes(packet[9:9 + size]), error)
            self._port.is_using = False
        return got

    def _wait_readable(self) -> None:
        """Sleep until the port has bytes or the SDK's packet timeout is up (the SDK's own
        receive loop polls without sleeping, which costs a core while waiting)."""
        if self._port.ser.in_waiting:
            return
        remaining_ms = self._port.packet_timeout - self._port.getTimeSinceStart()
        select.select([self._port.ser.fileno()], [], [], max(0.0, remaining_ms / 1000.0))

    def write_goals(self, goals: dict[int, int], item: ct.Item = ct.GOAL_POSITION) -> bool:
        """SYNC_WRITE goal values (counts) to several servos; no replies to check (False when
        the port failed)."""
        group = sdk.GroupSyncWrite(self._port, self._ph, item.address, item.size)
        for sid, value in goals.items():
            if sid not in self._missing:
                group.addParam(sid, list(item.encode(value)))
        if not group.data_dict:
            return True
        try:
            with self._lock:
                self._port.is_using = False
                return group.txPacket() == sdk.COMM_SUCCESS
        except PORT_ERRORS:
            return False


def _decode_state(data: bytes, error: int) -> Reading:
    return Reading(
        position=ct.PRESENT_POSITION.decode(data[6:10]),
        velocity=ct.PRESENT_VELOCITY.decode(data[2:6]),
        current=ct.PRESENT_CURRENT.decode(data[0:2]),
        alert=bool(error & ALERT),
    )
