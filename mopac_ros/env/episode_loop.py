"""The environment node's control loop without ROS: the episode schedule, each episode's steps,
and the holds between episodes (fresh sensors, a connected learner, the operator, training).

The loop reaches the world only through `EnvPorts` (the node: its topics, services and clock),
so tests drive it with plain readings, actions and a clock of their own. Times are seconds on
the node's clock (sim time under `use_sim_time`) unless called wall time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol, TypeVar

import numpy as np

from mopac_ros.env.episodes import (
    EnvConfig,
    EpisodeRecord,
    EpisodeSchedule,
    LearnerProgress,
    OperatorGate,
)
from mopac_ros.tasks import (
    MOTOR_NAMES,
    SIM_MOTOR_LIMITS,
    ActionMap,
    SensorReading,
    TaskStep,
    ValveTask,
    make_task,
)

ENABLE_COMMAND = "python -m bringup enable"
T = TypeVar("T")


class EndEpisode(Exception):
    """The episode cannot go on; the message is the reason."""


class Interrupted(EndEpisode):
    """An e-stop or a torque loss: the episode is run again once the operator re-enables."""


class EnvPorts(Protocol):
    """What the loop needs of the world; the environment node provides it."""

    def running(self) -> bool:
        """False once the process shuts down."""

    def idle(self) -> None:
        """Wait one poll interval (wall time) while the loop holds."""

    def now(self) -> float:
        """The node's clock (s)."""

    def wait_clock(self, start: float, duration: float) -> None:
        """Wait until the clock reaches `start + duration` (or gives up: see `stale`)."""

    def stale(self) -> str:
        """Why the sensor readings cannot be used now, or ''."""

    def reading(self) -> SensorReading:
        """The latest sensor readings."""

    def learner_connected(self) -> bool:
        """True once a learner answers observations and transitions have their listeners."""

    def command(self, goals: np.ndarray) -> None:
        """Send motor goals (rad, shape (4,), MOTOR_NAMES order)."""

    def act(self, observation: dict[str, Any], deadline: float) -> np.ndarray | None:
        """Publish `observation` (segments.OBSERVATION); the action (shape (4,)) answering its
        `step` if it comes before the clock reaches `deadline`, else None."""

    def publish_transition(self, transition: dict[str, Any]) -> None:
        """Publish one step's transition (segments.TRANSITION)."""

    def publish_episode(self, record: EpisodeRecord) -> None:
        """Publish the summary of an ended episode."""

    def reset_object(self) -> str:
        """Reset the object (the crane); why it failed, or '' once done."""


class Logger(Protocol):
    """rclpy's logger (`throttle_duration_sec` as keyword)."""

    def info(self, message: str, **kwargs: Any) -> Any: ...

    def warning(self, message: str, **kwargs: Any) -> Any: ...

    def error(self, message: str, **kwargs: Any) -> Any: ...


