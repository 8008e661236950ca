"""What the environment node decides without ROS: which episodes evaluate, the latest sensor
values and whether they are fresh, the per-episode bookkeeping behind `/mopac/episode`, the
operator's gate and the learner's progress (the loop itself: `episode_loop`).

Times are seconds on the node's clock (sim time under `use_sim_time`).
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mopac_ros.tasks import (
    CONTROL_DT,
    EPISODE_STEPS,
    EPISODES_PER_EPOCH,
    HOME_POSE,
    HOME_TIME,
    MOTOR_NAMES,
    SensorReading,
)


@dataclass
class EnvConfig:
    """Parameters of the environment node (each one a ROS parameter of the same name)."""

    scene: str = "valve"
    """task: valve (penta-valve rotation), knob (round knob) or gaiting (finger gaiting)"""
    dt: float = CONTROL_DT
    """control period (s): one action per dt"""
    action_timeout: float = 0.1
    """longest wait (s) for the learner's action; after it the hand holds still"""
    episode_steps: int = EPISODE_STEPS
    """actions per episode"""
    episodes_per_epoch: int = EPISODES_PER_EPOCH
    """training episodes between evaluation blocks"""
    eval_episodes: int = 1
    """deterministic evaluation episodes after every epoch (0 = none)"""
    episodes: int = 0
    """stop after this many episodes (0 = run until shut down)"""
    action_mode: str = "absolute"
    """absolute: an action spans each motor's range; relative: moves the goal by max_delta"""
    max_delta: float = 0.3
    """largest goal change per step in relative mode (rad)"""
    motor_lower: list[float] = field(default_factory=list)
    """lower goal limits (rad) in joint order twist, pair, finger, thumb; empty = the sim's"""
    motor_upper: list[float] = field(default_factory=list)
    """upper goal limits (rad) in the same order; empty = the sim's limits"""
    home_pose: list[float] = field(default_factory=lambda: list(HOME_POSE))
    """goals (rad) held between episodes"""
    home_time: float = HOME_TIME
    """time (s) at the home pose before an episode"""
    sensor_timeout: float = 0.5
    """joint states older than this (s) end the episode"""
    reset_object: bool = False
    """call /crane/reset before an episode (finger gaiting)"""
    reset_timeout: float = 60.0
    """longest wait (s, wall clock) for /crane/reset"""
    startup_timeout: float = 60.0
    """longest wait (s, wall clock) for the first sensor readings"""
    transition_subscribers: int = 1
    """start no episode before this many subscribers listen on /mopac/transition (the learner;
    2 with a recorder, so the log holds every step from the first)"""
    wait_for_training: bool = True
    """at the end of each epoch, hold the hand until the learner has trained on every
    transition (the paper's robot protocol: training after each epoch)"""
    training_timeout: float = 1800.0
    """longest wait (s, wall clock) for the learner at an epoch end"""
    stall_episodes: int = 3
    """valve and knob: warn when this many episodes in a row moved the hand's goals at least
    `stall_hand_travel` but turned the valve less than `stall_travel` (a jammed valve, a slipped
    coupling or a dead encoder, or fingers resting on the spokes); 0 = no check"""
    stall_travel: float = 0.3
    """valve travel (rad, summed |change| over an episode's steps) below which an episode stalled"""
    stall_hand_travel: float = 2.0
    """goal travel (rad, summed |change| over motors and the steps after an episode's first) an
    episode needs to count as stalled: a hand that hardly moved did not try to turn the valve"""


@dataclass(frozen=True)
class EpisodeSchedule:
    """Episodes 0, 1, ... in cycles of `episodes_per_epoch` training and `eval_episodes`
    evaluation episodes."""

    episodes_per_epoch: int = EPISODES_PER_EPOCH
    eval_episodes: int = 1

    def is_evaluation(self, episode: int) -> bool:
        cycle = self.episodes_per_epoch + self.eval_episodes
        return self.eval_episodes > 0 and episode % cycle >= self.episodes_per_epoch

    def ends_epoch(self, episode: int) -> bool:
        """True if the training episodes of an epoch end just before `episode`."""
        cycle = self.episodes_per_epoch + self.eval_episodes
        return episode > 0 and episode % cycle == self.episodes_per_epoch % cycle


