"""The tracker node over real DDS: topic input, an own video-file source, camera loss."""

import contextlib
from pathlib import Path

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Bool

from apriltag_tracker.calibration import save_calibration
from apriltag_tracker.image_codec import image_fields
from apriltag_tracker.synthetic import look_at_pose, pinhole_calibration, render_tag
from apriltag_tracker.transforms import matrix_from_quaternion, rotation_angle_between
from tests.ros_helpers import NodeProcess, RosProbe, ros_env, seconds, wait_until

CAMERA = pinhole_calibration(640, 480, focal_px=600.0)
CONFIG = Path(__file__).parents[2] / "apriltag_tracker" / "config"
DEFAULT_PARAMS_FILE = CONFIG / "tracker.yaml"
FASTDDS_PROFILE = CONFIG / "fastdds_large_images.xml"
TAG = {"tag_ids": [4], "tag_size": 0.04}
TRUTH = look_at_pose(0.45, 0.3, -0.2, 0.8, offset_xy=(0.03, -0.02))


def camera_info() -> CameraInfo:
    msg = CameraInfo(width=CAMERA.width, height=CAMERA.height, distortion_model="plumb_bob")
    msg.k = CAMERA.camera_matrix.reshape(-1).tolist()
    msg.p = CAMERA.projection.reshape(-1).tolist()
    msg.d = [0.0] * 5
    return msg


def image_msg(frame: np.ndarray, probe: RosProbe, sec: int) -> Image:
    msg = Image()
    msg.header.frame_id = "test_camera"
    msg.header.stamp.sec = sec
    msg.encoding, msg.height, msg.width, msg.step, msg.data = image_fields(frame)
    return msg


def last_status(diagnostics: list):
    return diagnostics[-1].status[0] if diagnostics else None


def assert_pose_matches(msg: PoseStamped, truth: np.ndarray) -> None:
    p = msg.pose.position
    assert np.linalg.norm([p.x - truth[0, 3], p.y - truth[1, 3], p.z - truth[2, 3]]) < 0.005
    o = msg.pose.orientation
    rotation = matrix_from_quaternion([o.x, o.y, o.z, o.w])
    assert np.degrees(rotation_angle_between(rotation, truth[:3, :3])) < 2.0


def test_topic_input_poses_visibility_bad_images_and_camera_loss(ros_domain_id):
    tagged = render_tag(CAMERA, TRUTH, tag_id=4, tag_size=0.04)
    blank = np.full((480, 640, 3), 200, np.uint8)
    params = {**TAG, "diagnostics_period": 0.3, "frame_timeout": 1.0}
    with NodeProcess("apriltag_tracker.tracker", ros_domain_id, params) as node, \
            RosProbe(ros_domain_id) as probe:
        poses = probe.collect("/object/pose", PoseStamped)
        visible = probe.collect("/object/visible", Bool)
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        annotated = probe.collect("/apriltag/image_annotated", Image)
        images = probe.publisher("/camera/image_raw", Image)
        infos = probe.publisher("/camera/camera_info", CameraInfo)
        frame_seconds = iter(range(1, 10**6))

        def send(frame: np.ndarray) -> int:
            sec = next(frame_seconds)
            infos.publish(camera_info())
            images.publish(image_msg(frame, probe, sec))
            return sec

        # Images before any camera_info: not visible, and the missing calibration reported.
        wait_until(lambda: images.publish(image_msg(tagged, probe, 1)) or (
            visible and any("no calibration" in d.status[0].message for d in diagnostics)),
            60, 0.1, "not visible without camera_info")
        assert not any(v.data for v in visible) and not poses
        wait_until(lambda: send(tagged) and poses and annotated and visible[-1].data, 60, 0.1,
                   "a pose, a visible flag and an annotated image")
        assert_pose_matches(poses[-1], TRUTH)
        assert poses[-1].header.frame_id == "test_camera" and poses[-1].header.stamp.sec > 0
        assert visible[-1].data
        assert (annotated[-1].encoding, annotated[-1].width) == ("bgr8", 640)

        # Frames without the tag: visible false, and no pose carries their stamps.
        blank_stamps = set()
        wait_until(lambda: blank_stamps.add(send(blank)) or
                   sum(not v.data for v in visible) >= 5, 30, 0.1, "visible false")
        assert not {p.header.stamp.sec for p in poses} & blank_stamps

        # A malformed image is dropped and reported; the node keeps tracking.
        broken = image_msg(tagged, probe, 0)
        broken.data = bytes(100)
        mark = len(diagnostics)
        wait_until(lambda: images.publish(broken) or (send(tagged) and any(
            d.status[0].level == b"\x01" and "dropped image" in d.status[0].message
            for d in diagnostics[mark:])), 30, 0.1, "a warning about the dropped image")
        count = len(poses)
        wait_until(lambda: send(tagged) and len(poses) > count, 30, 0.1, "tracking again")
        assert node.alive()

        # Camera loss: no frames -> ERROR; frames again -> OK.
        wait_until(lambda: (s := last_status(diagnostics)) and s.level == b"\x02"
                   and "camera lost" in s.message, 30, 0.1, "camera loss reported")
        wait_until(lambda: send(tagged) and (s := last_status(diagnostics))
                   and s.level == b"\x00", 30, 0.1, "recovery reported")
        values = {kv.key: kv.value for kv in last_status(diagnostics).values}
        assert float(values["frame_rate_hz"]) > 0 and float(values["detection_rate"]) > 0.5
        assert float(values["latency_ms"]) >= 0.0
        assert node.alive()


