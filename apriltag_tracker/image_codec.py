"""sensor_msgs/Image payloads <-> numpy arrays for 8-bit encodings (no cv_bridge needed)."""

from __future__ import annotations

import cv2
import numpy as np

CHANNELS = {"mono8": 1, "rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}
_TO_GRAY = {"rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY,
            "rgba8": cv2.COLOR_RGBA2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY}


def image_array(encoding: str, height: int, width: int, step: int,
                data: bytes | bytearray | memoryview | np.ndarray) -> np.ndarray:
    """The pixels of an Image message as (H, W) or (H, W, C) uint8, rows cropped to `width`.

    Raises ValueError for an unsupported encoding or a payload that does not match the header.
    """
    if encoding not in CHANNELS:
        raise ValueError(f"unsupported image encoding {encoding!r}; use one of "
                         f"{', '.join(CHANNELS)}")
    channels = CHANNELS[encoding]
    if height <= 0 or width <= 0:
        raise ValueError(f"image size {width}x{height} is empty")
    if step < width * channels:
        raise ValueError(f"step {step} is shorter than a row of {width} {encoding} pixels")
    buffer = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) \
        else data.astype(np.uint8, copy=False).reshape(-1)
    if buffer.size != step * height:
        raise ValueError(f"image data has {buffer.size} bytes, header says {step} x {height}")
    rows = buffer.reshape(height, step)[:, : width * channels]
    return rows.reshape(height, width) if channels == 1 else rows.reshape(height, width, channels)


def to_gray(image: np.ndarray, encoding: str) -> np.ndarray:
    """A uint8 grey (H, W) image from an array in `encoding` (see CHANNELS)."""
    if encoding == "mono8":
        return image
    return cv2.cvtColor(image, _TO_GRAY[encoding])


def image_fields(image: np.ndarray) -> tuple[str, int, int, int, bytes]:
    """(encoding, height, width, step, data) of a grey (mono8) or BGR (bgr8) uint8 array."""
    if image.dtype != np.uint8:
        raise ValueError(f"need a uint8 image, got {image.dtype}")
    if image.ndim == 2:
        encoding = "mono8"
    elif image.ndim == 3 and image.shape[2] == 3:
        encoding = "bgr8"
    else:
        raise ValueError(f"need an (H, W) or (H, W, 3) image, got {image.shape}")
    height, width = image.shape[:2]
    data = np.ascontiguousarray(image).tobytes()
    return encoding, height, width, len(data) // height, data
