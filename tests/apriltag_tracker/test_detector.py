"""Detection and pose on synthetic frames of an OpenCV-generated tag36h11 at known poses."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from apriltag_tracker.detector import (
    DetectorConfig,
    SafeDetector,
    TagDetector,
    refine_quad_corners,
)
from apriltag_tracker.pipeline import ObjectTracker, PipelineConfig
from apriltag_tracker.synthetic import (
    clutter_background,
    look_at_pose,
    pinhole_calibration,
    render_tag,
)
from apriltag_tracker.transforms import make_pose, rotation_angle_between

TAG_SIZE = 0.04
CAMERA = pinhole_calibration(640, 480, focal_px=600.0)


def tracker(tag_ids=(7,), **pipeline) -> ObjectTracker:
    config = PipelineConfig(detector=DetectorConfig(tag_ids=list(tag_ids), tag_size=TAG_SIZE),
                            **pipeline)
    return ObjectTracker(config, CAMERA)


def random_poses(distance: float, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Poses facing the camera within 45 degrees of tilt, any roll, off the optical axis."""
    poses = [look_at_pose(distance)]  # fronto-parallel: the hardest case for rotation
    for _ in range(count - 1):
        tilt_x, tilt_y = rng.uniform(-0.55, 0.55, 2)
        offset = tuple(rng.uniform(-0.25, 0.25, 2) * distance)
        poses.append(look_at_pose(distance, tilt_x, tilt_y, rng.uniform(-np.pi, np.pi), offset))
    return poses


@pytest.mark.parametrize("distance", [0.3, 0.45, 0.6])
def test_pose_error_within_5_mm_and_2_degrees(distance):
    rng = np.random.default_rng(int(distance * 100))
    track = tracker()
    for i, truth in enumerate(random_poses(distance, 12, rng)):
        background = clutter_background(640, 480, rng) if i % 2 else 128
        frame = render_tag(CAMERA, truth, tag_id=7, tag_size=TAG_SIZE, background=background,
                           noise_std=1.5, rng=rng)
        track.pose_filter.reset()
        result = track.process(frame, 0.0)
        assert result.visible, f"tag not found at {truth[:3, 3]}"
        position_error = np.linalg.norm(result.pose[:3, 3] - truth[:3, 3])
        rotation_error = np.degrees(rotation_angle_between(result.pose[:3, :3], truth[:3, :3]))
        assert position_error <= 0.005, (truth, result.pose)
        assert rotation_error <= 2.0, (truth, result.pose)


def test_object_frame_axes_for_an_upright_tag_facing_the_camera():
    # Tag upright, 0.4 m ahead, shifted to the right: object x points to the image's right
    # (camera +x), y up (camera -y), z out of the face towards the camera (camera -z).
    truth = make_pose(np.diag([1.0, -1.0, -1.0]), [0.05, 0.0, 0.4])
    result = tracker().process(render_tag(CAMERA, truth, tag_id=7, tag_size=TAG_SIZE), 0.0)
    rotation = result.pose[:3, :3]
    np.testing.assert_allclose(rotation[:, 0], [1, 0, 0], atol=0.02)
    np.testing.assert_allclose(rotation[:, 1], [0, -1, 0], atol=0.02)
    np.testing.assert_allclose(rotation[:, 2], [0, 0, -1], atol=0.02)
    assert result.observations[0].corners[0][0] < result.observations[0].corners[1][0]  # TL, TR


def test_tag_in_object_offsets_the_published_pose():
    # The tag sits 3 cm in front of the object's centre (on its surface, along the tag's z).
    tag_in_object = make_pose(np.eye(3), [0.0, 0.0, 0.03])
    truth_tag = look_at_pose(0.4, 0.3, -0.2, 0.5)
    track = tracker(tag_in_object={7: tag_in_object})
    result = track.process(render_tag(CAMERA, truth_tag, tag_id=7, tag_size=TAG_SIZE), 0.0)
    expected_centre = truth_tag[:3, 3] - truth_tag[:3, 2] * 0.03
    np.testing.assert_allclose(result.pose[:3, 3], expected_centre, atol=0.002)


def test_no_detection_without_the_tracked_tag():
    rng = np.random.default_rng(5)
    track = tracker()
    blank = np.full((480, 640), 128, np.uint8)
    noise = rng.integers(0, 256, (480, 640), dtype=np.uint8)
    squares = np.kron(rng.integers(0, 2, (12, 16)) * 255, np.ones((40, 40))).astype(np.uint8)
    clutter = clutter_background(640, 480, rng, shapes=150)
    other_id = render_tag(CAMERA, look_at_pose(0.4), tag_id=8, tag_size=TAG_SIZE)
    for frame in (blank, noise, squares, clutter, other_id):
        result = track.process(frame, 0.0)
        assert not result.visible and result.pose is None and result.status == "not_seen"
    # The same detector does see tag 8 when asked for it: the frame itself is fine.
    assert tracker(tag_ids=(8,)).process(other_id, 0.0).visible


def test_decodes_several_ids_and_any_id_when_none_configured():
    detector = TagDetector(DetectorConfig(tag_ids=[], tag_size=TAG_SIZE))
    for tag_id in (0, 1, 42, 300, 586):
        frame = render_tag(CAMERA, look_at_pose(0.35, 0.2, 0.1, 1.0), tag_id, TAG_SIZE)
        found = detector.detect(frame, CAMERA.rectified_params)
        assert [o.tag_id for o in found] == [tag_id]


