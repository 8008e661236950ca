"""The valve as a torque-disabled Dynamixel read as a multi-turn encoder, and its homing.

`read(now)` does one bus cycle: the 10-byte present block, unwrapped with the reported velocity
(see `unwrap`). Homing runs inside the same cycles: `request_home` engages torque with the goal
at the start angle (within one turn, the servo's position mode), each `read` checks arrival or
the deadline, then torque goes off again and the turn count restarts, so the published angle
is the start angle's single-turn equivalent.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

from openhand_driver import control_table as ct
from openhand_driver.bus import DynamixelBus, ServoSetup
from openhand_driver.faults import Fault
from openhand_driver.motors import COUNTS_PER_REV, Motor, amps_to_current_units
from openhand_driver.unwrap import Unwrapper
from ros_support.report import ERROR, OK, WARN, StatusReport

COUNTS_S_PER_VELOCITY_UNIT = 0.229 / 60.0 * COUNTS_PER_REV
DEFAULT_VALVE = Motor("valve", servo_id=1)
"""The valve servo's default ID and calibration (the valve encoder node's parameters)."""


@dataclass
class ValveConfig:
    """Homing of the valve servo."""

    home_angle: float = 0.0
    """rad, start angle the home service drives the valve to"""
    home_timeout: float = 5.0
    """s allowed for homing before it fails"""
    home_tolerance: float = 0.03
    """rad, homing ends within this of the start angle"""
    home_current_limit: float = 0.5
    """A, Current Limit while homing"""


@dataclass
class ValveReading:
    angle: float  # rad, multi-turn
    velocity: float  # rad/s


class ValveEncoder:
    """One servo on its own bus, normally with torque off."""

    def __init__(self, bus: DynamixelBus, motor: Motor, config: ValveConfig | None = None,
                 log: Callable[[str], None] = print) -> None:
        self.bus = bus
        self.motor = motor
        self.config = config or ValveConfig()
        self._log = log
        self.unwrapper = Unwrapper()
        self.fault: Fault | None = None
        self.last: ValveReading | None = None
        self._last_time: float | None = None
        self._home_goal: int | None = None
        self._home_deadline = 0.0
        self.home_done = threading.Event()
        self.home_result = (False, "")

    def setup(self) -> Fault | None:
        """Ping, model check, position mode with torque off."""
        setup = ServoSetup(operating_mode=ct.MODE_POSITION,
                           current_limit=amps_to_current_units(self.config.home_current_limit),
                           position_limits=(0, COUNTS_PER_REV - 1))
        sid = self.motor.servo_id
        self.fault = self.bus.ping(sid) or next(iter(self.bus.configure(sid, setup)), None)
        return self.fault

    def read(self, now: float) -> ValveReading | None:
        """One bus cycle; None (and `fault` set) when the servo did not answer."""
        result = self.bus.read_states([self.motor.servo_id])[self.motor.servo_id]
        if isinstance(result, Fault):
            if self.fault != result:
                self._log(str(result))
            self.fault = result
            return None
        if self.fault is not None:
            self._log(f"valve: answering again, {self.setup() or 'set up'}")
        dt = 0.0 if self._last_time is None else now - self._last_time
        self._last_time = now
        total = self.unwrapper.update(result.position,
                                      result.velocity * COUNTS_S_PER_VELOCITY_UNIT, dt)
        self.last = ValveReading(self.motor.to_rad(total),
                                 self.motor.velocity_to_rad_s(result.velocity))
        if self._home_goal is not None:
            self._check_home(result.position, now)
        return self.last

    def request_home(self, now: float) -> tuple[bool, str]:
        """Engage torque towards the start angle; `home_done` is set when it ends."""
        if self._home_goal is not None:
            return False, "homing already running"
        self.home_done.clear()
        goal = self.motor.to_counts(self.config.home_angle) % COUNTS_PER_REV
        sid = self.motor.servo_id
        fault = self.bus.write(sid, ct.GOAL_POSITION, goal) or self.bus.set_torque(sid, True)
        if fault:
            self.bus.set_torque(sid, False)
            return False, f"homing failed: {fault}"
        self._home_goal = goal
        self._home_deadline = now + self.config.home_timeout
        return True, "homing"

    def _check_home(self, raw: int, now: float) -> None:
        error = (raw - self._home_goal + COUNTS_PER_REV // 2) % COUNTS_PER_REV \
            - COUNTS_PER_REV // 2
        arrived = abs(error) * 2 * math.pi / COUNTS_PER_REV <= self.config.home_tolerance
        if not arrived and now < self._home_deadline:
            return
        fault = self.bus.set_torque(self.motor.servo_id, False)
        self._home_goal = None
        if arrived:
            self.unwrapper.reset(raw)
            self.last = ValveReading(self.motor.to_rad(raw), self.last.velocity)
            self.home_result = (fault is None, f"homed to {self.last.angle:.3f} rad"
                                + (f", but {fault}" if fault else ""))
        else:
            self.home_result = (False, f"homing timed out after {self.config.home_timeout} s "
                                       f"({error} counts away)")
        self.home_done.set()

    def release(self) -> None:
        """Torque off (shutdown path)."""
        self.bus.set_torque(self.motor.servo_id, False)

    def report(self, prefix: str = "valve_encoder") -> StatusReport:
        values = {"id": str(self.motor.servo_id), "homing": str(self._home_goal is not None)}
        if self.last:
            values["angle_rad"] = f"{self.last.angle:.4f}"
        if self.fault:
            return StatusReport(prefix, ERROR, str(self.fault), self.bus.port_name, values)
        level = WARN if self.last is None else OK
        return StatusReport(prefix, level, "no reading yet" if level else "ok",
                            self.bus.port_name, values)
