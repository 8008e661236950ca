"""The motor table of the hand and every unit conversion and limit check, in one place.

Joint angle (rad) = direction * (counts - zero_offset) * 2π / 4096. Velocity is in units of
0.229 rpm, current in units of 2.69 mA; effort (N·m) = current (A) * torque constant.
`clip_goals` is the single place where commanded position limits are enforced, and
`Motor.clamp_counts` bounds the goals the driver sets itself (hold where it is).

The joint convention is the MuJoCo hand's (mopac_ros.tasks): a finger's angle is 0 at its open
end and grows as it closes; the twist is 0 in the middle of its travel. The default table is the
Yale lab's own Model Q code (IDs 13 twist, 12 power pair, 11 finger, 10 thumb; directions
1, -1, 1, 1) in that convention, so goals made for the simulated hand reach the
real one unclipped.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

COUNTS_PER_REV = 4096
RAD_PER_COUNT = 2.0 * math.pi / COUNTS_PER_REV
RAD_S_PER_VELOCITY_UNIT = 0.229 * 2.0 * math.pi / 60.0
AMP_PER_CURRENT_UNIT = 0.00269
TORQUE_CONSTANT = 4.1 / 2.3  # N·m/A: XM430-W350 stall torque over stall current at 12 V
MAX_CURRENT_LIMIT = 1193 * AMP_PER_CURRENT_UNIT  # A: the XM430's Current Limit register range
WATCHDOG_UNIT = 0.020  # s per Bus Watchdog register unit
MAX_BUS_WATCHDOG = 127 * WATCHDOG_UNIT  # s: the register's largest value (a signed byte)
MAX_SERVO_ID = 252  # 253 is reserved, 254 is the broadcast ID

JOINT_NAMES = ("twist", "pair", "finger", "thumb")
DEFAULT_IDS = {"twist": 13, "pair": 12, "finger": 11, "thumb": 10}
# The lab's travel of each servo as (open end, closed end), fractions of the 4095-count encoder
# range; their direction -1 for the pair is the closed end below the open one.
LAB_TRAVEL = {"twist": (0.32, 0.67), "pair": (0.90, 0.40), "finger": (0.05, 0.50),
              "thumb": (0.05, 0.50)}
CENTRED_JOINTS = ("twist",)  # angle 0 in the middle of the travel, not at the open end
LAB_MAX_ENCODER = COUNTS_PER_REV - 1


@dataclass(frozen=True)
class Motor:
    """One servo as a named joint: bus ID, calibration and position limits (rad)."""

    name: str
    servo_id: int
    direction: int = 1
    zero_offset: int = 0  # counts at joint angle 0
    lower: float = -math.inf  # rad
    upper: float = math.inf  # rad

    def __post_init__(self) -> None:
        if not 0 <= self.servo_id <= MAX_SERVO_ID:
            raise ValueError(f"{self.name}: servo ID must be 0..{MAX_SERVO_ID}, "
                             f"not {self.servo_id}")
        if self.direction not in (1, -1):
            raise ValueError(f"{self.name}: direction must be 1 or -1, not {self.direction}")
        if not self.lower < self.upper:
            raise ValueError(f"{self.name}: lower limit {self.lower} not below {self.upper}")

    def to_rad(self, counts: int | float) -> float:
        return self.direction * (counts - self.zero_offset) * RAD_PER_COUNT

    def to_counts(self, angle: float) -> int:
        return round(self.zero_offset + self.direction * angle / RAD_PER_COUNT)

    def velocity_to_rad_s(self, units: int | float) -> float:
        return self.direction * units * RAD_S_PER_VELOCITY_UNIT

    def current_to_effort(self, units: int | float) -> float:
        """Present Current units to joint torque in N·m (sign in the joint's direction)."""
        return self.direction * units * AMP_PER_CURRENT_UNIT * TORQUE_CONSTANT

    def count_limits(self) -> tuple[int, int]:
        """(min, max) Position Limit registers for this joint's angle limits."""
        a, b = self.to_counts(self.lower), self.to_counts(self.upper)
        return min(a, b), max(a, b)

    def clamp_counts(self, counts: int) -> int:
        """A goal (counts) the driver sets itself, e.g. 'hold where you are', kept within the
        limits (a servo resting just outside them would refuse it)."""
        low, high = self.count_limits()
        return max(low, min(high, counts))


def check_unique_ids(ids: Sequence[int]) -> None:
    """Raise ValueError if a servo ID is given to more than one joint of a bus: both would
    answer as one servo and take each other's goals."""
    twice = sorted(i for i, n in Counter(ids).items() if n > 1)
    if twice:
        raise ValueError(f"servo ID(s) {', '.join(map(str, twice))} given to more than one "
                         f"joint (IDs {', '.join(map(str, ids))}); every joint needs its own")


def amps_to_current_units(amps: float) -> int:
    return round(amps / AMP_PER_CURRENT_UNIT)


def current_units_to_amps(units: int | float) -> float:
    return units * AMP_PER_CURRENT_UNIT


def lab_motor(name: str) -> Motor:
    """One joint of the lab's Model Q table (`LAB_TRAVEL`, encoder targets truncated as their
    code does) with its zero at the open end, or mid-travel for `CENTRED_JOINTS`."""
    opened, closed = (int(f * LAB_MAX_ENCODER) for f in LAB_TRAVEL[name])
    direction = 1 if closed > opened else -1
    zero = (opened + closed) // 2 if name in CENTRED_JOINTS else opened
    ends = sorted(direction * (c - zero) * RAD_PER_COUNT for c in (opened, closed))
    return Motor(name, DEFAULT_IDS[name], direction, zero, *ends)


def default_hand() -> list[Motor]:
    """The Model Q motor table with the lab's IDs, directions and ranges."""
    return [lab_motor(n) for n in JOINT_NAMES]


def clip_goals(names: Sequence[str], positions: Sequence[float],
               limits: Mapping[str, tuple[float, float]]) -> tuple[np.ndarray, list[str]]:
    """Clip position goals (rad) to per-joint (lower, upper) limits.

    Returns the clipped goals (shape (len(names),)) and the names of the joints that were
    clipped. Raises ValueError, saying why, for a length mismatch, an unknown joint or a
    non-finite goal: such a command must not reach a motor at all.
    """
    if len(names) != len(positions):
        raise ValueError(f"{len(names)} names but {len(positions)} positions")
    goals = np.asarray(positions, dtype=float).reshape(-1)
    unknown = [n for n in names if n not in limits]
    if unknown:
        raise ValueError(f"unknown joint(s) {unknown}; known: {sorted(limits)}")
    bad = [n for n, g in zip(names, goals, strict=True) if not math.isfinite(g)]
    if bad:
        raise ValueError(f"non-finite goal for {bad}")
    lower = np.array([limits[n][0] for n in names])
    upper = np.array([limits[n][1] for n in names])
    clipped = np.clip(goals, lower, upper)
    violations = [n for n, g, c in zip(names, goals, clipped, strict=True) if g != c]
    return clipped, violations