@dataclass
class EpisodeRecord:
    """Running totals of one episode; `summary()` is the key/values of `/mopac/episode`."""

    episode: int
    evaluation: bool
    steps: int = 0
    episode_return: float = 0.0
    missed_actions: int = 0
    end_reason: str = ""
    reward_travel: float = 0.0
    """sum of |reward| (on the valve and the knob: the valve's travel, rad)"""
    goal_travel: float = 0.0
    """sum over steps after the first and over motors of |goal change| (rad)"""

    def add(self, reward: float, valid: bool, goal_change: float = 0.0) -> None:
        self.steps += 1
        self.episode_return += reward
        self.reward_travel += abs(reward)
        self.goal_travel += goal_change
        self.missed_actions += 0 if valid else 1

    def summary(self) -> dict[str, str]:
        return {"episode": str(self.episode), "return": f"{self.episode_return:.6g}",
                "length": str(self.steps), "evaluation": str(self.evaluation).lower(),
                "missed_actions": str(self.missed_actions), "end_reason": self.end_reason}


class LatencyStats:
    """Observation-to-action latencies (s, wall clock) of the last `window` steps."""

    def __init__(self, window: int = 1000):
        self._values: collections.deque[float] = collections.deque(maxlen=window)

    def add(self, seconds: float) -> None:
        self._values.append(seconds)

    def summary(self) -> dict[str, str]:
        """p50, p99 and max in ms (empty before the first action)."""
        if not self._values:
            return {}
        v = np.fromiter(self._values, float) * 1e3
        return {"action_latency_p50_ms": f"{np.percentile(v, 50):.3f}",
                "action_latency_p99_ms": f"{np.percentile(v, 99):.3f}",
                "action_latency_max_ms": f"{v.max():.3f}", "latency_samples": str(v.size)}


class SensorCache:
    """Latest motor, valve and object readings with their times; builds a `SensorReading`.

    Updates with missing joint names or non-finite values raise ValueError (the node logs and
    drops the message); the previous values stay.
    """

    def __init__(self, motor_names: Sequence[str] = MOTOR_NAMES):
        self.motor_names = tuple(motor_names)
        n = len(self.motor_names)
        self.position, self.velocity, self.effort = np.zeros(n), np.zeros(n), np.zeros(n)
        self.valve_angle = self.valve_velocity = 0.0
        self.object_position, self.object_quaternion = np.zeros(3), np.array([1.0, 0, 0, 0])
        self.object_visible = False
        self.hand_time: float | None = None
        self.valve_time: float | None = None
        self.object_time: float | None = None

    @staticmethod
    def _by_name(names: Sequence[str], values: Sequence[float], wanted: Sequence[str],
                 what: str, required: bool) -> np.ndarray | None:
        if len(values) == 0 and not required:
            return None
        if len(values) != len(names):
            raise ValueError(f"{what}: {len(values)} values for {len(names)} names")
        index = {name: i for i, name in enumerate(names)}
        missing = [w for w in wanted if w not in index]
        if missing:
            raise ValueError(f"{what}: missing joint(s) {missing}")
        out = np.array([values[index[w]] for w in wanted], dtype=float)
        if not np.all(np.isfinite(out)):
            raise ValueError(f"{what}: non-finite value {out}")
        return out

    def update_hand(self, names: Sequence[str], position: Sequence[float],
                    velocity: Sequence[float], effort: Sequence[float], stamp: float) -> None:
        pos = self._by_name(names, position, self.motor_names, "hand position", True)
        vel = self._by_name(names, velocity, self.motor_names, "hand velocity", False)
        eff = self._by_name(names, effort, self.motor_names, "hand effort", False)
        self.position = pos
        self.velocity = vel if vel is not None else np.zeros_like(pos)
        self.effort = eff if eff is not None else np.zeros_like(pos)
        self.hand_time = stamp

    def update_valve(self, names: Sequence[str], position: Sequence[float],
                     velocity: Sequence[float], stamp: float) -> None:
        angle = self._by_name(names, position, ("valve",), "valve position", True)
        speed = self._by_name(names, velocity, ("valve",), "valve velocity", False)
        self.valve_angle = float(angle[0])
        self.valve_velocity = float(speed[0]) if speed is not None else 0.0
        self.valve_time = stamp

    def update_object(self, position: Sequence[float], quaternion: Sequence[float],
                      stamp: float) -> None:
        pos, quat = np.asarray(position, float), np.asarray(quaternion, float)
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
            raise ValueError(f"object pose is not finite: {pos}, {quat}")
        norm = np.linalg.norm(quat)
        if not 0.5 < norm < 1.5:
            raise ValueError(f"object orientation is not a unit quaternion (norm {norm:.3g})")
        self.object_position, self.object_quaternion = pos, quat / norm
        self.object_time = stamp

    def update_visible(self, visible: bool) -> None:
        self.object_visible = bool(visible)

    def stale(self, now: float, timeout: float, need_valve: bool) -> str:
        """Why the readings cannot be used at `now`, or '' if they can."""
        if self.hand_time is None:
            return "no joint states yet"
        if now - self.hand_time > timeout:
            return f"joint states stopped ({now - self.hand_time:.2f} s old)"
        if need_valve and self.valve_time is None:
            return "no valve readings yet"
        if need_valve and now - self.valve_time > timeout:
            return f"valve readings stopped ({now - self.valve_time:.2f} s old)"
        return ""

    def reading(self, now: float) -> SensorReading:
        return SensorReading(
            time=now, motor_position=self.position.copy(), motor_velocity=self.velocity.copy(),
            motor_effort=self.effort.copy(), valve_angle=self.valve_angle,
            valve_velocity=self.valve_velocity, object_position=self.object_position.copy(),
            object_quaternion=self.object_quaternion.copy(), object_visible=self.object_visible)


