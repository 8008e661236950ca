"""Pose filter (jumps, flips, reacquisition) and the unwrapped palm angle."""

import math

import numpy as np
import pytest

from apriltag_tracker.calibration import CameraCalibration
from apriltag_tracker.detector import DetectorConfig
from apriltag_tracker.pipeline import ObjectTracker, PipelineConfig
from apriltag_tracker.pose_filter import PalmAngleUnwrapper, PoseFilter, PoseFilterConfig
from apriltag_tracker.synthetic import pinhole_calibration, render_tag
from apriltag_tracker.transforms import invert_pose, make_pose, rotation_about


def pose(angle=0.0, x=0.0):
    return make_pose(rotation_about([0, 0, 1], angle), [x, 0.0, 0.4])


def test_small_motion_accepted_and_jump_rejected():
    f = PoseFilter(PoseFilterConfig(max_speed=1.0, position_margin=0.01))
    assert f.update([pose()], 0.0).status == "started"
    assert f.update([pose(x=0.02)], 0.033).status == "accepted"  # 2 cm in 33 ms: allowed
    result = f.update([pose(x=0.5)], 0.066)                      # 48 cm in 33 ms: no
    assert result.pose is None and result.status == "rejected"
    assert f.rejected_total == 1
    assert f.update([pose(x=0.03)], 0.1).status == "accepted"


def test_flip_corrected_by_the_alternative_solution():
    f = PoseFilter()
    f.update([pose(0.0)], 0.0)
    flipped = make_pose(rotation_about([1, 0, 0], 0.6), [0.0, 0.0, 0.4])
    result = f.update([flipped, pose(0.01)], 0.033)
    assert result.status == "flip_corrected"
    np.testing.assert_allclose(result.pose, pose(0.01))
    assert f.flips_corrected == 1
    # A flip without a plausible alternative is rejected instead.
    assert f.update([flipped], 0.066).status == "rejected"


def test_reacquires_after_repeated_rejections_and_after_a_gap():
    f = PoseFilter(PoseFilterConfig(reacquire_after=3, forget_after=1.0))
    f.update([pose(x=0.0)], 0.0)
    moved = pose(x=0.3)
    statuses = [f.update([moved], 0.03 * (i + 1)).status for i in range(3)]
    assert statuses == ["rejected", "rejected", "reacquired"]
    np.testing.assert_allclose(f.last_pose, moved)
    assert f.update([pose(x=-0.3)], 5.0).status == "started"  # long unseen: fresh start


def test_unwrapper_counts_full_turns_both_ways():
    unwrapper = PalmAngleUnwrapper(axis=[0, 0, 1], reference=[1, 0, 0])
    angles = np.concatenate([np.arange(0.0, 3 * 2 * np.pi, 0.5),
                             np.arange(3 * 2 * np.pi, -2 * np.pi, -0.7)])
    tilt = rotation_about([1, 0, 0], 0.4)  # a fixed tilt does not change the angle
    start = None
    for angle in angles:
        value = unwrapper.update(rotation_about([0, 0, 1], angle) @ tilt)
        start = value if start is None else start
        assert value - start == pytest.approx(angle - angles[0], abs=1e-9)


def test_unwrapper_undefined_when_reference_is_along_the_axis():
    unwrapper = PalmAngleUnwrapper(axis=[0, 0, 1], reference=[0, 0, 1])
    assert unwrapper.update(np.eye(3)) is None
    with pytest.raises(ValueError, match="non-zero"):
        PalmAngleUnwrapper(axis=[0, 0, 0])


def test_palm_angle_through_synthetic_frames_over_three_turns():
    # The object turns about the palm z axis; its tag is tilted 25 degrees off that axis and
    # the camera looks down at the palm from 0.45 m at an angle, so the tag stays in view.
    camera = pinhole_calibration()
    palm_in_camera = make_pose(np.diag([1.0, -1.0, -1.0]) @ rotation_about([1, 0, 0], -0.3),
                               [0.0, 0.0, 0.45])
    calibration = CameraCalibration(camera.width, camera.height, camera.camera_matrix,
                                    camera_in_palm=invert_pose(palm_in_camera))
    tracker = ObjectTracker(PipelineConfig(detector=DetectorConfig(tag_ids=[3],
                                                                    tag_size=0.04)),
                            calibration)
    tag_tilt = rotation_about([1, 0, 0], np.radians(25))
    angles = np.concatenate([np.arange(0, 3 * 2 * np.pi + 0.01, np.radians(40)),
                             np.arange(3 * 2 * np.pi, 0.0, -np.radians(55))])
    measured = []
    for i, angle in enumerate(angles):
        object_in_palm = make_pose(rotation_about([0, 0, 1], angle) @ tag_tilt, [0, 0, 0.02])
        frame = render_tag(camera, palm_in_camera @ object_in_palm, 3, 0.04)
        result = tracker.process(frame, 0.2 * i)  # slow turns: 40-55 deg per 0.2 s
        assert result.visible, f"not seen at {math.degrees(angle):.0f} deg"
        measured.append(result.palm_angle)
    turned = np.array(measured) - measured[0]
    np.testing.assert_allclose(turned, angles - angles[0], atol=np.radians(2.0))
    assert turned.max() > 3 * 2 * np.pi - 0.05
