"""The tracker on frames rendered by the MuJoCo sim (mopac_ros.sim.hand_sim, used read-only), with
the sim profile's parameter file: poses against the sim's ground truth, in the pipeline and in
the node over DDS."""

from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image

from apriltag_tracker.calibration import CameraCalibration
from apriltag_tracker.detector import DetectorConfig
from apriltag_tracker.pipeline import ObjectTracker, PipelineConfig
from apriltag_tracker.transforms import (
    make_pose,
    matrix_from_quaternion,
    pose_from_vector,
    quaternion_from_matrix,
    rotation_about,
    rotation_angle_between,
)
from mopac_ros.sim.hand_model.model import TAG_SIZE
from mopac_ros.sim.hand_sim import HandSim
from mopac_ros.tasks import MOTOR_NAMES, SIM_MOTOR_LIMITS
from tests.ros_helpers import NodeProcess, RosProbe, wait_until

SIM_PARAMS_FILE = Path(__file__).parents[2] / "apriltag_tracker" / "config" / "tracker_sim.yaml"
SIM_PARAMS = yaml.safe_load(SIM_PARAMS_FILE.read_text())["apriltag_tracker"]["ros__parameters"]
WIDTH, HEIGHT = 640, 480
SIM_LIMITS = [SIM_MOTOR_LIMITS[name] for name in MOTOR_NAMES]


@pytest.fixture(scope="module")
def sim():
    hand = HandSim("gaiting", seed=0)
    yield hand
    hand.close()


def truth_in_palm(sim: HandSim) -> np.ndarray:
    """The sim's ground-truth T_palm_apple."""
    position, (w, x, y, z) = sim.object_pose()
    return make_pose(matrix_from_quaternion([x, y, z, w]), position)


def place_apple(sim: HandSim, turn: float, drop: float = 0.0) -> None:
    """Turn the apple to `turn` rad about the palm axis (from the scene's orientation; a reset's
    start grasp has a random one) and lower it by `drop` m (out of the fingers, as if hanging
    from the crane's rope)."""
    sim.reset()
    joint = sim.model.joint("apple").qposadr[0]
    qx, qy, qz, qw = quaternion_from_matrix(rotation_about([0, 0, 1], turn))
    sim.data.qpos[joint + 2] -= drop
    sim.data.qpos[joint + 3: joint + 7] = [qw, qx, qy, qz]
    mujoco.mj_forward(sim.model, sim.data)


def sim_tracker(sim: HandSim, width: int = WIDTH, height: int = HEIGHT) -> ObjectTracker:
    """The pipeline configured like the node with tracker_sim.yaml, the sim camera's intrinsics."""
    fx, fy, cx, cy = sim.camera_intrinsics(width, height)
    calibration = CameraCalibration(
        width, height, np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]),
        camera_in_palm=pose_from_vector(SIM_PARAMS["camera_in_palm"]))
    config = PipelineConfig(
        detector=DetectorConfig(tag_ids=SIM_PARAMS["tag_ids"], tag_size=SIM_PARAMS["tag_size"],
                                quad_decimate=SIM_PARAMS["quad_decimate"]),
        tag_in_object={SIM_PARAMS["tag_ids"][0]: pose_from_vector(SIM_PARAMS["tag_in_object"])},
        palm_axis=SIM_PARAMS["palm_axis"], angle_reference=SIM_PARAMS["angle_reference"])
    return ObjectTracker(config, calibration)


def gray_frame(sim: HandSim, width: int = WIDTH, height: int = HEIGHT) -> np.ndarray:
    return cv2.cvtColor(sim.render(width, height), cv2.COLOR_RGB2GRAY)


