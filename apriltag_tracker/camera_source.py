"""Camera sources behind one interface: a V4L2/OpenCV device, a video file, an image folder,
or `synthetic` (rendered frames of a turning tag, for dry runs without a camera).

`open_source(config)` opens what `config.source` names and returns a `CameraSource`; `read()`
returns the next `Frame` or raises `CameraError` when the camera fails, so the caller can close
it and try `open_source` again later, or `StreamEnded` (a CameraError) at the end of a file.
Files are paced at their frame rate (or `fps`), like a live camera.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from apriltag_tracker.calibration import CameraCalibration
from apriltag_tracker.synthetic import look_at_pose, pinhole_calibration, render_tag

SYNTHETIC = "synthetic"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")


class CameraError(RuntimeError):
    """The camera cannot be opened or stopped delivering frames."""


class StreamEnded(CameraError):
    """A video file or image folder (without `loop`) has no more frames."""


@dataclass
class SourceConfig:
    """Which camera to open and how."""

    source: str = "0"
    """Device index ("0"), device path ("/dev/video0"), video file, folder of images, or
    "synthetic" (dry run); the tracker node's default, empty, subscribes to /camera/image_raw and
    /camera/camera_info instead."""
    width: int = 0
    """Frame width (px); 0 keeps the source's own. Frames of another size are resized."""
    height: int = 0
    """Frame height (px); 0 keeps the source's own."""
    fps: float = 0.0
    """Frame rate (Hz) asked of a device, or the replay rate of files; 0: the file's own rate
    (30 Hz for an image folder)."""
    loop: bool = False
    """Start a video file or image folder over at its end instead of ending the stream."""


@dataclass
class Frame:
    """One image from a source."""

    image: np.ndarray
    """(H, W) grey or (H, W, 3) BGR, uint8."""
    stamp: float
    """Wall-clock time the frame was delivered (s since the epoch)."""
    index: int
    """Frame number since the source was opened."""


class CameraSource(ABC):
    """A stream of frames."""

    description: str = ""

    @abstractmethod
    def read(self) -> Frame:
        """The next frame; raises CameraError if there is none (failure or end of stream)."""

    @abstractmethod
    def close(self) -> None:
        """Release the device or file."""

    def __enter__(self) -> CameraSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Pacer:
    """Sleeps so that frame i is delivered no earlier than start + i / fps."""

    def __init__(self, fps: float):
        self.period = 1.0 / fps if fps > 0 else 0.0
        self.start = time.monotonic()
        self.count = 0

    def wait(self) -> None:
        due = self.start + self.count * self.period
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -1.0:  # far behind (a stall): do not burst to catch up
            self.start = time.monotonic() - self.count * self.period
        self.count += 1