class EpisodeLoop:
    """Runs the episodes of `cfg` through `ports`.

    An episode holds `home_pose` for `home_time`, resets the object if `reset_object`, then runs
    `episode_steps` steps: observation, up to `action_timeout` for the action, goals, `dt`, the
    transition (`valid` 0 and the hand held still if no action came). Stale or non-finite
    sensors, a failed reset or the task's termination end the episode; an e-stop or a torque
    loss interrupts it without a transition for that step, and its place in the schedule is run
    again once the operator has re-enabled the hand. The node's callbacks feed `gate` and
    `learner`.
    """

    def __init__(self, cfg: EnvConfig, ports: EnvPorts, logger: Logger):
        self.cfg, self.ports, self.log = cfg, ports, logger
        limits = SIM_MOTOR_LIMITS
        if cfg.motor_lower or cfg.motor_upper:
            limits = {n: (lo, hi) for n, lo, hi in
                      zip(MOTOR_NAMES, cfg.motor_lower, cfg.motor_upper, strict=True)}
        self.action_map = ActionMap(limits, cfg.action_mode, cfg.max_delta)
        self.task = make_task(cfg.scene, self.action_map)
        self.schedule = EpisodeSchedule(cfg.episodes_per_epoch, cfg.eval_episodes)
        self.gate = OperatorGate()
        self.learner = LearnerProgress()
        self.step_id = 0  # the next step's id, counted over all episodes
        self.counts = {"missed_actions": 0, "episodes": 0, "interrupted_episodes": 0,
                       "transitions": 0}
        self.last_reason = ""
        self.stalled_episodes = 0  # in a row (valve and knob: `stall_episodes`)

    def run(self) -> None:
        """Episodes until `episodes` are done or the ports stop running."""
        self.wait_for_sensors()
        self.wait_for_learner()
        episode = 0  # id of the next episode
        slot = 0  # its place in the schedule: an interrupted episode's place is run again
        while self.ports.running() and (not self.cfg.episodes or slot < self.cfg.episodes):
            if self.cfg.wait_for_training and self.schedule.ends_epoch(slot):
                self.wait_for_training()
            self.wait_for_operator()
            if self.run_episode(episode, self.schedule.is_evaluation(slot)):
                slot += 1
            episode += 1

    # -- holds between episodes ---------------------------------------------------------------
    def wait_for_sensors(self) -> None:
        """Hold until readings are fresh; complain after `startup_timeout` (wall s)."""
        deadline = time.monotonic() + self.cfg.startup_timeout
        while self.ports.running() and (reason := self.ports.stale()):
            if time.monotonic() > deadline:
                self.log.error(f"waiting for sensors: {reason}", throttle_duration_sec=10.0)
            self.ports.idle()

    def wait_for_learner(self) -> None:
        """Start no episode before a learner and `transition_subscribers` listen (a learner
        restarted later is fine: the steps it misses are marked invalid)."""
        logged = False
        while self.ports.running() and not self.ports.learner_connected():
            if not logged:
                self.log.info(f"waiting for a learner and {self.cfg.transition_subscribers} "
                              "subscriber(s) of /mopac/transition")
                logged = True
            self.ports.idle()

    def wait_for_training(self) -> None:
        """Hold until the learner reports every sent transition trained on, or for
        `training_timeout` (wall s)."""
        start = time.monotonic()
        if not self.learner.caught_up():
            self.log.info(f"epoch done: waiting for the learner to train on "
                          f"{self.learner.sent} steps")
        while self.ports.running() and not self.learner.caught_up():
            if time.monotonic() - start > self.cfg.training_timeout:
                self.log.warning(f"learner not caught up after {self.cfg.training_timeout:.0f} s "
                                 f"({self.learner.progress}); going on")
                return
            self.ports.idle()

    def operator_message(self) -> str:
        """What the loop waits for while the gate is closed ('' while it is open)."""
        hold = self.gate.hold()
        if not hold:
            return ""
        if not self.gate.needs_operator():
            return "waiting for /hand/torque_enabled from the hand"
        todo = "release /estop, then " if self.gate.estop else ""
        return f"waiting for the operator: {hold} ({todo}{ENABLE_COMMAND})"

    def wait_for_operator(self) -> None:
        """Hold while the e-stop is latched or the hand's torque is off, saying so once per
        cause; only the operator re-enables the hand."""
        logged = ""
        while self.ports.running() and (message := self.operator_message()):
            if message != logged:
                self.log.warning(message)
                logged = message
            self.ports.idle()
        if logged:
            self.log.info("hand enabled: episodes go on from the home pose")

    # -- an episode ---------------------------------------------------------------------------
    def check_gate(self, losses: int) -> None:
        """Raise Interrupted if an e-stop or torque loss came since the gate showed `losses`."""
        cause = self.gate.interruption(losses)
        if cause:
            raise Interrupted(f"interrupted: {cause}")

    def sense(self, use: Callable[[SensorReading], T]) -> T:
        """`use` (the task's reset or step) of the readings; EndEpisode if they are stale or
        not finite."""
        reason = self.ports.stale()
        if reason:
            raise EndEpisode(reason)
        try:
            return use(self.ports.reading())
        except ValueError as err:
            raise EndEpisode(str(err)) from None

    def run_episode(self, episode: int, evaluation: bool) -> bool:
        """One episode; False if an e-stop or torque loss interrupted it (it is to be run
        again)."""
        record = EpisodeRecord(episode, evaluation)
        goals = np.asarray(self.cfg.home_pose, dtype=float)
        losses = self.gate.losses
        interrupted = ""
        try:
            self.wait_for_sensors()
            self.ports.command(goals)
            self.ports.wait_clock(self.ports.now(), self.cfg.home_time)
            if self.cfg.reset_object:
                self.check_gate(losses)
                if failure := self.ports.reset_object():
                    raise EndEpisode(failure)
            self.check_gate(losses)
            obs = self.sense(self.task.reset)
            for t in range(self.cfg.episode_steps):
                obs, goals, result = self.step(obs, goals, t, record, losses)
                if result.terminated:
                    raise EndEpisode(result.reason or "terminated")
            record.end_reason = "time limit"
        except EndEpisode as end:
            record.end_reason = str(end)
            interrupted = self.gate.interruption(losses)
            if interrupted and not isinstance(end, Interrupted):  # e.g. a refused reset
                record.end_reason = f"interrupted: {interrupted} ({end})"
        if interrupted:
            self.counts["interrupted_episodes"] += 1
        else:
            self.ports.command(goals)  # hold where the episode ended
        self.finish_episode(record)
        return not interrupted

    def step(self, obs: np.ndarray, goals: np.ndarray, t: int, record: EpisodeRecord,
             losses: int) -> tuple[np.ndarray, np.ndarray, TaskStep]:
        """Step `t` of `record`'s episode from observation `obs` and the present goals (rad);
        no transition if the gate closed since it showed `losses`. Returns the next
        observation, the goals and the task's outcome."""
        self.check_gate(losses)
        start = self.ports.now()
        step = self.step_id
        self.step_id += 1
        action = self.ports.act({"obs": obs, "step": step, "episode": record.episode,
                                 "evaluation": float(record.evaluation)},
                                start + self.cfg.action_timeout)
        valid = action is not None
        before = goals
        if valid:
            goals = self.action_map.goals(action, goals)
            action = np.clip(action, -1.0, 1.0)  # what was executed (the map clips too)
        else:
            self.counts["missed_actions"] += 1
            action = np.zeros(len(MOTOR_NAMES))
        self.ports.command(goals)
        self.ports.wait_clock(start, self.cfg.dt)
        result = self.sense(self.task.step)
        self.check_gate(losses)  # a step the hand did not take with torque is not learned from
        truncated = t == self.cfg.episode_steps - 1 and not result.terminated
        self.ports.publish_transition({
            "obs": obs, "action": action, "reward": result.reward,
            "next_obs": result.observation, "terminated": float(result.terminated),
            "truncated": float(truncated), "step": step, "episode": record.episode,
            "evaluation": float(record.evaluation), "valid": float(valid)})
        self.counts["transitions"] += 1
        self.learner.sent += int(valid and not record.evaluation)
        # goal travel within the episode (the move from the home pose says nothing of a stall)
        record.add(result.reward, valid, float(np.abs(goals - before).sum()) if t else 0.0)
        return result.observation, goals, result

    def finish_episode(self, record: EpisodeRecord) -> None:
        """Count, publish and log the ended episode."""
        self.counts["episodes"] += 1
        self.last_reason = record.end_reason
        self.ports.publish_episode(record)
        kind = "eval" if record.evaluation else "train"
        text = (f"episode {record.episode} ({kind}): return {record.episode_return:.3f}, "
                f"{record.steps} steps ({record.missed_actions} without action), "
                f"{record.end_reason}")
        if record.steps:  # (rclpy wants one severity per call site)
            self.log.info(text)
        else:
            self.log.warning(text)
        self.watch_stall(record)

    @property
    def stall_message(self) -> str:
        """The warning while `stall_episodes` or more episodes in a row stalled, else ''."""
        n = self.cfg.stall_episodes
        if not n or self.stalled_episodes < n:
            return ""
        return (f"valve stalled: {n} episodes in a row moved the hand's goals >= "
                f"{self.cfg.stall_hand_travel:g} rad but turned the valve < "
                f"{self.cfg.stall_travel:g} rad (jammed valve, slipped coupling, dead encoder, "
                "or fingers resting on it)")

    def watch_stall(self, record: EpisodeRecord) -> None:
        """Valve and knob: count the episodes in a row that moved the hand but not the valve
        (`stall_episodes`); warn once when they reach the count, say so when the valve moves."""
        if not self.cfg.stall_episodes or not isinstance(self.task, ValveTask):
            return
        if record.goal_travel < self.cfg.stall_hand_travel:
            return  # the hand hardly moved: says nothing about the valve
        if record.reward_travel >= self.cfg.stall_travel:
            if self.stall_message:
                self.log.info(f"the valve turns again ({record.reward_travel:.2f} rad in "
                              f"episode {record.episode})")
            self.stalled_episodes = 0
            return
        self.stalled_episodes += 1
        if self.stalled_episodes == self.cfg.stall_episodes:
            self.log.warning(self.stall_message)