def test_video_file_source_opened_when_it_appears_and_played_at_its_rate(
        ros_domain_id, tmp_path):
    calibration_file = tmp_path / "camera.yaml"
    save_calibration(CAMERA, calibration_file)
    video = tmp_path / "clip.avi"
    fps, count = 15.0, 15
    params = {**TAG, "source": str(video), "calibration_file": str(calibration_file),
              "diagnostics_period": 0.3, "retry_interval": 0.3}
    with NodeProcess("apriltag_tracker.tracker", ros_domain_id, params) as node, \
            RosProbe(ros_domain_id) as probe:
        poses = probe.collect("/object/pose", PoseStamped)
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        # The file is not there yet: reported, retried, no crash.
        wait_until(lambda: (s := last_status(diagnostics)) and s.level == b"\x02"
                   and "does not exist" in s.message, 60, 0.1, "missing camera reported")
        assert node.alive()
        partial = tmp_path / "writing.avi"
        writer = cv2.VideoWriter(str(partial), cv2.VideoWriter_fourcc(*"MJPG"), fps, (640, 480))
        for _ in range(count):
            frame = render_tag(CAMERA, TRUTH, tag_id=4, tag_size=0.04)
            writer.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
        writer.release()
        partial.rename(video)
        wait_until(lambda: len(poses) >= count, 60, 0.1, f"{count} poses from the video")
        wait_until(lambda: (s := last_status(diagnostics)) and "end of video" in s.message,
                   30, 0.1, "end of the video reported")
        assert len(poses) == count  # every frame once, no replay after the end
        for msg in poses:
            assert_pose_matches(msg, TRUTH)
            assert msg.header.frame_id == "camera_optical_frame"
        stamps = [seconds(m.header.stamp) for m in poses]
        assert stamps[-1] - stamps[0] >= (count - 1) / fps * 0.95  # paced, never early


def test_synthetic_dry_run_with_the_default_params_file(ros_domain_id):
    # The shipped parameter file, then overrides, the way a lab starts the node.
    args = ["--ros-args", "--params-file", str(DEFAULT_PARAMS_FILE), "-p", "source:=synthetic",
            "-p", "fps:=20.0", "-p", "diagnostics_period:=0.3"]
    with NodeProcess("apriltag_tracker.tracker", ros_domain_id, args=args), \
            RosProbe(ros_domain_id) as probe:
        poses = probe.collect("/object/pose", PoseStamped)
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        wait_until(lambda: len(poses) >= 10, 60, 0.1, "poses of the synthetic tag")
        assert all(abs(p.pose.position.z - 0.4) < 0.005 for p in poses)
        wait_until(lambda: (s := last_status(diagnostics)) and s.level == b"\x00", 30, 0.1,
                   "an OK status")
        values = {kv.key: kv.value for kv in last_status(diagnostics).values}
        assert values["camera"] == "synthetic turning tag" and values["palm_angle"]


