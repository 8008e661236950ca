"""Camera sources (image folder, video file, missing device) and Image message payloads."""

import time

import cv2
import numpy as np
import pytest

from apriltag_tracker.camera_source import (
    CameraError,
    CaptureSource,
    ImageFolderSource,
    SourceConfig,
    SyntheticSource,
    open_source,
)
from apriltag_tracker.image_codec import image_array, image_fields, to_gray


def numbered_frames(count: int, size=(64, 48)) -> list[np.ndarray]:
    """BGR frames whose mean grey level encodes their index (20 * i + 10)."""
    return [np.full((size[1], size[0], 3), 20 * i + 10, np.uint8) for i in range(count)]


def write_video(path, frames, fps: float) -> None:
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height))
    assert writer.isOpened()
    for frame in frames:
        writer.write(frame)
    writer.release()


def test_image_folder_in_name_order_resized_then_ends(tmp_path):
    for i, frame in enumerate(numbered_frames(3)):
        cv2.imwrite(str(tmp_path / f"frame_{i:03d}.png"), frame)
    (tmp_path / "notes.txt").write_text("not an image")
    source = open_source(SourceConfig(source=str(tmp_path), width=32, height=24, fps=200.0))
    assert isinstance(source, ImageFolderSource)
    levels = []
    for i in range(3):
        frame = source.read()
        assert frame.index == i and frame.image.shape == (24, 32, 3)
        levels.append(int(frame.image.mean()))
    assert levels == [10, 30, 50]
    with pytest.raises(CameraError, match="end of images"):
        source.read()


def test_image_folder_loops(tmp_path):
    for i, frame in enumerate(numbered_frames(2)):
        cv2.imwrite(str(tmp_path / f"{i}.png"), frame)
    with open_source(SourceConfig(source=str(tmp_path), fps=500.0, loop=True)) as source:
        levels = [int(source.read().image.mean()) for _ in range(5)]
    assert levels == [10, 30, 10, 30, 10]


def test_video_file_plays_all_frames_no_faster_than_its_rate(tmp_path):
    path = tmp_path / "clip.avi"
    write_video(path, numbered_frames(8), fps=25.0)
    source = open_source(SourceConfig(source=str(path)))
    assert isinstance(source, CaptureSource) and source.fps == pytest.approx(25.0)
    started = time.monotonic()
    levels = [float(source.read().image.mean()) for _ in range(8)]
    elapsed = time.monotonic() - started
    with pytest.raises(CameraError, match="end of video"):
        source.read()
    source.close()
    assert np.allclose(levels, [20 * i + 10 for i in range(8)], atol=3)  # MJPEG is lossy
    assert elapsed >= 7 / 25.0 * 0.95  # paced like a camera, never early


def test_missing_sources_raise_camera_error(tmp_path):
    with pytest.raises(CameraError, match="does not exist"):
        open_source(SourceConfig(source=str(tmp_path / "nothing.avi")))
    with pytest.raises(CameraError, match="cannot open"):
        open_source(SourceConfig(source="/dev/video_not_here"))
    with pytest.raises(CameraError, match="no images"):
        open_source(SourceConfig(source=str(tmp_path)))
    with pytest.raises(CameraError, match="no camera source"):
        open_source(SourceConfig(source=""))


@pytest.mark.parametrize("encoding", ["mono8", "rgb8", "bgr8", "rgba8", "bgra8"])
def test_image_payload_with_row_padding(encoding):
    rng = np.random.default_rng(1)
    channels = {"mono8": 1, "rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}[encoding]
    height, width, step = 5, 7, 7 * channels + 3  # 3 padding bytes per row
    padded = rng.integers(0, 256, (height, step), dtype=np.uint8)
    pixels = image_array(encoding, height, width, step, padded.tobytes())
    expected = padded[:, : width * channels]
    assert pixels.reshape(height, -1).tolist() == expected.tolist()
    gray = to_gray(pixels, encoding)
    assert gray.shape == (height, width) and gray.dtype == np.uint8


def test_image_payload_errors_and_round_trip():
    with pytest.raises(ValueError, match="unsupported image encoding"):
        image_array("16UC1", 2, 2, 4, bytes(8))
    with pytest.raises(ValueError, match="header says"):
        image_array("mono8", 4, 4, 4, bytes(10))
    with pytest.raises(ValueError, match="shorter than a row"):
        image_array("rgb8", 2, 4, 4, bytes(8))
    bgr = np.random.default_rng(2).integers(0, 256, (6, 5, 3), dtype=np.uint8)
    encoding, height, width, step, data = image_fields(bgr)
    assert (encoding, height, width, step) == ("bgr8", 6, 5, 15)
    assert np.array_equal(image_array(encoding, height, width, step, data), bgr)


def test_synthetic_source_turns_the_tag_at_its_rate():
    from apriltag_tracker.detector import DetectorConfig
    from apriltag_tracker.pipeline import ObjectTracker, PipelineConfig

    source = open_source(SourceConfig(source="synthetic", fps=200.0))
    assert isinstance(source, SyntheticSource)
    source.turn_rate = 5.0  # rad/s, so ten frames at 200 Hz turn 0.225 rad
    tracker = ObjectTracker(PipelineConfig(detector=DetectorConfig(tag_ids=[0])),
                            source.calibration)
    angles = []
    for _ in range(10):
        frame = source.read()
        result = tracker.process(frame.image, frame.stamp)
        assert result.visible and abs(result.pose[2, 3] - 0.4) < 0.005
        angles.append(result.palm_angle)
    # The tag rolls about the optical axis (+z forward), i.e. clockwise as seen in the image:
    # its x axis turns by -roll about camera z, the default palm axis without camera_in_palm.
    assert angles[-1] - angles[0] == pytest.approx(-5.0 * 9 / 200.0, abs=0.01)