class OperatorGate:
    """Whether episodes may move the hand: not while the e-stop is latched or the hand's torque
    is off (`/hand/torque_enabled`), nor before the hand has said which.

    Releasing the e-stop does not open the gate: an e-stop means torque off, and only the
    operator's `/hand/enable` turns it on again (the hand then reports torque on). `losses`
    counts e-stops and torque losses, so an episode can tell that one happened during it even
    if the gate is open again.
    """

    def __init__(self) -> None:
        self.estop = False
        self.torque: bool | None = None  # None until the hand reports
        self.losses = 0

    def set_estop(self, active: bool) -> None:
        if active and not self.estop:
            self.losses += 1
        self.estop = active
        if active:  # whatever torque message is still on its way, the e-stop switched it off
            self.torque = False

    def set_torque(self, on: bool) -> None:
        if self.torque and not on:
            self.losses += 1
        self.torque = on

    def hold(self) -> str:
        """Why the hand must not move now ('e-stop', 'torque off', 'no torque state'), or ''."""
        if self.estop:
            return "e-stop"
        if self.torque is None:
            return "no torque state"
        return "" if self.torque else "torque off"

    def interruption(self, losses: int) -> str:
        """Why an episode that started at `losses` must end, or '' if it may go on."""
        return self.hold() or ("torque lost" if self.losses != losses else "")

    def needs_operator(self) -> bool:
        """True while only the operator can open the gate (release the e-stop, re-enable)."""
        return self.estop or self.torque is False


class LearnerProgress:
    """The learner's last `/mopac/learner/status` against the learning transitions sent to it.

    A restarted learner (a new `session`) lost what came after its checkpoint, so the count
    starts again from the env steps it reports when the env first hears of it.
    """

    def __init__(self) -> None:
        self.session = ""
        self.progress: tuple[int, int] | None = None  # (env_steps, pending_steps)
        self.baseline = 0  # the session's env_steps when first heard of
        self.sent = 0  # learning transitions sent since

    def report(self, session: str, env_steps: int, pending_steps: int) -> bool:
        """Take a status; True if it comes from a new learner replacing a known one."""
        replaced = False
        if session != self.session:
            replaced = bool(self.session)
            self.session, self.baseline, self.sent = session, env_steps, 0
        self.progress = (env_steps, pending_steps)
        return replaced

    def caught_up(self) -> bool:
        """True once the learner has trained on every transition sent (none pending)."""
        progress = self.progress
        return (progress is not None and not progress[1]
                and progress[0] >= self.baseline + self.sent)
