"""Task definitions shared by the Gymnasium envs (simulation) and the env node (real robot).

A task turns raw sensor quantities — motor positions, velocities and efforts by joint name, the
valve angle, the tracked object's pose — into an observation vector, a reward with its named
terms and an end-of-episode decision. Actions in [-1, 1]^4 become motor goals within the joint
limits through `ActionMap`. Nothing here knows whether the hand is simulated or real.

Use, the same in the Gymnasium envs and in the env node:

    task = make_task("valve", ActionMap(limits))   # limits: {name: (low, high)} in rad
    obs = task.reset(reading)                      # reading: SensorReading at the episode start
    goals = task.action_map.goals(action, previous_goals)   # action in [-1, 1]^4 -> rad
    ...                                            # send goals, wait one control period
    result = task.step(reading)                    # TaskStep: observation, reward, terms, end

`task.state()` / `task.set_state()` save and restore the episode memory (for exact resumes).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from openhand_driver.motors import JOINT_NAMES

MOTOR_NAMES: tuple[str, ...] = JOINT_NAMES
"""Servo joint names, in action order, as the hand driver publishes them
(`twist`, `pair`, `finger`, `thumb`)."""

SIM_MOTOR_LIMITS: dict[str, tuple[float, float]] = {
    "twist": (-0.6, 0.6),
    "pair": (0.0, 2.2),
    "finger": (0.0, 2.2),
    "thumb": (0.0, 2.2),
}
"""Goal limits (rad) of the simulated hand: 0 is open (tendon just taut) and positive closes;
`twist` 0 centres the power pair. The real hand's table belongs to its driver calibration."""

CONTROL_DT = 0.2
"""Control period (s): one action per CONTROL_DT; the XM430 closes a finger in about 0.3 s."""
EPISODE_STEPS = 50
"""Actions per episode (the paper's robot setting)."""
EPISODES_PER_EPOCH = 5
"""Training episodes per epoch (the paper's robot protocol: training after each epoch)."""
EPOCH_STEPS = EPISODE_STEPS * EPISODES_PER_EPOCH
"""Env steps per epoch (250), the learner's `epoch_length` on the hand tasks."""
HOME_POSE = (0.0, 0.0, 0.0, 0.0)
"""Goals (rad, MOTOR_NAMES order) held between episodes: the hand open, the power pair centred."""
HOME_TIME = 1.0
"""Time (s) at HOME_POSE before an episode."""

MOTOR_SPEED_SCALE = 5.0
"""Servo speed that maps to 1 in observations (rad/s); the XM430 runs ~4.8 rad/s unloaded."""
MOTOR_EFFORT_SCALE = 4.1
"""Servo torque that maps to 1 in observations (N·m): the XM430's stall torque at 12 V."""


@dataclass
class SensorReading:
    """Raw quantities at one instant. Arrays are in MOTOR_NAMES order; angles in rad, SI units.

    `object_position` (m, shape (3,)) and `object_quaternion` (w, x, y, z) are in the palm frame
    (z along the palm axis, pointing from the fingertips to the palm) and only meaningful while
    `object_visible`.
    """

    time: float
    motor_position: np.ndarray
    motor_velocity: np.ndarray
    motor_effort: np.ndarray
    valve_angle: float = 0.0
    valve_velocity: float = 0.0
    object_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    object_quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    object_visible: bool = False

    _CHECKED = ("motor_position", "motor_velocity", "motor_effort", "valve_angle",
                "valve_velocity", "object_position", "object_quaternion")

    def check(self) -> None:
        """Raise ValueError naming the first non-finite quantity."""
        values = [np.asarray(getattr(self, name), dtype=float).ravel() for name in self._CHECKED]
        if np.isfinite(np.concatenate(values)).all():
            return
        for name, value in zip(self._CHECKED, values, strict=True):
            if not np.isfinite(value).all():
                raise ValueError(f"sensor reading {name} is not finite: {value}")


@dataclass(frozen=True)
class TaskStep:
    """What a task makes of one step: observation, reward and its terms, episode end."""

    observation: np.ndarray
    reward: float
    terms: dict[str, float]
    terminated: bool = False
    reason: str = ""


