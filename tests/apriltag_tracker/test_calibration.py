"""camera_info YAML round trip, errors, resolution scaling, and undistortion before detection."""

import numpy as np
import pytest

from apriltag_tracker.calibration import (
    CalibrationError,
    CameraCalibration,
    Undistorter,
    load_calibration,
    save_calibration,
)
from apriltag_tracker.detector import DetectorConfig
from apriltag_tracker.pipeline import ObjectTracker, PipelineConfig
from apriltag_tracker.synthetic import look_at_pose, pinhole_calibration, render_tag
from apriltag_tracker.transforms import make_pose, rotation_about, rotation_angle_between

# As written by ROS camera_calibration (cameracalibrator) for a monocular camera.
ROS_CAMERA_INFO_YAML = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [612.5, 0.0, 321.2, 0.0, 611.9, 238.7, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.21, 0.05, 0.001, -0.0005, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [540.1, 0.0, 320.4, 0.0, 0.0, 580.3, 237.9, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


def test_loads_a_ros_camera_info_file(tmp_path):
    path = tmp_path / "camera.yaml"
    path.write_text(ROS_CAMERA_INFO_YAML)
    calibration = load_calibration(path)
    assert (calibration.width, calibration.height) == (640, 480)
    assert calibration.camera_matrix[0, 0] == 612.5 and calibration.camera_matrix[1, 2] == 238.7
    assert calibration.distortion[0] == -0.21
    assert calibration.rectified_params == (540.1, 580.3, 320.4, 237.9)
    assert calibration.camera_in_palm is None and calibration.is_distorted


def test_round_trip_with_camera_in_palm(tmp_path):
    original = CameraCalibration(
        width=1280, height=720,
        camera_matrix=np.array([[900.0, 0, 640.5], [0, 901.0, 359.5], [0, 0, 1]]),
        distortion=np.array([0.1, -0.02, 0.001, 0.002, 0.003]), camera_name="lab_cam",
        camera_in_palm=make_pose(rotation_about([0.3, -1, 0.2], 2.0), [0.1, -0.25, 0.4]))
    path = tmp_path / "calibration.yaml"
    save_calibration(original, path)
    loaded = load_calibration(path)
    assert (loaded.width, loaded.height, loaded.camera_name) == (1280, 720, "lab_cam")
    np.testing.assert_allclose(loaded.camera_matrix, original.camera_matrix)
    np.testing.assert_allclose(loaded.distortion, original.distortion)
    np.testing.assert_allclose(loaded.projection, original.projection)
    np.testing.assert_allclose(loaded.camera_in_palm, original.camera_in_palm, atol=1e-12)
    assert "camera_in_palm" in path.read_text() and "projection_matrix" in path.read_text()


@pytest.mark.parametrize(("text", "match"), [
    ("image_width: 640\n", "missing or has a bad entry"),
    ("[1, 2]\n", "not a YAML mapping"),
    (ROS_CAMERA_INFO_YAML.replace("plumb_bob", "kannala"), "not supported"),
    (ROS_CAMERA_INFO_YAML.replace("data: [612.5, 0.0,", "data: [.nan, 0.0,"), "non-finite"),
    (ROS_CAMERA_INFO_YAML.replace("cols: 4", "cols: 3"), "bad entry"),
])
def test_bad_files_give_clear_errors(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=match):
        load_calibration(path)
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.yaml")


def test_scaled_to_half_resolution_keeps_the_geometry():
    full = pinhole_calibration(640, 480, 600.0)
    half = full.scaled(320, 240)
    assert half.rectified_params == pytest.approx((300.0, 300.0, 159.5, 119.5))
    with pytest.raises(CalibrationError, match="aspect ratio"):
        full.scaled(320, 320)


def test_undistortion_improves_pose_on_a_distorted_frame():
    # Strong barrel distortion; the tag well off-centre where distortion bends it most.
    distorted = pinhole_calibration(640, 480, 600.0, distortion=[-0.3, 0.1, 0.0, 0.0, 0.0])
    truth = look_at_pose(0.4, 0.2, -0.3, 0.4, offset_xy=(0.13, 0.09))
    frame = render_tag(distorted, truth, tag_id=5, tag_size=0.04)

    def pose_error(undistort: bool) -> tuple[float, float]:
        config = PipelineConfig(detector=DetectorConfig(tag_ids=[5], tag_size=0.04),
                                undistort=undistort)
        result = ObjectTracker(config, distorted).process(frame, 0.0)
        assert result.visible
        return (float(np.linalg.norm(result.pose[:3, 3] - truth[:3, 3])),
                float(np.degrees(rotation_angle_between(result.pose[:3, :3], truth[:3, :3]))))

    raw_position, raw_rotation = pose_error(undistort=False)
    position, rotation = pose_error(undistort=True)
    assert position <= 0.005 and rotation <= 2.0
    assert position < raw_position / 3
    assert raw_position > 0.005 or raw_rotation > 2.0  # the distortion matters without it


def test_undistorter_refuses_frames_of_another_size():
    undistort = Undistorter(pinhole_calibration(640, 480, 600.0, [-0.2, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="calibration is 640x480"):
        undistort(np.zeros((240, 320), np.uint8))


def test_from_camera_info_fields():
    k = [600.0, 0, 319.5, 0, 600.0, 239.5, 0, 0, 1]
    calibration = CameraCalibration.from_camera_info(640, 480, k, [], [0.0] * 9, [0.0] * 12, "")
    assert calibration.rectified_params == (600.0, 600.0, 319.5, 239.5)
    assert not calibration.is_distorted
    with pytest.raises(CalibrationError, match="not calibrated"):
        CameraCalibration.from_camera_info(640, 480, [0.0] * 9, [], [], [], "plumb_bob")
