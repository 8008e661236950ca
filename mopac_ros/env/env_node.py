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

The loop is `episode_loop.EpisodeLoop` (ROS-free); this node wires topics, services and the
clock to it.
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
from mopac_ros.env.episode_loop import ENABLE_COMMAND, EpisodeLoop
from mopac_ros.env.episodes import EnvConfig, EpisodeRecord, LatencyStats, SensorCache
from mopac_ros.segments import SegmentError
from mopac_ros.tasks import MOTOR_NAMES, SensorReading
from ros_support import topics
from ros_support.node import SafeNode, call_service, declare_config, run, wait_for_acks

WALL_SENSOR_TIMEOUT = 2.0
"""Seconds of wall time without joint states after which readings count as stale, whatever the
node's clock says (a dead sim also stops /clock)."""
ACK_TIMEOUT = 3.0
"""Seconds the node waits on exit for its reliable subscribers to acknowledge the last
transitions and episode summaries (Fast DDS resends a lost sample after its heartbeat, every 3 s
by default)."""


class EnvNode(SafeNode):
    """The ports of `EpisodeLoop` (see `episode_loop.EnvPorts`) on ROS topics and services. The
    driver's command watchdog holds the hand once commands stop; on exit the node lets the
    recorder and the learner receive its last steps (`make_safe`)."""

    def __init__(self):
        super().__init__("mopac_env")
        self.cfg = declare_config(self, EnvConfig)
        self.loop = EpisodeLoop(self.cfg, self, self.get_logger())
        self.need_valve = self.cfg.scene in ("valve", "knob")
        self.sensors = SensorCache()
        self._sensor_lock = threading.Lock()
        self._hand_wall = 0.0

        self._expected_step = -1
        self._action: np.ndarray | None = None
        self._published_at = 0.0  # wall time of the pending observation
        self.latency = LatencyStats()
        self.counts = {"rejected_actions": 0, "late_actions": 0, "dropped_sensor_messages": 0}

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
        self.reset_client = self.create_client(Trigger, topics.CRANE_RESET)
        self.create_timer(1.0, self.publish_diagnostics)
        # The control loop sleeps on this until the clock moves (each /clock message in sim
        # time; the clock's jump callback) or an action comes, instead of polling; its lock
        # guards the pending action (`_expected_step`, `_action`, `_published_at`).
        self._woken = threading.Condition()
        self._clock_jumps = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1),
                          min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            post_callback=lambda _jump: self._wake())

    def make_safe(self) -> None:
        """Let the recorder and the learner acknowledge the last transitions and episode
        summaries before the publishers go (`wait_for_acks`, up to ACK_TIMEOUT s each)."""
        wait_for_acks(self, (self.transition_pub, self.episode_pub), ACK_TIMEOUT)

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
        self.loop.gate.set_estop(bool(msg.data))
        if msg.data:
            self.get_logger().warning("e-stop: episodes paused")
        else:
            self.get_logger().warning(f"e-stop released: the hand stays off until the operator "
                                      f"re-enables it ({ENABLE_COMMAND})")

    def on_torque(self, msg: Bool) -> None:
        was = self.loop.gate.torque
        self.loop.gate.set_torque(bool(msg.data))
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
        if self.loop.learner.report(session, *progress):
            self.get_logger().info(f"a new learner ({session}) at {progress[0]} env steps")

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

    # -- the loop's ports ----------------------------------------------------------------------
    def running(self) -> bool:
        return rclpy.ok()

    def idle(self) -> None:
        time.sleep(0.05)

    def learner_connected(self) -> bool:
        return bool(self.obs_pub.get_subscription_count()
                    and self.count_publishers(topics.ACTION)
                    and self.transition_pub.get_subscription_count()
                    >= self.cfg.transition_subscribers)

    def stale(self) -> str:
        with self._sensor_lock:
            reason = self.sensors.stale(self.now(), self.cfg.sensor_timeout, self.need_valve)
        if not reason and time.monotonic() - self._hand_wall > WALL_SENSOR_TIMEOUT:
            reason = "joint states stopped (wall clock)"
        return reason

    def reading(self) -> SensorReading:
        with self._sensor_lock:
            return self.sensors.reading(self.now())

    def command(self, goals: np.ndarray) -> None:
        msg = JointState(name=list(MOTOR_NAMES), position=[float(g) for g in goals])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.command_pub.publish(msg)

    def act(self, observation: dict, deadline: float) -> np.ndarray | None:
        with self._woken:
            self._expected_step, self._action = int(observation["step"]), None
            self._published_at = time.monotonic()
        self.obs_pub.publish(segments.to_msg(segments.pack(observation)))
        wall_cap = time.monotonic() + 10.0 * self.cfg.action_timeout + 1.0
        with self._woken:
            while rclpy.ok():
                if self._action is not None:
                    return self._action
                if self.now() >= deadline or time.monotonic() > wall_cap:
                    return None
                self._sleep(deadline, wall_cap)
        return None

    def publish_transition(self, transition: dict) -> None:
        self.transition_pub.publish(segments.to_msg(segments.pack(transition)))

    def publish_episode(self, record: EpisodeRecord) -> None:
        self.episode_pub.publish(DiagnosticStatus(
            name="mopac_env: episode", hardware_id=self.cfg.scene, message=record.end_reason,
            values=[KeyValue(key=k, value=v) for k, v in record.summary().items()]))

    def reset_object(self) -> str:
        if not self.reset_client.wait_for_service(timeout_sec=5.0):
            return "reset failed: /crane/reset not available"
        result = call_service(self.reset_client, Trigger.Request(), self.cfg.reset_timeout)
        if result is None or not result.success:
            return f"reset failed: {result.message if result else 'timeout'}"
        return ""

    def publish_diagnostics(self) -> None:
        loop, gate = self.loop, self.loop.gate
        message = loop.operator_message() or self.stale() or loop.stall_message
        level = DiagnosticStatus.WARN if message else DiagnosticStatus.OK
        torque = {None: "unknown", True: "on", False: "off"}[gate.torque]
        status = DiagnosticStatus(
            level=level, name="mopac_env", hardware_id=self.cfg.scene,
            message=message or "running",
            values=[KeyValue(key=k, value=str(v)) for k, v in
                    {**loop.counts, **self.counts, "step": loop.step_id,
                     "last_end_reason": loop.last_reason, "estop": gate.estop, "torque": torque,
                     "stalled_episodes": loop.stalled_episodes,
                     "clipped_actions": loop.action_map.clipped,
                     **self.latency.summary()}.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args: list[str] | None = None) -> None:
    run("mopac_env", EnvNode, args, threads=1, loop=lambda node: node.loop.run())


if __name__ == "__main__":
    main()