class CaptureSource(CameraSource):
    """A device (index or path) or a video file, read through cv2.VideoCapture."""

    def __init__(self, config: SourceConfig):
        self.config = config
        spec = config.source.strip()
        self.is_file = Path(spec).is_file() and not spec.startswith("/dev/")
        if spec.isdigit():
            self._capture = cv2.VideoCapture(int(spec))
        elif self.is_file:
            self._capture = cv2.VideoCapture(spec, cv2.CAP_FFMPEG)
        else:
            self._capture = cv2.VideoCapture(spec)
        if not self._capture.isOpened():
            raise CameraError(f"cannot open camera {spec!r}")
        if not self.is_file:
            if config.width > 0 and config.height > 0:
                self._capture.set(cv2.CAP_PROP_FRAME_WIDTH, config.width)
                self._capture.set(cv2.CAP_PROP_FRAME_HEIGHT, config.height)
            if config.fps > 0:
                self._capture.set(cv2.CAP_PROP_FPS, config.fps)
        file_fps = self._capture.get(cv2.CAP_PROP_FPS) if self.is_file else 0.0
        rate = config.fps if config.fps > 0 else file_fps
        self._pacer = _Pacer(rate) if self.is_file else None
        self.fps = rate if rate > 0 else float(self._capture.get(cv2.CAP_PROP_FPS))
        self.description = f"{'video' if self.is_file else 'device'} {spec}"
        self._index = 0

    def read(self) -> Frame:
        ok, image = self._capture.read()
        if not ok and self.is_file and self.config.loop:
            self._capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, image = self._capture.read()
        if not ok or image is None:
            if self.is_file:
                raise StreamEnded(f"{self.description}: end of video")
            raise CameraError(f"{self.description}: no frame from device")
        if self._pacer is not None:
            self._pacer.wait()
        return self._frame(image)

    def _frame(self, image: np.ndarray) -> Frame:
        frame = Frame(_resized(image, self.config), time.time(), self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        self._capture.release()


class ImageFolderSource(CameraSource):
    """The image files of a folder in name order, paced at `fps` (30 Hz by default)."""

    def __init__(self, config: SourceConfig):
        self.config = config
        folder = Path(config.source)
        self.files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise CameraError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
        self.fps = config.fps if config.fps > 0 else 30.0
        self._pacer = _Pacer(self.fps)
        self.description = f"image folder {folder}"
        self._index = 0

    def read(self) -> Frame:
        if self._index >= len(self.files) and not self.config.loop:
            raise StreamEnded(f"{self.description}: end of images")
        path = self.files[self._index % len(self.files)]
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise CameraError(f"{self.description}: cannot read {path.name}")
        if image.ndim == 3 and image.shape[2] == 4:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
        if image.dtype != np.uint8:
            image = cv2.convertScaleAbs(image, alpha=255.0 / max(float(image.max()), 1.0))
        self._pacer.wait()
        frame = Frame(_resized(image, self.config), time.time(), self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        self.files = []


class SyntheticSource(CameraSource):
    """Dry run: tag36h11 id 0 (4 cm) 0.4 m in front of a 600 px pinhole camera, tilted 20
    degrees and turning about the optical axis at `turn_rate` rad/s, at `fps` (30 Hz default)."""

    tag_id, tag_size, distance, turn_rate = 0, 0.04, 0.4, 0.5

    def __init__(self, config: SourceConfig):
        self.config = config
        self.calibration = self.calibration_for(config)
        self.fps = config.fps if config.fps > 0 else 30.0
        self._pacer = _Pacer(self.fps)
        self.description = "synthetic turning tag"
        self._index = 0

    @staticmethod
    def calibration_for(config: SourceConfig) -> CameraCalibration:
        """The pinhole camera the frames are rendered with (640x480 unless configured)."""
        return pinhole_calibration(config.width or 640, config.height or 480, 600.0)

    def read(self) -> Frame:
        self._pacer.wait()
        angle = self.turn_rate * self._index / self.fps
        pose = look_at_pose(self.distance, tilt_x=np.radians(20.0), roll=angle)
        image = render_tag(self.calibration, pose, self.tag_id, self.tag_size, supersample=2)
        frame = Frame(image, time.time(), self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        self._index = 0


def open_source(config: SourceConfig) -> CameraSource:
    """Open the source `config.source` names; raises CameraError if it cannot be opened now."""
    spec = config.source.strip()
    if not spec:
        raise CameraError("no camera source given")
    if spec == SYNTHETIC:
        return SyntheticSource(config)
    if Path(spec).is_dir():
        return ImageFolderSource(config)
    if not spec.isdigit() and not spec.startswith("/dev/") and not Path(spec).exists():
        raise CameraError(f"camera source {spec!r} does not exist")
    return CaptureSource(config)


def _resized(image: np.ndarray, config: SourceConfig) -> np.ndarray:
    if config.width <= 0 or config.height <= 0:
        return image
    if image.shape[1] == config.width and image.shape[0] == config.height:
        return image
    return cv2.resize(image, (config.width, config.height), interpolation=cv2.INTER_AREA)
