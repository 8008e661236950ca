"""Environment node: owns the control loop, builds observations, rewards and episodes.

    python -m mopac_ros.env --ros-args -p scene:=valve -p use_sim_time:=true

Every `dt` it publishes `/mopac/observation`, waits up to `action_timeout` for the learner's
`/mopac/action` with the same `step`, sends the motor goals on `/hand/command`, and after `dt`
publishes the step's `/mopac/transition`. No action in time: the hand holds its goals and the
transition is marked `valid` = 0. Stale or non-finite sensors end the episode without a
transition for that step. Every episode ends with a `/mopac/episode` summary; `/diagnostics`
reports the node's health. Observation and reward come from `mopac_ros.tasks`, the code the
Gymnasium envs run. Topic contract: docs/architecture.md.

While `/estop` is latched or the hand reports torque off (`/hand/torque_enabled`) no episode
runs: an episode this interrupts ends without a transition for that step, and its place in the
schedule is run again, from the home pose, once the operator has re-enabled the hand
(`python -m bringup enable`). The node never calls `/hand/enable` itself.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import Trigger

from mopac_ros import segments
from mopac_ros.env.episodes import (
    EnvConfig,
    EpisodeRecord,
    EpisodeSchedule,
    LatencyStats,
    OperatorGate,
    SensorCache,
)
from mopac_ros.segments import SegmentError
from mopac_ros.tasks import MOTOR_NAMES, SIM_MOTOR_LIMITS, ActionMap, TaskStep, make_task
from ros_support import topics
from ros_support.node import SafeNode, call_service, declare_config, run

WALL_SENSOR_TIMEOUT = 2.0
"""Seconds of wall time without joint states after which readings count as stale, whatever the
node's clock says (a dead sim also stops /clock)."""


ENABLE_COMMAND = "python -m bringup enable"


class EndEpisode(Exception):
    """The episode cannot go on; the message is the reason."""


class Interrupted(EndEpisode):
    """An e-stop or a torque loss: the episode is run again once the operator re-enables."""


