"""Camera calibration in the ROS `camera_info` YAML format, undistortion, camera-to-palm pose.

The YAML is the file `camera_calibration` (ROS) writes: `image_width`, `image_height`,
`camera_name`, `camera_matrix`, `distortion_model`, `distortion_coefficients`,
`rectification_matrix`, `projection_matrix` (each matrix as `rows`, `cols`, `data`). One optional
key is this project's own: `camera_in_palm: {translation: [x, y, z], quaternion: [x, y, z, w]}`,
the pose of the camera's optical frame in the hand's palm frame (m), so poses come out in the
palm frame. See docs/calibration.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from apriltag_tracker.transforms import pose_from_vector, pose_to_vector

DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "equidistant")


class CalibrationError(ValueError):
    """A calibration file or message that cannot be used, with the reason."""


@dataclass
class CameraCalibration:
    """Pinhole intrinsics with lens distortion for images of `width` x `height` pixels."""

    width: int
    height: int
    camera_matrix: np.ndarray
    """K (3x3): fx, fy, cx, cy in pixels of the raw (distorted) image."""
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))
    """Coefficients of `distortion_model` (plumb_bob: k1 k2 p1 p2 k3)."""
    distortion_model: str = "plumb_bob"
    rectification: np.ndarray = field(default_factory=lambda: np.eye(3))
    """R (3x3); identity for a monocular camera."""
    projection: np.ndarray | None = None
    """P (3x4): intrinsics of the undistorted image; None means [K | 0]."""
    camera_name: str = "camera"
    camera_in_palm: np.ndarray | None = None
    """T_palm_camera (4x4): the optical frame's pose in the palm frame, or None."""

    def __post_init__(self) -> None:
        self.camera_matrix = _matrix(self.camera_matrix, (3, 3), "camera_matrix")
        self.distortion = np.asarray(self.distortion, dtype=float).reshape(-1)
        self.rectification = _matrix(self.rectification, (3, 3), "rectification_matrix")
        if self.projection is None or not np.any(self.projection):
            self.projection = np.hstack([self.camera_matrix, np.zeros((3, 1))])
        self.projection = _matrix(self.projection, (3, 4), "projection_matrix")
        if self.distortion_model not in DISTORTION_MODELS:
            raise CalibrationError(f"distortion model {self.distortion_model!r} not supported; "
                                   f"use one of {', '.join(DISTORTION_MODELS)}")
        if self.width <= 0 or self.height <= 0:
            raise CalibrationError(f"image size {self.width}x{self.height} is not positive")
        if self.camera_matrix[0, 0] <= 0 or self.camera_matrix[1, 1] <= 0:
            raise CalibrationError("camera_matrix focal lengths must be positive")
        if self.camera_in_palm is not None:
            self.camera_in_palm = _matrix(self.camera_in_palm, (4, 4), "camera_in_palm")

    @property
    def is_distorted(self) -> bool:
        """True if undistortion changes the image (non-zero coefficients or a new P)."""
        return bool(np.any(self.distortion != 0.0)) or not np.allclose(
            self.projection[:, :3], self.camera_matrix)

    @property
    def rectified_params(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) of the undistorted image, in pixels, for pose estimation."""
        p = self.projection
        return float(p[0, 0]), float(p[1, 1]), float(p[0, 2]), float(p[1, 2])

    def scaled(self, width: int, height: int) -> CameraCalibration:
        """The same camera at another resolution of the same aspect ratio (intrinsics scaled)."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 0.01 * max(sx, sy):
            raise CalibrationError(f"image {width}x{height} does not have the aspect ratio of "
                                   f"the calibration {self.width}x{self.height}")
        scale = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
        return replace(self, width=width, height=height,
                       camera_matrix=scale @ self.camera_matrix,
                       projection=scale @ self.projection)

    @classmethod
    def from_camera_info(cls, width: int, height: int, k: list[float], d: list[float],
                         r: list[float], p: list[float], distortion_model: str,
                         camera_in_palm: np.ndarray | None = None) -> CameraCalibration:
        """From the fields of a sensor_msgs/CameraInfo (k, r row-major 9, p row-major 12)."""
        if not np.any(k):
            raise CalibrationError("camera_info has an all-zero K (camera not calibrated)")
        return cls(width=width, height=height, camera_matrix=np.reshape(k, (3, 3)),
                   distortion=np.asarray(d, dtype=float),
                   distortion_model=distortion_model or "plumb_bob",
                   rectification=np.reshape(r, (3, 3)) if np.any(r) else np.eye(3),
                   projection=np.reshape(p, (3, 4)) if np.any(p) else None,
                   camera_in_palm=camera_in_palm)

    def to_yaml_dict(self) -> dict:
        """The ROS camera_info YAML layout (plus `camera_in_palm` when set)."""
        data = {
            "image_width": int(self.width),
            "image_height": int(self.height),
            "camera_name": self.camera_name,
            "camera_matrix": _yaml_matrix(self.camera_matrix),
            "distortion_model": self.distortion_model,
            "distortion_coefficients": _yaml_matrix(self.distortion.reshape(1, -1)),
            "rectification_matrix": _yaml_matrix(self.rectification),
            "projection_matrix": _yaml_matrix(self.projection),
        }
        if self.camera_in_palm is not None:
            vector = pose_to_vector(self.camera_in_palm)
            data["camera_in_palm"] = {"translation": [float(v) for v in vector[:3]],
                                      "quaternion": [float(v) for v in vector[3:]]}
        return data