def pose_errors(pose: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(position error m, rotation error deg)."""
    return (float(np.linalg.norm(pose[:3, 3] - truth[:3, 3])),
            float(np.degrees(rotation_angle_between(pose[:3, :3], truth[:3, :3]))))


def test_sim_parameters_match_the_sim_model(sim):
    sim.reset()
    camera_position, camera_rotation = sim.camera_pose()  # world, optical convention
    palm_origin = sim.data.body("apple").xpos - sim.object_pose()[0]
    np.testing.assert_allclose(pose_from_vector(SIM_PARAMS["camera_in_palm"]),
                               make_pose(camera_rotation, camera_position - palm_origin),
                               atol=1e-6)
    assert SIM_PARAMS["tag_size"] == pytest.approx(TAG_SIZE)
    # The MJCF tag site is pupil-apriltags' tag frame; this tracker's is it turned about y.
    site = sim.model.site("tag")
    w, x, y, z = site.quat
    site_in_apple = make_pose(matrix_from_quaternion([x, y, z, w]), site.pos)
    expected = site_in_apple @ make_pose(rotation_about([0, 1, 0], np.pi), [0, 0, 0])
    np.testing.assert_allclose(pose_from_vector(SIM_PARAMS["tag_in_object"]), expected,
                               atol=1e-9)


def test_apple_pose_in_the_start_grasp_matches_the_ground_truth(sim):
    place_apple(sim, 0.0)
    result = sim_tracker(sim).process(gray_frame(sim), sim.time)
    assert result.visible
    position_error, rotation_error = pose_errors(result.pose, truth_in_palm(sim))
    assert position_error <= 0.005 and rotation_error <= 2.0


def test_apple_turned_two_full_turns_below_the_hand(sim):
    tracker = sim_tracker(sim)
    turns = np.radians(np.arange(0.0, 2 * 360.0 + 1.0, 30.0))
    angles = []
    for i, turn in enumerate(turns):
        place_apple(sim, turn, drop=0.03)
        result = tracker.process(gray_frame(sim), 0.1 * i)
        assert result.visible, f"apple not seen turned {np.degrees(turn):.0f} deg"
        position_error, rotation_error = pose_errors(result.pose, truth_in_palm(sim))
        assert position_error <= 0.005 and rotation_error <= 2.0
        angles.append(result.palm_angle)
    np.testing.assert_allclose(np.array(angles) - angles[0], turns, atol=np.radians(2.0))


GAIT = [(0.0, 0.6, 0.0, 0.0), (0.5, 0.6, 0.0, 0.0)] + [
    (0.5, 0.6, 0.6, 0.6), (0.5, 0.0, 0.6, 0.6), (-0.5, 0.0, 0.6, 0.6), (-0.5, 0.6, 0.6, 0.6),
    (-0.5, 0.6, 0.0, 0.0), (0.5, 0.6, 0.0, 0.0)] * 8
"""Servo goals (rad) of an open-loop finger gait: the apple handed between the power pair and
the precision fingers while the pair twists (it turns the apple several radians)."""


@pytest.mark.parametrize("actions", ["gait", "random"])
def test_the_tracker_sees_the_apple_held_in_a_gaiting_episode(sim, actions):
    """Fingertips cradle the apple's underside; the tag on its post stays in view. Frames at
    the sim profile's 320x240, 2 per 0.2 s action, counted while the apple is held (its centre
    less than the task's 5 cm drop distance below the start grasp)."""
    sim.reset()
    tracker = sim_tracker(sim, 320, 240)
    rng = np.random.default_rng(1)
    start_z = sim.object_pose()[0][2]
    held, errors = 0, []
    for goals in GAIT[:50]:
        sim.set_goals(goals if actions == "gait" else rng.uniform(*zip(*SIM_LIMITS)))
        for _ in range(2):
            sim.step(0.1)
            if sim.object_pose()[0][2] < start_z - 0.05:
                continue
            held += 1
            result = tracker.process(gray_frame(sim, 320, 240), sim.time)
            if result.visible:
                errors.append(pose_errors(result.pose, truth_in_palm(sim)))
    errors = np.array(errors)
    good = (errors[:, 0] <= 0.005) & (errors[:, 1] <= 5.0)
    print(f"{actions}: the apple held in {held} frames, seen in {len(errors)}, {good.sum()} of "
          f"them within 5 mm and 5 deg (a quarter of the pixels of the 640x480 tests)")
    assert held >= 50 and good.sum() >= 0.8 * held
    # Near-frontal views of the small tag at 320x240 can take the wrong solution of the planar
    # ambiguity (~38 deg off, which the 6.1 cm post turns into ~4 cm): rare, not absent.
    assert len(errors) - good.sum() <= 0.05 * held


def test_no_detection_in_the_valve_scene_without_a_tag():
    valve = HandSim("valve", seed=0)
    try:
        tracker = sim_tracker(valve)
        for _ in range(3):
            result = tracker.process(gray_frame(valve), valve.time)
            assert not result.visible and result.observations == []
            valve.step(0.2)
    finally:
        valve.close()


def test_node_with_the_sim_params_file_on_sim_frames(sim, ros_domain_id):
    """The sim profile's tracker: the params file, sim time on /clock, rgb8 frames of the sim's
    camera as the sim node publishes them; poses in the palm frame at the frames' stamps."""
    fx, fy, cx, cy = sim.camera_intrinsics(WIDTH, HEIGHT)
    info = CameraInfo(width=WIDTH, height=HEIGHT, distortion_model="plumb_bob", d=[0.0] * 5,
                      k=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
                      r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                      p=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    frames = []  # (sim-time stamp, rendered RGB frame, ground truth)
    for i, turn in enumerate(np.radians([0.0, 90.0, 180.0])):
        place_apple(sim, turn)
        frames.append((100 + i, sim.render(WIDTH, HEIGHT), truth_in_palm(sim)))
    args = ["--ros-args", "--params-file", str(SIM_PARAMS_FILE), "-p", "diagnostics_period:=0.5"]
    with NodeProcess("apriltag_tracker.tracker", ros_domain_id, args=args), \
            RosProbe(ros_domain_id) as probe:
        poses = probe.collect("/object/pose", PoseStamped)
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        clock = probe.publisher("/clock", Clock)
        infos = probe.publisher("/camera/camera_info", CameraInfo)
        images = probe.publisher("/camera/image_raw", Image)
        sim_seconds = iter(np.arange(100.0, 10**6, 0.1))

        def send(frame_index: int) -> None:
            now = float(next(sim_seconds))
            clock.publish(Clock(clock=Time(sec=int(now), nanosec=int(now % 1 * 1e9))))
            seconds, rgb, _ = frames[frame_index]
            image = Image(height=HEIGHT, width=WIDTH, encoding="rgb8", step=3 * WIDTH,
                          data=rgb.tobytes())
            image.header.stamp.sec, image.header.frame_id = seconds, "camera"
            info.header = image.header
            infos.publish(info)
            images.publish(image)

        for index, (seconds, _, truth) in enumerate(frames):
            wait_until(lambda i=index, s=seconds: send(i) or any(
                p.header.stamp.sec == s for p in poses), 60, 0.1, f"the pose of frame {index}")
            msg = next(p for p in poses if p.header.stamp.sec == seconds)
            assert msg.header.frame_id == "palm"
            p, o = msg.pose.position, msg.pose.orientation
            pose = make_pose(matrix_from_quaternion([o.x, o.y, o.z, o.w]), [p.x, p.y, p.z])
            position_error, rotation_error = pose_errors(pose, truth)
            assert position_error <= 0.005 and rotation_error <= 2.0
        # /diagnostics runs on the sim clock (use_sim_time in the file) and reports the angle.
        mark = len(diagnostics)
        report = wait_until(lambda: send(2) or next(
            (d for d in diagnostics[mark:] if d.status[0].level == b"\x00"), None),
            60, 0.1, "an OK status on sim time after the last frame")
        assert 100 <= report.header.stamp.sec < 10**5  # sim time, not the wall clock
        values = {kv.key: kv.value for kv in report.status[0].values}
        assert float(values["palm_angle"]) == pytest.approx(np.pi, abs=np.radians(2.0))
