"""The sim node over real DDS: commands move the fingers, clock pacing, e-stop, crane resets."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import SetBool, Trigger

from tests.ros_helpers import NodeProcess, RosProbe, seconds, wait_until

RELIABLE_1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEEP_BEST_EFFORT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
STATES = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)


def command(names: list[str], positions: list[float]) -> JointState:
    return JointState(name=names, position=positions)


def status_value(diagnostics: DiagnosticArray, key: str) -> str | None:
    """`key` of the sim's status in one /diagnostics message."""
    return {kv.key: kv.value for kv in diagnostics.status[0].values}.get(key)


def test_commands_move_fingers_clock_runs_at_the_factor_and_estop_cuts_torque(ros_domain_id):
    with NodeProcess("mopac_ros.sim", ros_domain_id,
                     params={"scene": "valve", "render": False, "real_time_factor": 3.0}) as node, \
            RosProbe(ros_domain_id) as probe:
        # best effort like the publisher, with a history deep enough that a loaded CPU's late
        # callbacks do not drop messages
        states = probe.collect("/hand/joint_states", JointState, DEEP_BEST_EFFORT)
        clock = probe.collect("/clock", Clock)
        wait_until(lambda: len(states) > 5 and len(clock) > 5, 60, what="sim topics")
        pub = probe.publisher("/hand/command", JointState, RELIABLE_1)
        # a malformed and a NaN command are dropped; the node keeps running
        pub.publish(command(["finger", "thumb"], [1.0]))
        pub.publish(command(["finger"], [float("nan")]))
        pub.publish(command(["finger", "thumb"], [0.6, 0.4]))

        def moved():
            position = dict(zip(states[-1].name, states[-1].position, strict=True))
            return abs(position["finger"] - 0.6) < 0.05 and abs(position["thumb"] - 0.4) < 0.05
        wait_until(moved, 30, what="fingers at their goals")
        assert node.alive()
        # /clock advances at the requested factor (measured over 4 s of wall time): pacing never
        # runs ahead of it; a loaded CPU may hold it back a little, never down to 1x
        wall0, sim0 = time.monotonic(), seconds(clock[-1].clock)
        wait_until(lambda: time.monotonic() - wall0 > 4.0, 10)
        factor = (seconds(clock[-1].clock) - sim0) / (time.monotonic() - wall0)
        assert 0.6 * 3.0 < factor < 1.1 * 3.0
        # joint states at joint_state_rate (100 Hz) of sim time, whatever the physics timestep
        # (single periods are whole timesteps; a span of 10 averages them): the median span, so
        # that a message lost on the way does not count
        stamps = np.array([seconds(m.header.stamp) for m in states[-100:]])
        assert np.median(stamps[10:] - stamps[:-10]) / 10 == pytest.approx(0.01, rel=0.05)
        # e-stop: torque off (zero effort, the latched /hand/torque_enabled false) and enable
        # refused while latched; the release leaves torque off until /hand/enable
        torque = probe.collect("/hand/torque_enabled", Bool, LATCHED)
        wait_until(lambda: torque, 30, what="the latched torque state")
        assert [m.data for m in torque] == [True]
        estop = probe.publisher("/estop", Bool, LATCHED)
        estop.publish(Bool(data=True))
        wait_until(lambda: all(e == 0.0 for e in states[-1].effort), 30, what="torque off")
        wait_until(lambda: len(torque) == 2, 30, what="torque off on the topic")
        refused = probe.call(SetBool, "/hand/enable", SetBool.Request(data=True))
        assert not refused.success and "e-stop" in refused.message
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        estop.publish(Bool(data=False))
        wait_until(lambda: diagnostics and status_value(diagnostics[-1], "estop") == "False", 30,
                   what="the release in /diagnostics")
        assert status_value(diagnostics[-1], "torque") == "off"
        assert all(e == 0.0 for e in states[-1].effort)
        assert [m.data for m in torque] == [True, False]
        assert probe.call(SetBool, "/hand/enable", SetBool.Request(data=True)).success
        wait_until(lambda: len(torque) == 3, 30, what="torque on on the topic")
        assert [m.data for m in torque] == [True, False, True]
    assert node.proc.returncode == 0, node.output()


def test_crane_reset_returns_the_dropped_apple_to_the_grasp(ros_domain_id):
    params = {"scene": "gaiting", "render": False, "real_time_factor": 0.0}
    with NodeProcess("mopac_ros.sim", ros_domain_id, params=params) as node, \
            RosProbe(ros_domain_id) as probe:
        poses = probe.collect("/object/pose", PoseStamped)
        truth = probe.collect("/sim/object_pose", PoseStamped)
        visible = probe.collect("/object/visible", Bool)
        crane = probe.collect("/crane/state", String, STATES)
        wait_until(lambda: poses and truth and visible and crane, 60, what="object topics")
        start_z = truth[-1].pose.position.z
        pub = probe.publisher("/hand/command", JointState, RELIABLE_1)
        pub.publish(command(["pair", "finger", "thumb"], [0.0, 0.0, 0.0]))
        wait_until(lambda: truth[-1].pose.position.z < start_z - 0.2, 30, what="the drop")
        wait_until(lambda: not visible[-1].data, 30, what="the tag out of sight")
        reply = probe.call(Trigger, "/crane/reset", Trigger.Request(), timeout=60)
        assert reply.success, reply.message
        assert abs(truth[-1].pose.position.z - start_z) < 0.01
        wait_until(lambda: visible[-1].data, 30, what="the tag back in sight")
        seen = [m.data for m in crane]
        assert "lifting" in seen and "lowering" in seen and seen[-1] == "idle"
    assert node.proc.returncode == 0, node.output()