def load_calibration(path: str | Path) -> CameraCalibration:
    """Read a camera_info YAML file; raise CalibrationError naming the file and the problem."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise CalibrationError(f"cannot read calibration {path}: {err}") from err
    if not isinstance(data, dict):
        raise CalibrationError(f"calibration {path} is not a YAML mapping")
    try:
        camera_in_palm = None
        if data.get("camera_in_palm") is not None:
            extr = data["camera_in_palm"]
            camera_in_palm = pose_from_vector([*extr["translation"], *extr["quaternion"]])
        return CameraCalibration(
            width=int(data["image_width"]), height=int(data["image_height"]),
            camera_matrix=_from_yaml_matrix(data["camera_matrix"]),
            distortion=_from_yaml_matrix(data.get("distortion_coefficients",
                                                  {"data": [0.0] * 5})).reshape(-1),
            distortion_model=data.get("distortion_model", "plumb_bob"),
            rectification=(_from_yaml_matrix(data["rectification_matrix"])
                           if "rectification_matrix" in data else np.eye(3)),
            projection=(_from_yaml_matrix(data["projection_matrix"])
                        if "projection_matrix" in data else None),
            camera_name=str(data.get("camera_name", "camera")),
            camera_in_palm=camera_in_palm)
    except CalibrationError as err:
        raise CalibrationError(f"calibration {path}: {err}") from err
    except (KeyError, TypeError, ValueError) as err:
        raise CalibrationError(f"calibration {path} is missing or has a bad entry: {err!r}") \
            from err


def save_calibration(calibration: CameraCalibration, path: str | Path) -> None:
    """Write `calibration` as camera_info YAML (readable by ROS camera_info_manager too)."""
    Path(path).write_text(yaml.safe_dump(calibration.to_yaml_dict(), sort_keys=False))


class Undistorter:
    """Remaps raw images to the undistorted pinhole image with intrinsics `rectified_params`."""

    def __init__(self, calibration: CameraCalibration):
        self.calibration = calibration
        size = (calibration.width, calibration.height)
        new_k = calibration.projection[:, :3]
        if not calibration.is_distorted:
            self._maps = None
        elif calibration.distortion_model == "equidistant":
            self._maps = cv2.fisheye.initUndistortRectifyMap(
                calibration.camera_matrix, calibration.distortion[:4], calibration.rectification,
                new_k, size, cv2.CV_16SC2)
        else:
            self._maps = cv2.initUndistortRectifyMap(
                calibration.camera_matrix, calibration.distortion, calibration.rectification,
                new_k, size, cv2.CV_16SC2)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """The undistorted image (same size); a raw image of the wrong size raises ValueError."""
        if image.shape[:2] != (self.calibration.height, self.calibration.width):
            raise ValueError(f"image is {image.shape[1]}x{image.shape[0]}, calibration is "
                             f"{self.calibration.width}x{self.calibration.height}")
        if self._maps is None:
            return image
        return cv2.remap(image, self._maps[0], self._maps[1], cv2.INTER_LINEAR)


def _matrix(values: np.ndarray | list, shape: tuple[int, int], name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.size != shape[0] * shape[1]:
        raise CalibrationError(f"{name} needs {shape[0]}x{shape[1]} numbers, got {array.size}")
    array = array.reshape(shape)
    if not np.all(np.isfinite(array)):
        raise CalibrationError(f"{name} has non-finite entries")
    return array


def _yaml_matrix(matrix: np.ndarray) -> dict:
    rows, cols = matrix.shape
    return {"rows": rows, "cols": cols, "data": [float(v) for v in matrix.reshape(-1)]}


def _from_yaml_matrix(entry: dict) -> np.ndarray:
    data = np.asarray(entry["data"], dtype=float)
    if "rows" in entry and "cols" in entry:
        return data.reshape(int(entry["rows"]), int(entry["cols"]))
    return data
