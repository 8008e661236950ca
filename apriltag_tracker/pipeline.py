"""Frame -> object pose: undistort, detect, tag-to-object, camera-to-palm, filter, palm angle."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from apriltag_tracker.calibration import CameraCalibration, Undistorter
from apriltag_tracker.detector import DetectorConfig, TagDetector, TagObservation
from apriltag_tracker.pose_filter import PalmAngleUnwrapper, PoseFilter, PoseFilterConfig
from apriltag_tracker.transforms import invert_pose


@dataclass
class PipelineConfig:
    """Everything between a grey frame and the published pose."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    pose_filter: PoseFilterConfig = field(default_factory=PoseFilterConfig)
    tag_in_object: dict[int, np.ndarray] = field(default_factory=dict)
    """T_object_tag (4x4) per tag id; a missing id means the object frame is the tag frame."""
    undistort: bool = True
    """Undistort frames before detection (pupil-apriltags has no distortion model)."""
    palm_axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    """Rotation axis of the palm angle, in the output frame."""
    angle_reference: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0])
    """Object-frame direction whose turn about `palm_axis` is the palm angle."""


@dataclass
class TrackResult:
    """The outcome of one frame."""

    visible: bool
    """True if the object was seen and its pose passed the filter."""
    pose: np.ndarray | None
    """T_output_object (4x4): output = palm frame if the calibration has camera_in_palm,
    otherwise the camera's optical frame."""
    status: str
    """not_seen, or the pose filter's status (accepted, flip_corrected, rejected, ...)."""
    observations: list[TagObservation]
    palm_angle: float | None
    """Unwrapped rotation about the palm axis (rad) after this frame."""
    image: np.ndarray
    """The grey image detection ran on (undistorted)."""


class ObjectTracker:
    """Tracks the tagged object through a stream of grey frames of one calibrated camera."""

    def __init__(self, config: PipelineConfig, calibration: CameraCalibration):
        self.config = config
        self.detector = TagDetector(config.detector)
        self.pose_filter = PoseFilter(config.pose_filter)
        self.unwrapper = PalmAngleUnwrapper(config.palm_axis, config.angle_reference)
        self._object_in_tag = {tag_id: invert_pose(pose)
                               for tag_id, pose in config.tag_in_object.items()}
        self.set_calibration(calibration)

    def set_calibration(self, calibration: CameraCalibration) -> None:
        """Use new intrinsics (e.g. from camera_info); rebuilds the undistortion maps."""
        self.calibration = calibration
        self._undistort = Undistorter(calibration) if self.config.undistort else None
        self.camera_params = (calibration.rectified_params if self.config.undistort else
                              _intrinsics(calibration.camera_matrix))

    @property
    def output_in_palm(self) -> bool:
        """True if poses are given in the palm frame (the calibration has camera_in_palm)."""
        return self.calibration.camera_in_palm is not None

    def process(self, gray: np.ndarray, stamp: float) -> TrackResult:
        """Track one grey uint8 frame of the calibrated size taken at `stamp` (s)."""
        if gray.shape[:2] != (self.calibration.height, self.calibration.width):
            self.set_calibration(self.calibration.scaled(gray.shape[1], gray.shape[0]))
        image = self._undistort(gray) if self._undistort is not None else gray
        observations = self.detector.detect(image, self.camera_params)
        if not observations:
            return TrackResult(False, None, "not_seen", [], self.unwrapper.angle, image)
        seen = observations[0]
        candidates = [self._to_output(seen.tag_id, seen.pose)]
        if seen.alternative is not None:
            candidates.append(self._to_output(seen.tag_id, seen.alternative))
        result = self.pose_filter.update(candidates, stamp)
        angle = self.unwrapper.angle
        if result.pose is not None:
            angle = self.unwrapper.update(result.pose[:3, :3])
        return TrackResult(result.pose is not None, result.pose, result.status, observations,
                           angle, image)

    def _to_output(self, tag_id: int, camera_tag: np.ndarray) -> np.ndarray:
        pose = camera_tag
        if tag_id in self._object_in_tag:
            pose = pose @ self._object_in_tag[tag_id]
        if self.calibration.camera_in_palm is not None:
            pose = self.calibration.camera_in_palm @ pose
        return pose


def _intrinsics(k: np.ndarray) -> tuple[float, float, float, float]:
    return float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
