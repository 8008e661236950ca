"""`SimBus`: the MuJoCo hand as the servo bus a `HandController` drives, so that the sim node puts
its servos behind the hand driver's own limits, clipping, command watchdog, e-stop, enable and
load protection.

Each servo is a `Motor` of `SIM_MOTORS` (the sim's joint convention and SIM_MOTOR_LIMITS, angle 0
at ZERO_COUNTS) with the real servo's registers and units: present position (counts), velocity
(0.229 rpm units), current (2.69 mA units: actuator torque over the XM430's torque constant), goal
position and torque enable. The four share one torque switch (the MJCF's servo actuator group):
the hand exerts force while every servo's torque is on. Every servo answers, no hardware error
latches and nothing of the EEPROM (current limit, position limits) or the bus watchdog is
modelled.
"""

from __future__ import annotations

from dataclasses import dataclass

from mopac_ros.sim.hand_sim import HandSim
from mopac_ros.tasks import MOTOR_NAMES, SIM_MOTOR_LIMITS
from openhand_driver import control_table as ct
from openhand_driver.bus import Health, Reading, ServoSetup
from openhand_driver.faults import Fault, FaultKind
from openhand_driver.hand_controller import HandConfig
from openhand_driver.motors import (
    AMP_PER_CURRENT_UNIT,
    DEFAULT_IDS,
    MAX_CURRENT_LIMIT,
    RAD_S_PER_VELOCITY_UNIT,
    TORQUE_CONSTANT,
    Motor,
)
from ros_support.params import bounded

ZERO_COUNTS = 2048
"""Counts at joint angle 0 (mid-range of the encoder)."""
SIM_MOTORS = [Motor(n, DEFAULT_IDS[n], 1, ZERO_COUNTS, *SIM_MOTOR_LIMITS[n]) for n in MOTOR_NAMES]
"""The simulated hand's motor table: the real hand's IDs, the sim's limits (rad)."""
NM_PER_CURRENT_UNIT = AMP_PER_CURRENT_UNIT * TORQUE_CONSTANT


@dataclass
class SimHandConfig(HandConfig):
    """The hand driver's `HandConfig`, but the load protection is off unless asked for: the sim's
    servos have no current limit and squeeze up to their stall torque (4.1 N·m, 2.3 A), as the
    sim's tasks (and what was learnt in them) always had them do."""

    overload_current: float = bounded(MAX_CURRENT_LIMIT, low=0.0, high=MAX_CURRENT_LIMIT)
    """A; |current| above this counts as overload (default: the largest, off)"""


class SimBus:
    """`ServoBus` over a `HandSim` with the servos of `SIM_MOTORS`; starts with the sim's torque
    state and goals."""

    def __init__(self, sim: HandSim) -> None:
        self.sim = sim
        self.port_name = f"mujoco:{sim.scene}"
        self.missing: set[int] = set()
        self._motors = {m.servo_id: m for m in SIM_MOTORS}
        self._index = {m.servo_id: MOTOR_NAMES.index(m.name) for m in SIM_MOTORS}
        goals = sim.goals()
        self.goal = {sid: m.to_counts(goals[self._index[sid]]) for sid, m in self._motors.items()}
        self.torque = dict.fromkeys(self._motors, sim.enabled)

    def _apply_goals(self) -> None:
        self.sim.set_goals({m.name: m.to_rad(self.goal[sid]) for sid, m in self._motors.items()})

    def ping(self, servo_id: int) -> Fault | None:
        return None if servo_id in self._motors else Fault(FaultKind.TIMEOUT, servo_id)

    def configure(self, servo_id: int, setup: ServoSetup) -> list[Fault]:
        """Torque off (the settings themselves are not modelled)."""
        fault = self.ping(servo_id) or self.set_torque(servo_id, False)
        return [fault] if fault else []

    def read(self, servo_id: int, item: ct.Item) -> tuple[int | None, Fault | None]:
        if item == ct.PRESENT_POSITION:
            return self.read_states([servo_id])[servo_id].position, None
        if item == ct.TORQUE_ENABLE:
            return int(self.torque[servo_id]), None
        if item == ct.GOAL_POSITION:
            return self.goal[servo_id], None
        return None, Fault(FaultKind.REJECTED, servo_id, f"address {item.address} not simulated")

    def write(self, servo_id: int, item: ct.Item, value: int) -> Fault | None:
        if item == ct.GOAL_POSITION:
            self.write_goals({servo_id: value})
            return None
        if item == ct.TORQUE_ENABLE:
            return self.set_torque(servo_id, bool(value))
        return Fault(FaultKind.REJECTED, servo_id, f"address {item.address} not simulated")

    def set_torque(self, servo_id: int, on: bool) -> Fault | None:
        self.torque[servo_id] = on
        if all(self.torque.values()) != self.sim.enabled:
            self.sim.enable(not self.sim.enabled)
            self._apply_goals()  # torque on keeps the goal registers (the sim would hold)
        return None

    def reboot(self, servo_id: int) -> Fault | None:
        """A servo comes back from REBOOT with torque off."""
        return self.set_torque(servo_id, False)

    def rearm_watchdog(self, servo_id: int, units: int) -> Fault | None:
        return None

    def read_health(self, servo_id: int) -> tuple[Health | None, Fault | None]:
        """(None, None): the sim has no health registers to report."""
        return None, None

    def read_states(self, ids: list[int]) -> dict[int, Reading | Fault]:
        """Present position, velocity and current of `ids` from one `HandSim.read`."""
        r = self.sim.read()
        out: dict[int, Reading | Fault] = {}
        for sid in ids:
            m, i = self._motors[sid], self._index[sid]
            out[sid] = Reading(m.to_counts(r.motor_position[i]),
                               round(m.direction * r.motor_velocity[i] / RAD_S_PER_VELOCITY_UNIT),
                               round(m.direction * r.motor_effort[i] / NM_PER_CURRENT_UNIT),
                               alert=False)
        return out

    def write_goals(self, goals: dict[int, int]) -> bool:
        self.goal.update(goals)
        self._apply_goals()
        return True

    def estop(self) -> None:
        for sid in self._motors:
            self.set_torque(sid, False)
