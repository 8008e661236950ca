"""MuJoCo sim node: stands in for the hand driver, valve encoder, camera and reset crane.

    python -m mopac_ros.sim --ros-args -p scene:=gaiting -p real_time_factor:=5.0

A physics thread advances `HandSim` in ticks of 1 / joint_state_rate s of sim time, publishes
/clock, /hand/joint_states, /valve/joint_states, /sim/object_pose and the camera (or, in fast
mode, /object/pose and /object/visible from ground truth), and paces itself to
`real_time_factor` (0 = as fast as it goes). The servos are the hand driver's: a
`HandController` over `SimBus`, with the driver's topics and services (`HandNode`; its clock is
sim time), and /crane/reset runs the reset crane's `ResetSequence` over the sim's tether
(`SimCrane`). Topic contract: docs/simulation.md.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import ReentrantCallbackGroup
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from mopac_ros.sim.camera import CameraPublisher
from mopac_ros.sim.hand_model.model import Randomization
from mopac_ros.sim.hand_sim import HandSim, SimCrane
from mopac_ros.sim.sim_bus import SIM_MOTORS, SimBus, SimHandConfig
from mopac_ros.tasks import MOTOR_NAMES, SensorReading
from openhand_driver.hand_driver import HandNode
from ros_support import topics
from ros_support.node import declare_config, diagnostics, run
from ros_support.report import OK, WARN, StatusReport


@dataclass
class SimNodeConfig:
    """Parameters of the sim node (each one a read-only ROS parameter of the same name)."""

    scene: str = "valve"
    """MJCF scene: valve, knob or gaiting"""
    real_time_factor: float = 1.0
    """sim seconds per wall second; 0 = as fast as possible"""
    joint_state_rate: float = 100.0
    """rate (Hz, sim time) of /clock and joint states"""
    camera_rate: float = 30.0
    """rate (Hz, sim time) of camera frames or object poses"""
    render: bool = True
    """render /camera/image_raw; false = fast mode: /object/pose and /object/visible from ground
    truth"""
    image_width: int = 640
    """camera image width (px)"""
    image_height: int = 480
    """camera image height (px)"""
    palm_frame: str = "palm"
    """frame_id of object poses"""
    camera_frame: str = "camera"
    """frame_id of camera images"""
    crane_timeout: float = 40.0
    """longest wait (s, wall clock) of a /crane/reset call"""
    seed: int = 0
    """seed of the sim's random numbers (valve start angle, noise)"""
    randomize_friction: float = 0.0
    """relative spread of geom friction (0 = off)"""
    randomize_damping: float = 0.0
    """relative spread of joint damping (0 = off)"""
    randomize_valve_friction: float = 0.0
    """relative spread of breakaway torques (0 = off)"""
    randomize_mass: float = 0.0
    """relative spread of body masses (0 = off)"""
    sensor_noise: float = 0.0
    """std of motor/valve angle noise (rad; 0 = off)"""


def ros_time(t: float) -> Time:
    """builtin_interfaces/Time of `t` seconds."""
    sec = int(t)
    return Time(sec=sec, nanosec=min(999_999_999, round((t - sec) * 1e9)))


