"""The hardware twin node: a MuJoCo scene at real time behind the robot's emulated Dynamixel
buses, for the `real` profile's own nodes (bringup/config/twin.yaml).

    python -m mopac_ros.sim.twin_node --ros-args -p scene:=gaiting -p link_dir:=/tmp/twin

A physics thread steps `Twin` (mopac_ros.sim.twin) to the wall clock, one timestep at a time;
a child process renders and publishes the camera (`CameraProcess`): MuJoCo's renderer and a
frame's publication hold the GIL for tens of ms, which stalled the buses' replies beyond the
drivers' timeouts. The buses serve on ptys, linked as
LINK_DIR/hand, LINK_DIR/valve and LINK_DIR/crane (the ports of the hand driver, valve encoder
and crane); LINK_DIR/ready appears once they serve. Publishes /camera/image_raw and
/camera/camera_info (as a camera driver), the scene's ground truth on /twin/joint_states (hand
joints, `valve`, `winch` in m) and, with an object, /sim/object_pose (palm frame, as the sim
node), and /diagnostics (every servo's torque, goal, present position, current, hardware
error). Faults come on /twin/fault (std_msgs/String, a YAML mapping, see `Twin.inject`:
`{servo: 11, load: -3.0}`, `{drop_object: true}`, `{clear: true}`). It never sends an
instruction: on exit it logs every servo's Torque Enable as the drivers left it.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path

import mujoco
import numpy as np
import rclpy
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from mopac_ros.sim.camera import CameraPublisher
from mopac_ros.sim.hand_sim import HandSim
from mopac_ros.sim.twin import BUSES, Twin
from ros_support import topics
from ros_support.node import SafeNode, declare_config, diagnostics, run
from ros_support.report import OK, WARN, StatusReport

CAMERA_NICENESS = 10
"""Niceness of the camera process: below the buses, whose replies are timed."""


@dataclass
class TwinNodeConfig:
    """Parameters of the twin node (each one a read-only ROS parameter of the same name)."""

    scene: str = "valve"
    """MJCF scene: valve, knob or gaiting"""
    link_dir: str = ""
    """folder for the bus links hand, valve, crane and the `ready` file ('' = none; the ptys'
    paths are logged)"""
    seed: int = 0
    """seed of the scene's random numbers (valve start angle)"""
    overload_time: float = 2.0
    """s at the current limit before a servo latches Overload"""
    render: bool = True
    """render and publish the camera"""
    camera_rate: float = 10.0
    """Hz, camera frames"""
    image_width: int = 320
    """camera image width (px)"""
    image_height: int = 240
    """camera image height (px)"""
    camera_frame: str = "camera"
    """frame_id of camera images"""
    palm_frame: str = "palm"
    """frame_id of ground-truth object poses"""
    truth_rate: float = 50.0
    """Hz, /twin/joint_states"""


