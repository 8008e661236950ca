"""One emulated XM430-W350: its control table, access rules, motor dynamics and injected faults.

Dynamics (advanced lazily to the time of each access, in steps of at most 2 ms): with torque on
the position follows the goal as a first-order lag (time constant `tau`) with the speed capped
at the profile velocity (or the no-load speed); an obstacle stops it at a given position, and
then the current rises with the remaining position error up to the current limit. With torque
off the shaft only moves when something turns it from outside (`external_velocity`).
With `external_plant` set, an outside physics model (the hardware twin, mopac_ros.sim.twin)
moves the shaft instead: it sets `position`, `velocity` and `current`, and `advance` only runs
the Bus Watchdog and publishes the present values; the control table rules stay the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from openhand_driver import control_table as ct
from openhand_driver import protocol as pr

COUNTS_PER_REV = 4096
VELOCITY_UNIT = 0.229 / 60.0 * COUNTS_PER_REV  # counts/s per Present Velocity unit
NO_LOAD_SPEED = 200  # velocity units (~46 rpm at 12 V)
CURRENT_PER_VELOCITY = 0.3  # current units per velocity unit while moving freely
CURRENT_PER_ERROR = 4.0  # current units per count of position error while blocked
_READ_ONLY = {0, 1, 2, 3, 4, 5, 6, 69, 70, 120, 121}
_WRITABLE_END = ct.MOVING.address  # Moving and the present values are read-only


@dataclass
class ServoFaults:
    """Faults injected into one servo; counts of -1 mean 'until cleared'."""

    vanished: bool = False
    drop_replies: int = 0
    corrupt_replies: int = 0
    reply_delay: float = 0.0  # s


@dataclass
class EmulatedServo:
    """An XM430-W350 control table with the rules of the real servo."""

    servo_id: int
    tau: float = 0.05  # s, time constant of the position response
    position: float = 2048.0  # counts, unwrapped shaft angle
    velocity: float = 0.0  # counts/s
    current: float = 0.0  # current units
    load: float = 0.0  # current units added by an external load
    obstacle: float | None = None  # counts; the shaft cannot pass it (it can back away from it)
    external_velocity: float = 0.0  # counts/s imposed from outside while torque is off
    faults: ServoFaults = field(default_factory=ServoFaults)
    external_plant: bool = False  # an outside physics model moves the shaft (no motor model)
    goal_history: list[int] = field(default_factory=list)
    table: bytearray = field(default_factory=lambda: bytearray(ct.TABLE_SIZE))
    _last_time: float | None = None
    _last_contact: float | None = None
    _obstacle_side: float = 0.0  # which side of the obstacle the shaft came from (-1, +1; 0: on it)

    def __post_init__(self) -> None:
        self.factory_defaults()

    def factory_defaults(self) -> None:
        """Power-on contents of the control table."""
        self._set(ct.MODEL_NUMBER, ct.XM430_W350_MODEL)
        self._set(ct.FIRMWARE_VERSION, 48)
        self._set(ct.ID, self.servo_id)
        self._set(ct.BAUD_RATE, 3)  # 1 Mbps
        self._set(ct.RETURN_DELAY_TIME, 250)
        self._set(ct.OPERATING_MODE, ct.MODE_POSITION)
        self._set(ct.CURRENT_LIMIT, 1193)
        self._set(ct.MAX_POSITION_LIMIT, 4095)
        self._set(ct.MIN_POSITION_LIMIT, 0)
        self._set(ct.SHUTDOWN, 0x34)
        self._set(ct.PRESENT_INPUT_VOLTAGE, 120)
        self._set(ct.PRESENT_TEMPERATURE, 32)
        self._ram_defaults()

    def _ram_defaults(self) -> None:
        self.table[ct.EEPROM_END:] = bytes(ct.TABLE_SIZE - ct.EEPROM_END)
        self._set(ct.PRESENT_INPUT_VOLTAGE, 120)
        self._set(ct.PRESENT_TEMPERATURE, 32)
        if self.get(ct.OPERATING_MODE) != ct.MODE_EXTENDED_POSITION:
            self.position %= COUNTS_PER_REV
        self._set(ct.GOAL_POSITION, round(self.position))
        self._publish_present()

    def get(self, item: ct.Item) -> int:
        """Value of one control table item (no dynamics update)."""
        return item.decode(self.table[item.address:item.address + item.size])

    def _set(self, item: ct.Item, value: int) -> None:
        self.table[item.address:item.address + item.size] = item.encode(value)

    @property
    def torque_on(self) -> bool:
        return self.table[ct.TORQUE_ENABLE.address] == 1

    @property
    def hardware_error(self) -> int:
        return self.table[ct.HARDWARE_ERROR_STATUS.address]

    def status_error(self, code: int = 0) -> int:
        """Error byte of a status packet: the code plus the Alert bit if an error is latched."""
        return code | (pr.ALERT if self.hardware_error else 0)

    # -- instructions --------------------------------------------------------------------

    def read(self, address: int, length: int, now: float) -> tuple[int, bytes]:
        """READ: (error code, data)."""
        self.advance(now)
        if address + length > ct.TABLE_SIZE or length == 0:
            return pr.ERR_ACCESS, b""
        return 0, bytes(self.table[address:address + length])

    def write(self, address: int, data: bytes, now: float) -> int:
        """WRITE with the servo's checks; returns the error code (0 = written)."""
        self.advance(now)
        end = address + len(data)
        if not data or end > _WRITABLE_END or any(a in _READ_ONLY for a in range(address, end)):
            return pr.ERR_ACCESS
        if address < ct.EEPROM_END and self.torque_on:
            return pr.ERR_ACCESS
        new = self.table[:]
        new[address:end] = data
        goal = ct.GOAL_POSITION
        touches_goal = address < goal.address + goal.size and end > goal.address
        if touches_goal:
            value = goal.decode(new[goal.address:goal.address + goal.size])
            self.goal_history.append(value)
            if self.get(ct.BUS_WATCHDOG) == -1:
                return pr.ERR_DATA_RANGE
            if self.get(ct.OPERATING_MODE) == ct.MODE_POSITION and not (
                self.get(ct.MIN_POSITION_LIMIT) <= value <= self.get(ct.MAX_POSITION_LIMIT)
            ):
                return pr.ERR_DATA_LIMIT
        torque_addr = ct.TORQUE_ENABLE.address
        if address <= torque_addr < end and new[torque_addr] not in (0, 1):
            return pr.ERR_DATA_RANGE
        if address <= torque_addr < end and new[torque_addr] == 1 and self.hardware_error:
            return pr.ERR_RESULT_FAIL
        if not self.torque_on and new[torque_addr] == 1 and (
                self.get(ct.OPERATING_MODE) != ct.MODE_EXTENDED_POSITION):
            self.position %= COUNTS_PER_REV
        self.table[:] = new
        return 0

    def reboot(self, now: float) -> None:
        """REBOOT: clears latched errors; RAM (torque, goal, watchdog) back to defaults."""
        self.advance(now)
        self.velocity = 0.0
        self._ram_defaults()

    def latch_error(self, bits: int, now: float) -> None:
        """Latch Hardware Error Status bits; errors named in Shutdown switch torque off."""
        self.advance(now)
        self.table[ct.HARDWARE_ERROR_STATUS.address] |= bits
        if bits & self.get(ct.SHUTDOWN):
            self.table[ct.TORQUE_ENABLE.address] = 0

    def touch(self, now: float) -> None:
        """An instruction reached this servo: refreshes the bus watchdog."""
        self.advance(now)
        self._last_contact = now

    # -- dynamics ------------------------------------------------------------------------

    def advance(self, now: float) -> None:
        """Integrate the motor model up to time `now` (s, monotonic)."""
        if self._last_time is None:
            self._last_time = self._last_contact = now
        self._check_watchdog(now)
        remaining = 0.0 if self.external_plant else now - self._last_time
        while remaining > 1e-9:
            dt = min(remaining, 0.002)
            self._step(dt)
            remaining -= dt
        self._last_time = now
        self._publish_present()

    def _check_watchdog(self, now: float) -> None:
        units = self.get(ct.BUS_WATCHDOG)
        if units > 0 and self.torque_on and now - self._last_contact > units * 0.020:
            self._set(ct.BUS_WATCHDOG, -1)
            self._set(ct.GOAL_POSITION, round(self.position))

    def _step(self, dt: float) -> None:
        limit = self.get(ct.CURRENT_LIMIT)
        if not self.torque_on:
            self.velocity = self.external_velocity
            self.position += self.velocity * dt
            self.current = 0.0
            return
        goal = self.get(ct.GOAL_POSITION)
        profile = self.get(ct.PROFILE_VELOCITY) or NO_LOAD_SPEED
        max_step = min(profile, NO_LOAD_SPEED) * VELOCITY_UNIT * dt
        step = (goal - self.position) * (1.0 - math.exp(-dt / self.tau))
        target = self.position + max(-max_step, min(max_step, step))
        if self.obstacle is not None and self.position != self.obstacle:
            self._obstacle_side = math.copysign(1.0, self.position - self.obstacle)
        blocked = self.obstacle is not None and (
            (self.position <= self.obstacle < target) or (target < self.obstacle <= self.position))
        if blocked and self.position == self.obstacle \
                and self._obstacle_side * (target - self.position) > 0:
            blocked = False  # backing away the way it came
        if blocked:
            target = self.obstacle
        self.velocity = (target - self.position) / dt
        self.position = target
        if blocked or (self.obstacle is not None and self.position == self.obstacle):
            demand = CURRENT_PER_ERROR * (goal - self.position)
        else:
            demand = CURRENT_PER_VELOCITY * self.velocity / VELOCITY_UNIT
        self.current = max(-limit, min(limit, demand + self.load))

    def _publish_present(self) -> None:
        counts = round(self.position)
        if self.get(ct.OPERATING_MODE) != ct.MODE_EXTENDED_POSITION:
            counts %= COUNTS_PER_REV
        self._set(ct.PRESENT_POSITION, counts)
        self._set(ct.PRESENT_VELOCITY, round(self.velocity / VELOCITY_UNIT))
        self._set(ct.PRESENT_CURRENT, round(self.current))
        moving = abs(self.velocity) > VELOCITY_UNIT
        self.table[ct.MOVING.address] = int(moving)