class ActionMap:
    """Maps actions in [-1, 1]^4 to motor goals (rad) within limits.

    `absolute`: the action spans each motor's range. `relative`: the action moves the previous
    goal by up to `max_delta` rad. Non-finite actions raise ValueError (they never become goals);
    finite actions outside [-1, 1] are clipped and counted in `clipped`.
    """

    def __init__(self, limits: dict[str, tuple[float, float]] | None = None,
                 mode: str = "absolute", max_delta: float = 0.3):
        if mode not in ("absolute", "relative"):
            raise ValueError(f"action mode must be 'absolute' or 'relative', not {mode!r}")
        table = limits or SIM_MOTOR_LIMITS
        self.low = np.array([table[n][0] for n in MOTOR_NAMES], dtype=float)
        self.high = np.array([table[n][1] for n in MOTOR_NAMES], dtype=float)
        if np.any(self.high <= self.low):
            raise ValueError(f"every motor limit needs low < high: {table}")
        self.mode = mode
        self.max_delta = max_delta
        self.clipped = 0

    def goals(self, action: np.ndarray, previous_goals: np.ndarray | None = None) -> np.ndarray:
        """Motor goals (rad, shape (4,)) for `action` (shape (4,))."""
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (len(MOTOR_NAMES),):
            raise ValueError(f"action needs {len(MOTOR_NAMES)} values, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action is not finite: {a}")
        if np.any(np.abs(a) > 1.0):
            self.clipped += 1
            a = np.clip(a, -1.0, 1.0)
        if self.mode == "absolute" or previous_goals is None:
            return self.low + (a + 1.0) * 0.5 * (self.high - self.low)
        return np.clip(np.asarray(previous_goals) + a * self.max_delta, self.low, self.high)

    def normalise(self, positions: np.ndarray) -> np.ndarray:
        """Motor positions (rad) scaled so the limits map to -1 and 1."""
        return 2.0 * (np.asarray(positions) - self.low) / (self.high - self.low) - 1.0


