"""The hand's control logic over a `ServoBus` (the `DynamixelBus`, or the MuJoCo hand's
`mopac_ros.sim.sim_bus.SimBus`), free of ROS so it is tested directly.

Per cycle (`cycle(now)`): one sync read of the four servos, fault bookkeeping (a set Alert bit
leads to a read of Hardware Error Status), load protection (a joint whose |current| stays above
`overload_current` for `overload_time` is re-targeted to its present position), the command
watchdog, then one sync write of the goals. Commanded goals only ever come from `clip_goals`;
the goals the controller sets itself (hold the present position) from `Motor.clamp_counts`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from openhand_driver import control_table as ct
from openhand_driver.bus import Health, Reading, ServoSetup
from openhand_driver.faults import Fault, FaultKind
from openhand_driver.motors import (
    MAX_BUS_WATCHDOG,
    MAX_CURRENT_LIMIT,
    Motor,
    amps_to_current_units,
    clip_goals,
    current_units_to_amps,
)
from ros_support.params import bounded
from ros_support.report import ERROR, OK, WARN, StatusReport


class ServoBus(Protocol):
    """What `HandController` uses of its bus (the meaning of each: `DynamixelBus`)."""

    port_name: str

    @property
    def missing(self) -> set[int]: ...

    def ping(self, servo_id: int) -> Fault | None: ...

    def configure(self, servo_id: int, setup: ServoSetup) -> list[Fault]: ...

    def read(self, servo_id: int, item: ct.Item) -> tuple[int | None, Fault | None]: ...

    def write(self, servo_id: int, item: ct.Item, value: int) -> Fault | None: ...

    def set_torque(self, servo_id: int, on: bool) -> Fault | None: ...

    def reboot(self, servo_id: int) -> Fault | None: ...

    def rearm_watchdog(self, servo_id: int, units: int) -> Fault | None: ...

    def read_health(self, servo_id: int) -> tuple[Health | None, Fault | None]: ...

    def read_states(self, ids: list[int]) -> dict[int, Reading | Fault]: ...

    def write_goals(self, goals: dict[int, int]) -> bool: ...

    def estop(self) -> None: ...


@dataclass
class HandConfig:
    """Behaviour of the hand driver (the motor table is passed separately)."""

    current_limit: float = bounded(0.92, low=0.0, high=MAX_CURRENT_LIMIT)
    """A; Current Limit register (0.4 of the 2.3 A stall)"""
    overload_current: float = bounded(0.8, low=0.0, high=MAX_CURRENT_LIMIT)
    """A; |current| above this counts as overload"""
    overload_time: float = bounded(0.3, low=0.0)
    """s of overload before the goal is re-targeted to the present position"""
    command_timeout: float = 1.0
    """s after the last command before timeout_action (armed by the first command after enabling)"""
    timeout_action: str = "hold"
    """on command timeout: hold (goal := present position) or torque_off"""
    bus_watchdog: float = bounded(0.5, low=0.0, high=MAX_BUS_WATCHDOG)
    """s; servos stop by themselves when the bus goes quiet this long (0 = off)"""
    health_period: float = 1.0
    """s between reads of error status, voltage, temperature"""

    def __post_init__(self) -> None:
        if self.timeout_action not in ("hold", "torque_off"):
            raise ValueError(f"timeout_action must be 'hold' or 'torque_off', "
                             f"not {self.timeout_action!r}")


@dataclass
class JointStatus:
    """What the driver knows about one joint, for joint states and diagnostics."""

    motor: Motor
    reading: Reading | None = None
    health: Health | None = None
    fault: Fault | None = None
    goal: int | None = None  # counts last sent
    over_current_since: float | None = None
    retargets: int = 0
    clipped: int = 0


@dataclass
class HandState:
    """Joint values of the servos that answered this cycle (SI units)."""

    names: list[str] = field(default_factory=list)
    position: list[float] = field(default_factory=list)  # rad
    velocity: list[float] = field(default_factory=list)  # rad/s
    effort: list[float] = field(default_factory=list)  # N·m


class HandController:
    """Four (or any number of) named position-controlled servos on one bus."""

    def __init__(self, bus: ServoBus, motors: list[Motor], config: HandConfig | None = None,
                 log: Callable[[str], None] = print) -> None:
        self.bus = bus
        self.config = config or HandConfig()
        self.joints = {m.name: JointStatus(m) for m in motors}
        self.limits = {m.name: (m.lower, m.upper) for m in motors}
        self._log = log
        self.enabled = False
        self.estopped = False
        self.rejected = 0
        self.cycles = 0
        self.timed_out = False
        self._last_command: float | None = None
        self._next_health = 0.0
        self._health_index = 0

    def _ids(self) -> list[int]:
        return [j.motor.servo_id for j in self.joints.values()]

    def setup(self) -> list[Fault]:
        """Ping, model check and EEPROM set-up of every servo (torque off)."""
        faults = []
        for joint in self.joints.values():
            joint.fault = self._setup_one(joint.motor)
            if joint.fault:
                faults.append(joint.fault)
        return faults

    def _watchdog_units(self) -> int:
        return round(self.config.bus_watchdog / 0.020)

    def _setup_one(self, motor: Motor) -> Fault | None:
        fault = self.bus.ping(motor.servo_id)
        if fault:
            return fault
        setup = ServoSetup(
            operating_mode=ct.MODE_POSITION,
            current_limit=amps_to_current_units(self.config.current_limit),
            position_limits=motor.count_limits(),
            watchdog=self._watchdog_units(),
        )
        faults = self.bus.configure(motor.servo_id, setup)
        return faults[0] if faults else None

    # -- requests --------------------------------------------------------------------------

    def command(self, names: list[str], positions: list[float], now: float) -> tuple[bool, str]:
        """Accept position goals (rad) by joint name; returns (accepted, reason or note)."""
        if not names:
            self.rejected += 1
            return False, "command rejected: no joint names"
        try:
            clipped, violations = clip_goals(names, positions, self.limits)
        except ValueError as exc:
            self.rejected += 1
            return False, f"command rejected: {exc}"
        for name, goal in zip(names, clipped, strict=True):
            joint = self.joints[name]
            joint.goal = joint.motor.to_counts(float(goal))
            joint.clipped += name in violations
        self._last_command = now
        self.timed_out = False
        return True, f"clipped to limits: {violations}" if violations else ""

    def enable(self, on: bool, now: float) -> tuple[bool, str]:
        """Torque on (holding the present positions) or off for every servo. Turning torque
        on disarms the command watchdog until the next command."""
        if on and self.estopped:
            return False, "e-stop is active"
        if not on:
            self.enabled = False
            faults = [f for j in self.joints.values() if (f := self.bus.set_torque(
                j.motor.servo_id, False))]
            return not faults, "; ".join(map(str, faults)) or "torque off"
        faults = []
        for joint in self.joints.values():
            fault = self._hold_and_engage(joint)
            if fault:
                faults.append(fault)
        self.enabled = True
        self._last_command = None  # the watchdog arms again with the next command
        self.timed_out = False
        return not faults, "; ".join(map(str, faults)) or "torque on"

    def _hold_and_engage(self, joint: JointStatus) -> Fault | None:
        sid = joint.motor.servo_id
        present, fault = self.bus.read(sid, ct.PRESENT_POSITION)
        if fault:
            return fault
        joint.goal = joint.motor.clamp_counts(present)
        return self.bus.write(sid, ct.GOAL_POSITION, joint.goal) or self.bus.set_torque(sid, True)

    def estop(self, active: bool) -> None:
        """E-stop: broadcast torque off now; while active, enabling is refused."""
        self.estopped = active
        if active:
            self.enabled = False
            self.bus.estop()

    def reboot(self, now: float) -> tuple[bool, str]:
        """REBOOT every servo with a latched error (or that is missing), set it up again, and
        re-engage torque if the hand was enabled."""
        rebooted, faults = [], []
        for joint in self.joints.values():
            if joint.fault is None and not (joint.health and joint.health.hardware_error):
                continue
            sid = joint.motor.servo_id
            fault = self.bus.reboot(sid) or self._setup_one(joint.motor)
            if fault is None and self.enabled:
                fault = self._hold_and_engage(joint)
            joint.fault, joint.health = fault, None
            if fault:
                faults.append(fault)
            else:
                rebooted.append(joint.motor.name)
        self._next_health = now
        if faults:
            return False, "; ".join(map(str, faults))
        return True, f"rebooted {rebooted}" if rebooted else "nothing to reboot"

    # -- the cycle -------------------------------------------------------------------------

    def cycle(self, now: float) -> HandState:
        """One bus cycle; returns the joint values of the servos that answered."""
        self.cycles += 1
        readings = self.bus.read_states(self._ids())
        state = HandState()
        for joint in self.joints.values():
            result = readings[joint.motor.servo_id]
            if isinstance(result, Fault):
                self._set_fault(joint, result)
                joint.reading = None
                continue
            joint.reading = result
            if result.alert:
                self._check_hardware(joint)
            elif joint.fault and joint.fault.kind is not FaultKind.HARDWARE:
                self._recover(joint)
            self._protect_load(joint, now)
            m = joint.motor
            state.names.append(m.name)
            state.position.append(m.to_rad(result.position))
            state.velocity.append(m.velocity_to_rad_s(result.velocity))
            state.effort.append(m.current_to_effort(result.current))
        self._watchdog(now)
        if self.enabled:
            self.bus.write_goals({j.motor.servo_id: j.goal for j in self.joints.values()
                                  if j.goal is not None and j.fault is None})
        self._poll_health(now)
        return state

    def _set_fault(self, joint: JointStatus, fault: Fault) -> None:
        if joint.fault != fault:
            self._log(f"{joint.motor.name}: {fault}")
        joint.fault = fault

    def _recover(self, joint: JointStatus) -> None:
        """A faulted servo answers again. With its torque still on (a glitch on the bus) it
        resumes towards its goal; otherwise (power cycle, or the hand is off) it is set up
        again and, if the hand is enabled, re-engaged holding where it is."""
        sid = joint.motor.servo_id
        torque, fault = self.bus.read(sid, ct.TORQUE_ENABLE)
        if fault is None and torque and self.enabled:
            how, fault = "resumed", self.bus.rearm_watchdog(sid, self._watchdog_units())
        else:
            how = "set up again"
            fault = fault or self._setup_one(joint.motor)
            if fault is None and self.enabled:
                fault = self._hold_and_engage(joint)
        self._log(f"{joint.motor.name}: answering again, " + (f"but {fault}" if fault else how))
        joint.fault = fault

    def _check_hardware(self, joint: JointStatus) -> None:
        if joint.fault and joint.fault.kind is FaultKind.HARDWARE:
            return
        health, fault = self.bus.read_health(joint.motor.servo_id)
        if health:
            self._record_health(joint, health)
        else:
            self._set_fault(joint, fault)

    def _record_health(self, joint: JointStatus, health: Health) -> None:
        joint.health = health
        if health.hardware_error:
            self._set_fault(joint, Fault(FaultKind.HARDWARE, joint.motor.servo_id,
                                         ct.describe_hardware_error(health.hardware_error)))

    def _protect_load(self, joint: JointStatus, now: float) -> None:
        amps = abs(current_units_to_amps(joint.reading.current))
        if amps <= self.config.overload_current or not self.enabled:
            joint.over_current_since = None
            return
        if joint.over_current_since is None:
            joint.over_current_since = now
        elif now - joint.over_current_since >= self.config.overload_time:
            joint.goal = joint.motor.clamp_counts(joint.reading.position)
            joint.retargets += 1
            joint.over_current_since = None
            self._log(f"{joint.motor.name}: {amps:.2f} A for {self.config.overload_time} s, "
                      "goal re-targeted to the present position")

    def _watchdog(self, now: float) -> None:
        if not self.enabled or self._last_command is None or self.timed_out:
            return
        if now - self._last_command < self.config.command_timeout:
            return
        self.timed_out = True
        self._log(f"no command for {self.config.command_timeout} s: {self.config.timeout_action}")
        if self.config.timeout_action == "torque_off":
            self.enable(False, now)
            return
        for joint in self.joints.values():
            if joint.reading is not None:
                joint.goal = joint.motor.clamp_counts(joint.reading.position)

    def _poll_health(self, now: float) -> None:
        """Read one servo's health per cycle, all of them once per `health_period`."""
        if now < self._next_health:
            return
        joints = list(self.joints.values())
        joint = joints[self._health_index % len(joints)]
        self._health_index += 1
        if self._health_index % len(joints) == 0:
            self._next_health = now + self.config.health_period
        if joint.reading is None:
            return
        health, _ = self.bus.read_health(joint.motor.servo_id)
        if health:
            self._record_health(joint, health)

    def report(self, prefix: str = "hand_driver") -> list[StatusReport]:
        """One report for the hand as a whole and one per joint."""
        faulty = [j.motor.name for j in self.joints.values() if j.fault]
        if faulty:
            level, message = ERROR, f"faults on {faulty}"
        elif self.estopped:
            level, message = WARN, "e-stop active"
        elif not self.enabled:
            level, message = WARN, "torque off"
        elif self.timed_out:
            level, message = WARN, f"no command: {self.config.timeout_action}"
        else:
            level, message = OK, "running"
        reports = [StatusReport(prefix, level, message, self.bus.port_name, {
            "enabled": str(self.enabled), "estop": str(self.estopped),
            "command_timeout": str(self.timed_out), "rejected_commands": str(self.rejected),
            "missing": str(sorted(self.bus.missing)), "cycles": str(self.cycles),
        })]
        for joint in self.joints.values():
            reports.append(_joint_report(prefix, joint))
        return reports


def _joint_report(prefix: str, joint: JointStatus) -> StatusReport:
    m = joint.motor
    values = {"id": str(m.servo_id), "goal_counts": str(joint.goal),
              "clipped_commands": str(joint.clipped), "load_retargets": str(joint.retargets)}
    if joint.reading:
        values["position_counts"] = str(joint.reading.position)
        values["current_A"] = f"{current_units_to_amps(joint.reading.current):.3f}"
    if joint.health:
        values["hardware_error"] = str(joint.health.hardware_error)
        values["voltage_V"] = f"{joint.health.voltage:.1f}"
        values["temperature_C"] = str(joint.health.temperature)
    if joint.fault:
        values["fault"] = joint.fault.kind.value
        level, message = ERROR, str(joint.fault)
    else:
        level, message = OK, "ok"
    return StatusReport(f"{prefix}/{m.name}", level, message, f"dynamixel:{m.servo_id}", values)