class EnvNode(SafeNode):
    """The control loop runs in `run` (the main thread); the driver's command watchdog holds the
    hand once commands stop, so there is nothing to `make_safe`."""

    def __init__(self):
        super().__init__("mopac_env")
        self.cfg = declare_config(self, EnvConfig)
        limits = SIM_MOTOR_LIMITS
        if self.cfg.motor_lower or self.cfg.motor_upper:
            limits = {n: (lo, hi) for n, lo, hi in
                      zip(MOTOR_NAMES, self.cfg.motor_lower, self.cfg.motor_upper, strict=True)}
        self.action_map = ActionMap(limits, self.cfg.action_mode, self.cfg.max_delta)
        self.task = make_task(self.cfg.scene, self.action_map)
        self.need_valve = self.cfg.scene in ("valve", "knob")
        self.schedule = EpisodeSchedule(self.cfg.episodes_per_epoch, self.cfg.eval_episodes)
        self.sensors = SensorCache()
        self._sensor_lock = threading.Lock()
        self._hand_wall = 0.0
        self.gate = OperatorGate()

        self._expected_step = -1
        self._action: np.ndarray | None = None
        self._published_at = 0.0  # wall time of the pending observation
        self.latency = LatencyStats()
        self.step_id = 0
        self.counts = {"missed_actions": 0, "rejected_actions": 0, "late_actions": 0,
                       "dropped_sensor_messages": 0, "episodes": 0, "interrupted_episodes": 0,
                       "transitions": 0}
        self.last_reason = ""

        step_qos, latched, sensors = topics.STEP_QOS, topics.LATCHED_QOS, topics.SENSOR_QOS
        self.obs_pub = self.create_publisher(Float64MultiArray, topics.OBSERVATION, step_qos)
        self.transition_pub = self.create_publisher(Float64MultiArray, topics.TRANSITION, step_qos)
        self.command_pub = self.create_publisher(JointState, topics.HAND_COMMAND,
                                                 topics.COMMAND_QOS)
        self.episode_pub = self.create_publisher(DiagnosticStatus, topics.EPISODE, step_qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.EVENT_QOS)
        self.create_subscription(JointState, topics.HAND_JOINT_STATES, self.on_hand, sensors)
        self.create_subscription(JointState, topics.VALVE_JOINT_STATES, self.on_valve, sensors)
        self.create_subscription(PoseStamped, topics.OBJECT_POSE, self.on_pose, sensors)
        self.create_subscription(Bool, topics.OBJECT_VISIBLE, self.on_visible, sensors)
        self.create_subscription(Float64MultiArray, topics.ACTION, self.on_action, step_qos)
        self.create_subscription(Bool, topics.ESTOP, self.on_estop, latched)
        self.create_subscription(Bool, topics.HAND_TORQUE_ENABLED, self.on_torque, latched)
        self.create_subscription(DiagnosticStatus, topics.LEARNER_STATUS, self.on_learner,
                                 topics.EVENT_QOS)
        # The learner process (`session`) that reports progress, its env_steps when first seen,
        # and the learning transitions sent since: a restarted learner lost what came after its
        # checkpoint, so the wait at an epoch end counts from when the env first heard of it.
        self.learner_session = ""
        self.learner_progress: tuple[int, int] | None = None  # (env_steps, pending_steps)
        self.learner_baseline = 0
        self.learn_steps = 0  # learning transitions sent since the session was first seen
        self.reset_client = self.create_client(Trigger, topics.CRANE_RESET)
        self.create_timer(1.0, self.publish_diagnostics)
        self.finished = threading.Event()
        # The control loop sleeps on this until the clock moves (each /clock message in sim
        # time; the clock's jump callback) or an action comes, instead of polling; its lock
        # guards the pending action (`_expected_step`, `_action`, `_published_at`).
        self._woken = threading.Condition()
        self._clock_jumps = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1),
                          min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            post_callback=lambda _jump: self._wake())

    # -- clock --------------------------------------------------------------------------------
    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _wake(self) -> None:
        with self._woken:
            self._woken.notify_all()

    def _sleep(self, until: float, wall_cap: float) -> None:
        """With `_woken` held: sleep until woken, the node's clock may have reached `until`
        (s; the wait is that long in wall time, exact for system time) or `wall_cap`
        (monotonic s)."""
        self._woken.wait(max(0.0, min(until - self.now(), wall_cap - time.monotonic(), 0.1)))

    def wait_clock(self, start: float, duration: float) -> None:
        """Wait until the node's clock reaches start + duration (s). Gives up early if the
        clock jumps back (a restarted sim) or after a wall-clock cap (a stopped /clock): the
        staleness check then decides whether the episode can go on."""
        cap = time.monotonic() + 10.0 * duration + WALL_SENSOR_TIMEOUT
        with self._woken:
            while (start <= self.now() < start + duration and time.monotonic() < cap
                   and rclpy.ok()):
                self._sleep(start + duration, cap)

    # -- callbacks ----------------------------------------------------------------------------
    def _sensor_update(self, update, *args) -> None:
        try:
            with self._sensor_lock:
                update(*args)
        except ValueError as err:
            self.counts["dropped_sensor_messages"] += 1
            self.get_logger().warning(f"sensor message dropped: {err}", throttle_duration_sec=2.0)

    def on_hand(self, msg: JointState) -> None:
        self._sensor_update(self.sensors.update_hand, list(msg.name), msg.position, msg.velocity,
                            msg.effort, self.now())
        if self.sensors.hand_time is not None:
            self._hand_wall = time.monotonic()

    def on_valve(self, msg: JointState) -> None:
        self._sensor_update(self.sensors.update_valve, list(msg.name), msg.position,
                            msg.velocity, self.now())

    def on_pose(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        self._sensor_update(self.sensors.update_object, [p.x, p.y, p.z], [q.w, q.x, q.y, q.z],
                            self.now())

    def on_visible(self, msg: Bool) -> None:
        self._sensor_update(self.sensors.update_visible, msg.data)

    def on_estop(self, msg: Bool) -> None:
        self.gate.set_estop(bool(msg.data))
        if msg.data:
            self.get_logger().warning("e-stop: episodes paused")
        else:
            self.get_logger().warning(f"e-stop released: the hand stays off until the operator "
                                      f"re-enables it ({ENABLE_COMMAND})")

    def on_torque(self, msg: Bool) -> None:
        was = self.gate.torque
        self.gate.set_torque(bool(msg.data))
        if msg.data and not was:
            self.get_logger().info("hand torque on")
        elif not msg.data and was is not False:
            self.get_logger().warning("hand torque off: episodes paused")

    def on_learner(self, msg: DiagnosticStatus) -> None:
        values = {kv.key: kv.value for kv in msg.values}
        try:
            progress = (int(values["env_steps"]), int(values["pending_steps"]))
            session = values["session"]
        except (KeyError, ValueError):
            self.get_logger().warning("learner status without env_steps/pending_steps/session",
                                      throttle_duration_sec=10.0)
            return
        if session != self.learner_session:
            if self.learner_session:
                self.get_logger().info(f"a new learner ({session}) at {progress[0]} env steps")
            self.learner_session, self.learner_baseline, self.learn_steps = (session,
                                                                             progress[0], 0)
        self.learner_progress = progress

    def on_action(self, msg: Float64MultiArray) -> None:
        try:
            parts = segments.from_msg(msg, segments.ACTION, {"action": 4, "step": 1})
        except SegmentError as err:
            self.counts["rejected_actions"] += 1
            self.get_logger().warning(f"action rejected: {err}", throttle_duration_sec=2.0)
            return
        with self._woken:
            if int(parts["step"][0]) != self._expected_step:
                self.counts["late_actions"] += 1
                return
            self._action = parts["action"].copy()
            self.latency.add(time.monotonic() - self._published_at)
            self._woken.notify_all()

    # -- the control loop ---------------------------------------------------------------------
    def run(self) -> None:
        """Episodes until `episodes` are done or the node shuts down."""
        self.wait_for_sensors()
        self.wait_for_learner()
        episode = 0  # id of the next episode
        slot = 0  # its place in the schedule: an interrupted episode's place is run again
        while rclpy.ok() and (not self.cfg.episodes or slot < self.cfg.episodes):
            if self.cfg.wait_for_training and self.schedule.ends_epoch(slot):
                self.wait_for_training()
            self.wait_for_operator()
            if self.run_episode(episode, self.schedule.is_evaluation(slot)):
                slot += 1
            episode += 1
        self.finished.set()

    def wait_for_sensors(self) -> None:
        """Block until readings are fresh; complain after `startup_timeout`."""
        deadline = time.monotonic() + self.cfg.startup_timeout
        while rclpy.ok() and (reason := self.stale()):
            if time.monotonic() > deadline:
                self.get_logger().error(f"waiting for sensors: {reason}",
                                        throttle_duration_sec=10.0)
            time.sleep(0.05)

    def wait_for_learner(self) -> None:
        """Start no episode before someone answers observations and `transition_subscribers`
        listen to transitions (a learner restarted later is fine: the steps it misses are
        marked invalid)."""
        logged = False
        while rclpy.ok() and not (
                self.obs_pub.get_subscription_count() and self.count_publishers(topics.ACTION)
                and self.transition_pub.get_subscription_count()
                >= self.cfg.transition_subscribers):
            if not logged:
                self.get_logger().info(
                    f"waiting for a learner and {self.cfg.transition_subscribers} "
                    "subscriber(s) of /mopac/transition")
                logged = True
            time.sleep(0.05)

    def wait_for_training(self) -> None:
        """Hold until the learner reports every sent transition trained on (or a timeout)."""
        def caught_up() -> bool:
            progress = self.learner_progress
            return (progress is not None and not progress[1]
                    and progress[0] >= self.learner_baseline + self.learn_steps)

        start = time.monotonic()
        if not caught_up():
            self.get_logger().info(f"epoch done: waiting for the learner to train on "
                                   f"{self.learn_steps} steps")
        while rclpy.ok() and not caught_up():
            if time.monotonic() - start > self.cfg.training_timeout:
                self.get_logger().warning(f"learner not caught up after "
                                          f"{self.cfg.training_timeout:.0f} s "
                                          f"({self.learner_progress}); going on")
                return
            time.sleep(0.05)

    def operator_message(self) -> str:
        """What the node waits for while the gate is closed ('' while it is open)."""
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
        while rclpy.ok() and (message := self.operator_message()):
            if message != logged:
                self.get_logger().warning(message)
                logged = message
            time.sleep(0.05)
        if logged:
            self.get_logger().info("hand enabled: episodes go on from the home pose")

    def check_gate(self, losses: int) -> None:
        """Raise Interrupted if an e-stop or torque loss came since the gate showed `losses`."""
        cause = self.gate.interruption(losses)
        if cause:
            raise Interrupted(f"interrupted: {cause}")

    def stale(self) -> str:
        with self._sensor_lock:
            reason = self.sensors.stale(self.now(), self.cfg.sensor_timeout, self.need_valve)
        if not reason and time.monotonic() - self._hand_wall > WALL_SENSOR_TIMEOUT:
            reason = "joint states stopped (wall clock)"
        return reason

    def reading(self):
        reason = self.stale()
        if reason:
            raise EndEpisode(reason)
        with self._sensor_lock:
            return self.sensors.reading(self.now())

    def command(self, goals: np.ndarray) -> None:
        msg = JointState(name=list(MOTOR_NAMES), position=[float(g) for g in goals])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.command_pub.publish(msg)

    def wait_for_action(self, step: int, deadline: float) -> np.ndarray | None:
        wall_cap = time.monotonic() + 10.0 * self.cfg.action_timeout + 1.0
        with self._woken:
            while rclpy.ok():
                if self._action is not None:
                    return self._action
                if self.now() >= deadline or time.monotonic() > wall_cap:
                    return None
                self._sleep(deadline, wall_cap)
        return None

    def reset_object(self) -> None:
        if not self.reset_client.wait_for_service(timeout_sec=5.0):
            raise EndEpisode("reset failed: /crane/reset not available")
        result = call_service(self.reset_client, Trigger.Request(), self.cfg.reset_timeout)
        if result is None or not result.success:
            raise EndEpisode(f"reset failed: {result.message if result else 'timeout'}")

    def run_episode(self, episode: int, evaluation: bool) -> bool:
        """One episode; False if an e-stop or torque loss interrupted it (it is to be run
        again)."""
        record = EpisodeRecord(episode, evaluation)
        goals = np.asarray(self.cfg.home_pose, dtype=float)
        losses = self.gate.losses
        interrupted = ""
        try:
            self.wait_for_sensors()
            self.command(goals)
            self.wait_clock(self.now(), self.cfg.home_time)
            if self.cfg.reset_object:
                self.check_gate(losses)
                self.reset_object()
            self.check_gate(losses)
            try:
                obs = self.task.reset(self.reading())
            except ValueError as err:
                raise EndEpisode(str(err)) from None
            for t in range(self.cfg.episode_steps):
                obs, goals, result = self.step(obs, goals, episode, evaluation, t, record,
                                               losses)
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
            self.command(goals)  # hold where the episode ended
        self.finish_episode(record)
        return not interrupted

    def step(self, obs: np.ndarray, goals: np.ndarray, episode: int, evaluation: bool, t: int,
             record: EpisodeRecord, losses: int) -> tuple[np.ndarray, np.ndarray, TaskStep]:
        """One control period; no transition if the gate closed since it showed `losses`."""
        self.check_gate(losses)
        start = self.now()
        step = self.step_id
        self.step_id += 1
        with self._woken:
            self._expected_step, self._action = step, None
            self._published_at = time.monotonic()
        self.obs_pub.publish(segments.to_msg(segments.pack(
            {"obs": obs, "step": step, "episode": episode, "evaluation": float(evaluation)})))
        action = self.wait_for_action(step, start + self.cfg.action_timeout)
        valid = action is not None
        if valid:
            goals = self.action_map.goals(action, goals)
            action = np.clip(action, -1.0, 1.0)  # what was executed (the map clips too)
        else:
            self.counts["missed_actions"] += 1
            action = np.zeros(len(MOTOR_NAMES))
        self.command(goals)
        self.wait_clock(start, self.cfg.dt)
        try:
            result = self.task.step(self.reading())
        except ValueError as err:
            raise EndEpisode(str(err)) from None
        self.check_gate(losses)  # a step the hand did not take with torque is not learned from
        truncated = t == self.cfg.episode_steps - 1 and not result.terminated
        self.transition_pub.publish(segments.to_msg(segments.pack({
            "obs": obs, "action": action, "reward": result.reward,
            "next_obs": result.observation, "terminated": float(result.terminated),
            "truncated": float(truncated), "step": step, "episode": episode,
            "evaluation": float(evaluation), "valid": float(valid)})))
        self.counts["transitions"] += 1
        self.learn_steps += int(valid and not evaluation)
        record.add(result.reward, valid)
        return result.observation, goals, result

    def finish_episode(self, record: EpisodeRecord) -> None:
        self.counts["episodes"] += 1
        self.last_reason = record.end_reason
        status = DiagnosticStatus(name="mopac_env: episode", hardware_id=self.cfg.scene,
                                  message=record.end_reason,
                                  values=[KeyValue(key=k, value=v)
                                          for k, v in record.summary().items()])
        self.episode_pub.publish(status)
        kind = "eval" if record.evaluation else "train"
        text = (f"episode {record.episode} ({kind}): return {record.episode_return:.3f}, "
                f"{record.steps} steps ({record.missed_actions} without action), "
                f"{record.end_reason}")
        if record.steps:  # (rclpy wants one severity per call site)
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    def publish_diagnostics(self) -> None:
        message = self.operator_message() or self.stale()
        level = DiagnosticStatus.WARN if message else DiagnosticStatus.OK
        torque = {None: "unknown", True: "on", False: "off"}[self.gate.torque]
        status = DiagnosticStatus(
            level=level, name="mopac_env", hardware_id=self.cfg.scene,
            message=message or "running",
            values=[KeyValue(key=k, value=str(v)) for k, v in
                    {**self.counts, "step": self.step_id, "last_end_reason": self.last_reason,
                     "estop": self.gate.estop, "torque": torque,
                     "clipped_actions": self.action_map.clipped,
                     **self.latency.summary()}.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args: list[str] | None = None) -> None:
    run("mopac_env", EnvNode, args, threads=1, loop=EnvNode.run)  # short callbacks: no pool


if __name__ == "__main__":
    main()