class Task(ABC):
    """Observation, reward and episode end from sensor readings; `reset` starts an episode.

    `observation_size` is the length of every observation; `memory` names the attributes that
    carry over from one step to the next (what `state` saves).
    """

    observation_size: int
    memory: tuple[str, ...] = ()

    def __init__(self, action_map: ActionMap | None = None):
        self.action_map = action_map or ActionMap()

    def state(self) -> dict[str, Any]:
        """The episode memory (plain floats and arrays, picklable)."""
        return {name: np.copy(getattr(self, name)) for name in self.memory}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore memory saved by `state`."""
        for name in self.memory:
            value = np.copy(state[name])
            setattr(self, name, float(value) if value.ndim == 0 else value)

    def motor_features(self, reading: SensorReading) -> np.ndarray:
        """Normalised motor positions, velocities and efforts (shape (12,))."""
        return np.concatenate([self.action_map.normalise(reading.motor_position),
                               np.asarray(reading.motor_velocity) / MOTOR_SPEED_SCALE,
                               np.asarray(reading.motor_effort) / MOTOR_EFFORT_SCALE])

    @abstractmethod
    def reset(self, reading: SensorReading) -> np.ndarray:
        """Start an episode at `reading`; return the first observation."""

    @abstractmethod
    def step(self, reading: SensorReading) -> TaskStep:
        """The outcome of the step that ended at `reading`."""


class ValveTask(Task):
    """Turn the valve: reward = change of the valve angle (rad) over the step.

    `symmetry` is the valve's rotational symmetry (5 for the penta-valve, 1 for a round knob);
    the observation carries sin and cos of `symmetry` x angle and the valve's speed.
    """

    observation_size = 15
    memory = ("_angle",)

    def __init__(self, symmetry: int = 5, action_map: ActionMap | None = None):
        super().__init__(action_map)
        self.symmetry = symmetry
        self._angle = 0.0

    def observe(self, reading: SensorReading) -> np.ndarray:
        k_angle = self.symmetry * reading.valve_angle
        valve = [math.sin(k_angle), math.cos(k_angle), reading.valve_velocity]
        return np.concatenate([self.motor_features(reading), valve])

    def reset(self, reading: SensorReading) -> np.ndarray:
        reading.check()
        self._angle = reading.valve_angle
        return self.observe(reading)

    def step(self, reading: SensorReading) -> TaskStep:
        reading.check()
        rotation = reading.valve_angle - self._angle
        self._angle = reading.valve_angle
        return TaskStep(self.observe(reading), rotation, {"valve_rotation": rotation})


def twist_angle(quaternion: np.ndarray, axis: np.ndarray) -> float:
    """Angle (rad, in [-pi, pi)) of the rotation `quaternion` (w, x, y, z) about unit `axis`
    (its swing-twist decomposition's twist)."""
    projection = float(np.dot(np.asarray(quaternion[1:]), axis))
    return wrap_angle(2.0 * math.atan2(projection, float(quaternion[0])))


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def wrap_angle(angle: float) -> float:
    """`angle` wrapped to [-pi, pi) (rad)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class GaitingTask(Task):
    """Turn a held object about the palm axis: reward = its rotation (rad) over the step.

    A drop ends the episode: the object unseen for longer than `drop_timeout` (s), or its centre
    more than `drop_distance` (m) below `nominal_position` along the palm axis; the drop step
    earns 0. While unseen the observation holds the last seen pose (with the `visible` flag 0)
    and the reward is 0; an episode that starts unseen starts from the nominal pose.
    `nominal_position` (m, palm frame) is where the start grasp holds the object.
    """

    observation_size = 21
    memory = ("_quaternion", "_position", "_last_seen")
    axis = np.array([0.0, 0.0, 1.0])
    OFFSET_Z = 14
    """Observation index of the object's offset from `nominal_position` along the palm axis."""
    VISIBLE = 20
    """Observation index of the `visible` flag."""

    def __init__(self, nominal_position: tuple[float, float, float] = (0.0, 0.0, -0.047),
                 drop_timeout: float = 0.5, drop_distance: float = 0.05,
                 position_scale: float = 0.05, action_map: ActionMap | None = None):
        super().__init__(action_map)
        self.nominal_position = np.asarray(nominal_position, dtype=float)
        self.drop_timeout = drop_timeout
        self.drop_distance = drop_distance
        self.position_scale = position_scale
        self._quaternion = np.array([1.0, 0, 0, 0])
        self._position = self.nominal_position.copy()
        self._last_seen = 0.0

    def observe(self, reading: SensorReading) -> np.ndarray:
        angle = twist_angle(self._quaternion, self.axis)
        w, x, y, z = self._quaternion
        object_z_axis = [2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)]
        offset = (self._position - self.nominal_position) / self.position_scale
        return np.concatenate([self.motor_features(reading), offset,
                               [math.sin(angle), math.cos(angle)], object_z_axis,
                               [1.0 if reading.object_visible else 0.0]])

    def reset(self, reading: SensorReading) -> np.ndarray:
        reading.check()
        if reading.object_visible:
            self._quaternion = np.asarray(reading.object_quaternion, dtype=float)
            self._position = np.asarray(reading.object_position, dtype=float)
        else:
            self._quaternion = np.array([1.0, 0, 0, 0])
            self._position = self.nominal_position.copy()
        self._last_seen = reading.time
        return self.observe(reading)

    def step(self, reading: SensorReading) -> TaskStep:
        reading.check()
        rotation = 0.0
        if reading.object_visible:
            q = np.asarray(reading.object_quaternion, dtype=float)
            previous_inverse = self._quaternion * np.array([1.0, -1.0, -1.0, -1.0])
            rotation = twist_angle(quaternion_multiply(q, previous_inverse), self.axis)
            self._quaternion = q
            self._position = np.asarray(reading.object_position, dtype=float)
            self._last_seen = reading.time
        drop = float(np.dot(self.nominal_position - self._position, self.axis))
        reason = ""
        if reading.time - self._last_seen > self.drop_timeout:
            reason = "drop: object not seen"
        elif drop > self.drop_distance:
            reason = "drop: object below the grasp"
        if reason:
            rotation = 0.0  # a falling object's tumble is no gait
        return TaskStep(self.observe(reading), rotation, {"object_rotation": rotation},
                        terminated=bool(reason), reason=reason)

    def dropped(self, observations):
        """The drop rule as far as observations [B, 21] (numpy or torch) show it, for model
        rollouts: the object below the grasp (exactly the rule of `step`), or not seen.

        `step` ends an episode only after the object has been unseen for `drop_timeout`, which
        one observation cannot show (it has the visible flag, not for how long). Ending at the
        first unseen step instead changes no return: an unseen step earns 0 and the drop that
        follows ends the episode; only an object that reappears within `drop_timeout` is cut
        short (3 of 181 unseen steps in 80 random-action episodes of the simulated task).
        """
        below = observations[..., self.OFFSET_Z] < -self.drop_distance / self.position_scale
        unseen = observations[..., self.VISIBLE] < 0.5
        finite = (observations == observations).all(-1)  # NaN-free (numpy and torch alike)
        return below | unseen | ~finite


TASKS = ("valve", "knob", "gaiting")
"""Task names: penta-valve rotation, round-knob rotation, finger gaiting."""


def make_task(name: str, action_map: ActionMap | None = None) -> Task:
    """The task called `name` (one of TASKS) with `action_map` (default: the sim's limits)."""
    if name == "valve":
        return ValveTask(symmetry=5, action_map=action_map)
    if name == "knob":
        return ValveTask(symmetry=1, action_map=action_map)
    if name == "gaiting":
        return GaitingTask(action_map=action_map)
    raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