def test_rendered_camera_frames_show_the_tag_at_its_true_distance(ros_domain_id):
    from sensor_msgs.msg import CameraInfo, Image

    from apriltag_tracker.detector import SafeDetector as Detector
    from mopac_ros.sim.hand_model.model import TAG_ID, TAG_SIZE

    params = {"scene": "gaiting", "render": True, "camera_rate": 5.0, "real_time_factor": 1.0}
    with NodeProcess("mopac_ros.sim", ros_domain_id, params=params) as node, \
            RosProbe(ros_domain_id) as probe:
        images = probe.collect("/camera/image_raw", Image, qos_profile_sensor_data)
        infos = probe.collect("/camera/camera_info", CameraInfo, qos_profile_sensor_data)
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        wait_until(lambda: images and infos and diagnostics, 60, what="camera and diagnostics")
        image, info = images[-1], infos[-1]
        assert (image.width, image.height, image.encoding) == (640, 480, "rgb8")
        rgb = np.frombuffer(bytes(image.data), np.uint8).reshape(image.height, image.width, 3)
        gray = (rgb @ np.array([0.299, 0.587, 0.114])).astype(np.uint8)
        k = info.k
        detections = Detector(families="tag36h11").detect(
            gray, estimate_tag_pose=True, camera_params=(k[0], k[4], k[2], k[5]),
            tag_size=TAG_SIZE)
        assert [d.tag_id for d in detections] == [TAG_ID]
        assert np.linalg.norm(detections[0].pose_t) == pytest.approx(0.30, abs=0.01)
        status = diagnostics[-1].status[0]
        assert status.name == "sim" and {kv.key for kv in status.values} >= {"sim_time", "torque"}
    assert node.proc.returncode == 0, node.output()


def test_estop_during_a_crane_reset_aborts_it_and_cuts_torque(ros_domain_id):
    params = {"scene": "gaiting", "render": False, "real_time_factor": 2.0}
    with NodeProcess("mopac_ros.sim", ros_domain_id, params=params) as node, \
            RosProbe(ros_domain_id) as probe:
        states = probe.collect("/hand/joint_states", JointState, qos_profile_sensor_data)
        crane = probe.collect("/crane/state", String, STATES)
        wait_until(lambda: states and crane, 60, what="sim topics")
        client = probe.node.create_client(Trigger, "/crane/reset")
        wait_until(client.service_is_ready, 30, what="/crane/reset")
        future = client.call_async(Trigger.Request())
        wait_until(lambda: crane[-1].data == "lifting", 30, what="the crane lifting")
        estop = probe.publisher("/estop", Bool, LATCHED)
        estop.publish(Bool(data=True))
        wait_until(future.done, 30, what="the aborted reset's reply")
        assert not future.result().success and "fault" in future.result().message
        wait_until(lambda: crane[-1].data == "fault", 10, what="crane state fault")
        wait_until(lambda: all(e == 0.0 for e in states[-1].effort), 10, what="torque off")
        # released, the crane does not switch the servos on by itself: the operator does
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        estop.publish(Bool(data=False))
        wait_until(lambda: diagnostics and status_value(diagnostics[-1], "estop") == "False", 30,
                   what="the release in /diagnostics")
        refused = probe.call(Trigger, "/crane/reset", Trigger.Request(), timeout=60)
        assert not refused.success and "torque is off" in refused.message
        assert all(e == 0.0 for e in states[-1].effort)
        assert probe.call(SetBool, "/hand/enable", SetBool.Request(data=True)).success
        reply = probe.call(Trigger, "/crane/reset", Trigger.Request(), timeout=60)
        assert reply.success, reply.message
    assert node.proc.returncode == 0, node.output()


def test_a_rendering_sim_shuts_down_without_a_gl_traceback(ros_domain_id):
    """The renderer's GL context belongs to the physics thread; freed anywhere else (the
    garbage collector on the main thread at exit) EGL fails with EGL_BAD_ACCESS."""
    from sensor_msgs.msg import Image

    params = {"scene": "valve", "render": True, "camera_rate": 20.0, "image_width": 160,
              "image_height": 120, "real_time_factor": 1.0}
    with NodeProcess("mopac_ros.sim", ros_domain_id, params=params) as node, \
            RosProbe(ros_domain_id) as probe:
        images = probe.collect("/camera/image_raw", Image, qos_profile_sensor_data)
        wait_until(lambda: len(images) >= 3, 60, what="rendered frames")
        assert node.stop() == 0
    output = node.output()
    assert "EGL" not in output and "Traceback" not in output, output