class SimNode(HandNode):
    """The sim as a node; physics runs in its own thread, ROS callbacks in the executor."""

    def __init__(self):
        super().__init__("sim", SimHandConfig)
        self.config = declare_config(self, SimNodeConfig)
        c = self.config
        if c.joint_state_rate <= 0 or c.camera_rate <= 0 or c.real_time_factor < 0:
            raise ValueError("rates must be positive and real_time_factor >= 0")
        randomization = Randomization(friction=c.randomize_friction, damping=c.randomize_damping,
                                      valve_friction=c.randomize_valve_friction,
                                      mass=c.randomize_mass, sensor_noise=c.sensor_noise)
        self.sim = HandSim(c.scene, randomization, seed=c.seed)
        self.crane = SimCrane(self.sim, self._crane_hand_goals, self.get_logger().info) \
            if self.sim.has_object else None
        self.ignored_commands = 0
        self.measured_rtf = 0.0
        self.crane_done = threading.Event()
        self.crane_done.set()

        event, sensor = topics.EVENT_QOS, topics.SENSOR_QOS
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, event)
        self.valve_pub = self.create_publisher(JointState, topics.VALVE_JOINT_STATES, sensor)
        self.truth_pub = self.create_publisher(PoseStamped, topics.SIM_OBJECT_POSE, event)
        self.camera = CameraPublisher(self, self.sim, c.image_width, c.image_height,
                                      c.camera_frame)
        self.pose_pub = self.create_publisher(PoseStamped, topics.OBJECT_POSE, event)
        self.visible_pub = self.create_publisher(Bool, topics.OBJECT_VISIBLE, event)
        self.crane_pub = self.create_publisher(String, topics.CRANE_STATE,
                                               topics.LATCHED_HISTORY_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, event)
        self.create_service(Trigger, topics.CRANE_RESET, self.on_crane_reset,
                            callback_group=ReentrantCallbackGroup())
        self.create_timer(1.0, self.publish_diagnostics)
        self._crane_state = ""
        self._valve_msg = JointState(name=["valve"])
        self._pose_msg = PoseStamped()
        self._pose_msg.header.frame_id = c.palm_frame
        self.start_hand(SimBus(self.sim), SIM_MOTORS, enable=True)
        self._running = True
        self._thread = threading.Thread(target=self.run_physics, daemon=True)
        self._thread.start()

    def now(self) -> float:
        """The controller's clock: sim time (s)."""
        return self.sim.time

    def _crane_hand_goals(self, goals: np.ndarray) -> None:
        self.hand.command(list(MOTOR_NAMES), goals.tolist(), self.now())

    # --- callbacks ---------------------------------------------------------------------------
    def command(self, names: list[str], positions: list[float]) -> tuple[bool, str]:
        """/hand/command, except while a crane reset drives the hand: then counted and ignored."""
        if self.crane and self.crane.running:
            self.ignored_commands += 1
            return True, ""
        return super().command(names, positions)

    def estop(self, active: bool) -> None:
        super().estop(active)
        if active and self.crane:
            self.crane.abort("e-stop")

    def on_crane_reset(self, request: Trigger.Request, response: Trigger.Response):
        """Run the crane sequence in the physics thread and wait for its end."""
        with self.lock:
            if self.crane is None:
                response.success, response.message = False, f"no crane in scene {self.sim.scene}"
                return response
            if self.hand.estopped:
                response.success, response.message = False, "e-stop is latched"
                return response
            if not self.hand.enabled:  # the crane would move the hand: the operator's call
                response.success, response.message = False, "hand torque is off (/hand/enable)"
                return response
            started, message = self.crane.start()
            if not started:
                response.success, response.message = False, message
                return response
            self.crane_done.clear()
        if not self.crane_done.wait(self.config.crane_timeout):
            response.success, response.message = False, "crane reset timed out"
            return response
        if not self._running:
            response.success, response.message = False, "the sim is shutting down"
            return response
        with self.lock:
            done, message = self.crane.result
            response.success, response.message = done, f"crane {self.crane.phase.value}: {message}"
        return response

    # --- physics thread ----------------------------------------------------------------------
    def run_physics(self) -> None:
        """The physics loop; an error in it is logged and shuts the node down. Its end frees
        the renderers here, on the thread whose GL context they use."""
        try:
            self._physics_loop()
        except Exception as error:
            if self.context.ok():  # not the publish race of a normal shutdown
                self.get_logger().fatal(f"physics loop failed: {error!r}")
                self.context.try_shutdown()
        finally:
            with self.lock:
                self.sim.close()

    def _physics_loop(self) -> None:
        c = self.config
        tick = 1.0 / c.joint_state_rate
        camera_period = 1.0 / c.camera_rate
        next_frame = 0.0
        wall_start, sim_start = time.monotonic(), self.sim.time
        ticks = 0
        while self._running and rclpy.ok(context=self.context):
            frame = pose = None
            visible = False
            ticks += 1
            with self.lock:
                # whole timesteps to the next tick, so the mean rate is exact for any timestep
                self.sim.step(max(sim_start + ticks * tick - self.sim.time, 0.0))
                now = self.sim.time
                crane_state = ""
                if self.crane:
                    self.crane.step()
                    crane_state = self.crane.phase.value
                    if not self.crane.running:
                        self.crane_done.set()
                hand = self.cycle()
                reading = self.sim.read() if self.sim.has_valve else None
                frame_due = now >= next_frame
                if frame_due:  # on the camera's own schedule: rounding to ticks averages out
                    next_frame = max(next_frame + camera_period, now)
                    if c.render:
                        frame = self.sim.render(c.image_width, c.image_height)
                    if self.sim.has_object:
                        pose = self.sim.object_pose()
                        visible = self.sim.tag_visible(c.image_width, c.image_height)
            stamp = ros_time(now)
            self.clock_pub.publish(Clock(clock=stamp))
            self.publish_joint_states(hand, stamp)
            if reading is not None:
                self.publish_valve(reading, stamp)
            if crane_state != self._crane_state:
                self._crane_state = crane_state
                self.crane_pub.publish(String(data=crane_state))
            if frame_due:
                self.publish_frame(frame, pose, visible, stamp)
            wall = time.monotonic() - wall_start
            self.measured_rtf = (now - sim_start) / max(wall, 1e-9)
            if c.real_time_factor > 0:
                ahead = (now - sim_start) / c.real_time_factor - wall
                if ahead > 0:
                    time.sleep(ahead)

    def publish_valve(self, reading: SensorReading, stamp: Time) -> None:
        valve = self._valve_msg
        valve.header.stamp = stamp
        valve.position = [reading.valve_angle]
        valve.velocity = [reading.valve_velocity]
        self.valve_pub.publish(valve)

    def publish_pose(self, publisher, pose: tuple[np.ndarray, np.ndarray], stamp: Time) -> None:
        position, quaternion = pose
        msg = self._pose_msg
        msg.header.stamp = stamp
        p, q = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = position.tolist()
        q.w, q.x, q.y, q.z = quaternion.tolist()
        publisher.publish(msg)

    def publish_frame(self, frame: np.ndarray | None, pose, visible: bool, stamp: Time) -> None:
        """Camera-rate output: ground truth, and the image or (fast mode) the object pose if the
        camera would see the tag."""
        if pose is not None:
            self.publish_pose(self.truth_pub, pose, stamp)
        if frame is None:
            if visible:
                self.publish_pose(self.pose_pub, pose, stamp)
            self.visible_pub.publish(Bool(data=visible))
            return
        self.camera.publish(frame, stamp)

    def publish_diagnostics(self) -> None:
        """The sim's own status, then the hand controller's (`sim/hand`, `sim/hand/<joint>`)."""
        with self.lock:
            values = {"scene": self.sim.scene, "sim_time": f"{self.sim.time:.3f}",
                      "real_time_factor": f"{self.measured_rtf:.2f}",
                      "torque": "on" if self.hand.enabled else "off",
                      "estop": str(self.hand.estopped),
                      "ignored_commands": str(self.ignored_commands)}
            level = WARN if self.hand.estopped else OK
            reports = [StatusReport("sim", level, "running", "mujoco", values),
                       *self.hand.report("sim/hand")]
        self.diag_pub.publish(diagnostics(self, reports))

    def make_safe(self) -> None:
        """On exit: stop the physics thread, answer a waiting /crane/reset (so its executor
        thread ends) and leave the simulated servos torque-off."""
        self._running = False
        self._thread.join(5.0)
        self.crane_done.set()
        with self.lock:
            self.hand.enable(False, self.now())


def main(args: list[str] | None = None) -> None:
    run("sim", SimNode, args, threads=3)  # a /crane/reset call waits for the crane in a thread


if __name__ == "__main__":
    main()