class TwinNode(SafeNode):
    """Thin ROS shell around `Twin`; the physics runs in its own thread."""

    def __init__(self) -> None:
        super().__init__("twin")
        self.config = c = declare_config(self, TwinNodeConfig)
        if c.camera_rate <= 0 or c.truth_rate <= 0:
            raise ValueError("camera_rate and truth_rate must be positive")
        self.twin = Twin(c.scene, seed=c.seed, overload_time=c.overload_time).start()
        self.camera = CameraProcess(c) if c.render else None
        self.truth_pub = self.create_publisher(JointState, topics.TWIN_JOINT_STATES,
                                               topics.SENSOR_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, topics.SIM_OBJECT_POSE,
                                              topics.EVENT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.EVENT_QOS)
        self.create_subscription(String, topics.TWIN_FAULT, self.on_fault, topics.EVENT_QOS)
        self.create_timer(1.0, self.on_diagnostics)
        self.faults: list[str] = []
        self.measured_rtf = 0.0
        self._running = True
        self._links: list[Path] = []
        for name in BUSES:
            path = self.twin.buses[name].path
            self.get_logger().info(f"{name} bus (ids {sorted(self.twin.buses[name].servos)}) "
                                   f"on {path}")
            if c.link_dir:
                self._links.append(_link(Path(c.link_dir) / name, path))
        self._thread = threading.Thread(target=self.run_physics, daemon=True)
        self._thread.start()

    def on_fault(self, msg: String) -> None:
        try:
            fault = yaml.safe_load(msg.data)
            if not isinstance(fault, dict):
                raise ValueError(f"a fault is a YAML mapping, not {msg.data!r}")
            note = self.twin.inject(fault)
        except (ValueError, yaml.YAMLError) as error:
            self.get_logger().error(f"fault not injected: {error}")
            return
        self.faults.append(note)
        self.get_logger().warning(f"fault injected: {note}")

    # --- physics thread ----------------------------------------------------------------------
    def run_physics(self) -> None:
        """The physics loop; an error in it is logged and shuts the node down."""
        try:
            self._physics_loop()
        except Exception as error:
            if self.context.ok():
                self.get_logger().fatal(f"physics loop failed: {error!r}")
                self.context.try_shutdown()

    def _physics_loop(self) -> None:
        c, twin = self.config, self.twin
        timestep = twin.sim.timestep
        start = time.monotonic()
        twin.advance(start)
        sim_start = twin.sim.time
        if c.link_dir:
            ready = Path(c.link_dir) / "ready"
            ready.write_text("".join(f"{n}: {twin.buses[n].path}\n" for n in BUSES))
            self._links.append(ready)
            self.get_logger().info(f"buses ready, linked in {c.link_dir}")
        next_frame = next_truth = start
        while self._running and rclpy.ok(context=self.context):
            now = time.monotonic()
            twin.advance(now)
            self.measured_rtf = (twin.sim.time - sim_start) / max(now - start, 1e-9)
            stamp = self.get_clock().now().to_msg()
            if now >= next_truth:
                next_truth = max(next_truth + 1.0 / c.truth_rate, now)
                names, positions = twin.truth()
                msg = JointState(name=names, position=positions)
                msg.header.stamp = stamp
                self.truth_pub.publish(msg)
            if now >= next_frame:
                next_frame = max(next_frame + 1.0 / c.camera_rate, now)
                if twin.sim.has_object:
                    self.publish_pose(stamp)
                if self.camera is not None:  # skipped while the last frame still renders
                    self.camera.request(twin.sim.data.qpos.copy(), stamp)
            ahead = start + (round((twin.sim.time - sim_start) / timestep) + 1) * timestep \
                - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)

    def publish_pose(self, stamp: Time) -> None:
        position, quaternion = self.twin.sim.object_pose()
        msg = PoseStamped()
        msg.header.stamp, msg.header.frame_id = stamp, self.config.palm_frame
        p, q = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = position.tolist()
        q.w, q.x, q.y, q.z = quaternion.tolist()
        self.pose_pub.publish(msg)

    def on_diagnostics(self) -> None:
        values = {"scene": self.twin.sim.scene, "real_time_factor": f"{self.measured_rtf:.2f}",
                  "faults_injected": str(len(self.faults)), **self.twin.report()}
        torque = self.twin.torque_states()
        level = OK if self.measured_rtf > 0.9 else WARN
        message = f"servos with torque on: {sorted(i for i, on in torque.items() if on)}"
        report = StatusReport("twin", level, message, "mujoco", values)
        self.diag_pub.publish(diagnostics(self, [report]))

    def make_safe(self) -> None:
        """Log every servo's Torque Enable as the drivers left it, stop the physics, close the
        buses and remove the links."""
        torque = self.twin.torque_states()
        print("servo torque at exit: " + ", ".join(
            f"{i} {'on' if on else 'off'}" for i, on in sorted(torque.items())), flush=True)
        self._running = False
        self._thread.join(5.0)
        if self.camera is not None:
            self.camera.close()
        self.twin.close()
        for link in self._links:
            link.unlink(missing_ok=True)


class CameraProcess:
    """The camera in a child process: `request(qpos, stamp)` has it render the scene at those
    joint positions and publish the frame with that stamp, unless it is still busy with the
    last one (False then). The child ends with `close()` or when its pipe closes."""

    def __init__(self, config: TwinNodeConfig) -> None:
        context = multiprocessing.get_context("spawn")  # no fork of this threaded process
        self._pipe, child = context.Pipe()
        args = (child, config.scene, config.image_width, config.image_height,
                config.camera_frame)
        self._process = context.Process(target=_camera_loop, args=args, name="twin-camera",
                                        daemon=True)
        self._process.start()
        child.close()
        self._busy = False

    def request(self, qpos: np.ndarray, stamp: Time) -> bool:
        if self._busy and not self._pipe.poll():
            return False
        if self._busy:
            self._pipe.recv()
        self._pipe.send((qpos, stamp.sec, stamp.nanosec))
        self._busy = True
        return True

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._pipe.send(None)
        self._process.join(5.0)
        if self._process.is_alive():
            self._process.kill()
        self._pipe.close()


def _camera_loop(pipe: Connection, scene: str, width: int, height: int, frame_id: str) -> None:
    """The camera process: its own copy of the scene and node `twin_camera`, niced and with one
    software-rendering thread (Mesa's llvmpipe would take every core for each frame), so the
    twin's buses answer in time. It ignores SIGINT (bringup signals the twin's whole process
    group): the twin closes it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.nice(CAMERA_NICENESS)
    os.environ.setdefault("LP_NUM_THREADS", "1")
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("twin_camera")
    sim = HandSim(scene)
    camera = CameraPublisher(node, sim, width, height, frame_id)
    try:
        while (item := pipe.recv()) is not None:
            qpos, sec, nanosec = item
            sim.data.qpos[:] = qpos
            mujoco.mj_forward(sim.model, sim.data)
            camera.publish(sim.render(width, height), Time(sec=sec, nanosec=nanosec))
            pipe.send(True)
    except (EOFError, OSError):  # the twin is gone
        pass
    finally:
        sim.close()
        node.destroy_node()
        rclpy.try_shutdown()


def _link(link: Path, target: str) -> Path:
    """Make (or replace, atomically) the symlink `link` -> `target`."""
    link.parent.mkdir(parents=True, exist_ok=True)
    tmp = link.with_name(f".{link.name}.{os.getpid()}")
    if tmp.is_symlink():
        tmp.unlink()
    tmp.symlink_to(target)
    tmp.replace(link)
    return link


def main(args: list[str] | None = None) -> None:
    sys.setswitchinterval(0.001)  # a bus thread woken by a request gets the GIL within 1 ms
    run("twin", TwinNode, args, threads=2)


if __name__ == "__main__":
    main()