def test_corner_refinement_is_subpixel():
    truth = look_at_pose(0.5, 0.3, -0.4, 0.7, (0.03, 0.02))
    frame = render_tag(CAMERA, truth, tag_id=7, tag_size=TAG_SIZE)
    observation = TagDetector(DetectorConfig(tag_ids=[7], tag_size=TAG_SIZE,
                                             refine_corners=False)).detect(
        frame, CAMERA.rectified_params)[0]
    h = TAG_SIZE / 2
    corners_obj = np.array([[-h, h, 0, 1], [h, h, 0, 1], [h, -h, 0, 1], [-h, -h, 0, 1]]).T
    projected = CAMERA.camera_matrix @ (truth @ corners_obj)[:3]
    projected = (projected[:2] / projected[2]).T
    raw_error = np.abs(observation.corners - projected).max()
    refined_error = np.abs(refine_quad_corners(frame, observation.corners) - projected).max()
    assert refined_error < 0.1
    assert refined_error < raw_error


def test_near_parallel_tag_offers_the_flipped_alternative():
    # Fronto-parallel at 0.6 m: both IPPE solutions fit the corners, so both are offered.
    frame = render_tag(CAMERA, look_at_pose(0.6, 0.05, 0.0), tag_id=7, tag_size=TAG_SIZE)
    observation = TagDetector(DetectorConfig(tag_ids=[7], tag_size=TAG_SIZE)).detect(
        frame, CAMERA.rectified_params)[0]
    assert observation.alternative is not None
    flip = rotation_angle_between(observation.pose[:3, :3], observation.alternative[:3, :3])
    assert flip > np.radians(3.0)


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="tag_size"):
        TagDetector(DetectorConfig(tag_size=0.0))
    with pytest.raises(ValueError, match="one tag family"):
        TagDetector(DetectorConfig(family="tag36h11 tag25h9"))
    with pytest.raises(ValueError, match="unknown tag family 'tag36h11x'"):
        TagDetector(DetectorConfig(family="tag36h11x"))
    with pytest.raises(ValueError, match="uint8 grey"):
        TagDetector(DetectorConfig()).detect(np.zeros((4, 4), np.float32), (1, 1, 1, 1))


DELETE_DETECTORS = """
from apriltag_tracker.detector import SafeDetector
from apriltag_tracker.synthetic import look_at_pose, pinhole_calibration, render_tag

frame = render_tag(pinhole_calibration(), look_at_pose(0.4), 0, 0.04)
for _ in range(5):
    detector = SafeDetector(families="tag36h11", quad_decimate=2.0, quad_sigma=0.8)
    assert len(detector.detect(frame)) == 1
    del detector
print("deleted cleanly")
"""


def test_detectors_are_deleted_without_a_crash():
    # pupil-apriltags frees a detector's tag families before the detector, which then reads
    # them (this suite crashed now and then in Detector.__del__). Whether that use after free
    # crashes is chance, so only what this project guarantees is tested: SafeDetector (used by
    # TagDetector) deletes cleanly, even with glibc overwriting freed memory (MALLOC_PERTURB_).
    result = subprocess.run([sys.executable, "-c", DELETE_DETECTORS], capture_output=True,
                            text=True, timeout=120, cwd=Path(__file__).parents[2],
                            env={**os.environ, "MALLOC_PERTURB_": "165"})
    assert result.returncode == 0, result.stderr
    assert "deleted cleanly" in result.stdout
    assert isinstance(TagDetector(DetectorConfig())._detector, SafeDetector)


class _DestroyRecorder:
    """The detector's real C library, noting each `*_destroy` function called, in order."""

    def __init__(self, lib):
        self._lib, self.calls = lib, []

    def __getattr__(self, name):
        function = getattr(self._lib, name)
        if not name.endswith("_destroy"):
            return function
        recorder = self

        class Call:
            def __setattr__(self, attr, value):  # restype: set it on the real function
                setattr(function, attr, value)

            def __call__(self, *args):
                recorder.calls.append(name)
                return function(*args)

        return Call()


def test_the_safe_detector_frees_the_detector_before_its_families():
    detector = SafeDetector(families="tag36h11")
    detector.libc = recorder = _DestroyRecorder(detector.libc)
    del detector
    assert recorder.calls == ["apriltag_detector_destroy", "tag36h11_destroy"]


def test_annotated_image_shows_the_outline():
    from apriltag_tracker.annotate import annotate

    truth = look_at_pose(0.4, 0.2, 0.1, 0.3)
    result = tracker().process(render_tag(CAMERA, truth, tag_id=7, tag_size=TAG_SIZE), 0.0)
    canvas = annotate(result.image, result.observations, CAMERA.rectified_params, TAG_SIZE,
                      result.visible)
    assert canvas.shape == (480, 640, 3)
    for u, v in np.round(result.observations[0].corners).astype(int):
        patch = canvas[v - 1: v + 2, u - 1: u + 2].reshape(-1, 3)
        assert any(tuple(px) == (0, 255, 0) for px in patch)  # green outline at each corner