def test_bad_parameters_stop_the_node_with_a_clear_message(ros_domain_id):
    with NodeProcess("apriltag_tracker.tracker", ros_domain_id, {"source": "0"}) as node:
        wait_until(lambda: not node.alive(), 60, 0.1, "the node to exit")
        assert node.proc.returncode == 1
        assert "needs `calibration_file`" in node.output()


def test_reliable_image_subscription_tracks_every_frame(ros_domain_id):
    # 640x480 rgb8 frames are ~1 MB: best effort over Fast DDS loses many of them on this
    # machine (bench/bench_apriltag.py --node); reliable at both ends loses none.
    rgb = cv2.cvtColor(render_tag(CAMERA, TRUTH, tag_id=4, tag_size=0.04), cv2.COLOR_GRAY2RGB)
    params = {**TAG, "image_reliable": True, "publish_annotated": False}
    with NodeProcess("apriltag_tracker.tracker", ros_domain_id, params), \
            RosProbe(ros_domain_id) as probe:
        poses = probe.collect("/object/pose", PoseStamped, 50)
        infos = probe.publisher("/camera/camera_info", CameraInfo)
        images = probe.publisher("/camera/image_raw", Image, 50)
        infos.publish(camera_info())
        wait_until(lambda: infos.publish(camera_info()) or images.publish(
            image_msg(rgb, probe, 1)) or poses, 60, 0.2, "the first pose")
        count = 30
        for sec in range(2, 2 + count):  # each frame once, the next when its pose is back
            images.publish(image_msg(rgb, probe, sec))
            wait_until(lambda s=sec: poses[-1].header.stamp.sec == s, 10, 0.005,
                       f"the pose of frame {sec}")
        stamps = [p.header.stamp.sec for p in poses if p.header.stamp.sec >= 2]
        assert stamps == list(range(2, 2 + count))  # every frame, once, in order


def tracked_fraction(ros_domain_id: int, fastdds_profile: str | None, count: int = 45,
                     rate: float = 15.0) -> float:
    """Share of `count` best-effort 640x480 frames from another process that got a pose."""
    extra = {"FASTRTPS_DEFAULT_PROFILES_FILE": fastdds_profile} if fastdds_profile else {}
    env = ros_env(ros_domain_id, **extra)
    with NodeProcess("apriltag_tracker.tracker", ros_domain_id, {**TAG}, env=env) as tracker, \
            RosProbe(ros_domain_id) as probe:
        poses = probe.collect("/object/pose", PoseStamped, 100)
        wait_until(lambda: probe.node.count_subscribers("/camera/image_raw"), 60, 0.1,
                   "the tracker's image subscription")
        publisher = NodeProcess(str(Path(__file__).with_name("image_publisher.py")),
                                ros_domain_id, args=[str(count), str(rate)], env=env)
        with publisher:
            wait_until(lambda: publisher.proc.poll() is not None, 60, 0.1, "the publisher")
        assert publisher.proc.returncode == 0, publisher.output()
        # the last frame's pose may still be on its way (or that frame was lost: then go on)
        with contextlib.suppress(TimeoutError):
            wait_until(lambda: poses and poses[-1].header.stamp.sec == count, 10, 0.05)
        assert tracker.alive()
    return len({p.header.stamp.sec for p in poses}) / count


def test_shared_memory_profile_delivers_best_effort_frames(ros_domain_id):
    # The default transports lose many ~1 MB best-effort samples between processes (how many
    # depends on the machine's load, so that is not asserted); the shipped Fast DDS profile (a
    # shared-memory segment for whole images) loses next to none.
    assert tracked_fraction(ros_domain_id, str(FASTDDS_PROFILE)) >= 0.95
