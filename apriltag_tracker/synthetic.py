"""Synthetic camera frames of an AprilTag at a known pose, for tests, benchmarks and dry runs.

The marker comes from OpenCV's own tag36h11 dictionary (independent of the detector), is padded
with a white margin, and is drawn into the image through the exact homography of a pinhole
camera (supersampled, then area-averaged, so edges are anti-aliased like a real sensor's).
A non-zero distortion in the calibration bends the frame the way that lens would.

The pose is given in the object frame of `apriltag_tracker.detector`: origin at the tag's centre,
x to the right of the printed tag, y up, z out of the printed face towards the viewer.
"""

from __future__ import annotations

import cv2
import numpy as np

from apriltag_tracker.calibration import CameraCalibration
from apriltag_tracker.transforms import make_pose, rotation_about

_ARUCO_FAMILIES = {"tag36h11": cv2.aruco.DICT_APRILTAG_36h11}
_TAG_CELLS = {"tag36h11": 8}  # data cells plus the one-cell black border


def tag_marker_image(tag_id: int, cell_px: int = 16, margin_cells: int = 1,
                     family: str = "tag36h11") -> np.ndarray:
    """The printed marker (uint8, 255 = white) with `margin_cells` of white around it."""
    dictionary = cv2.aruco.getPredefinedDictionary(_ARUCO_FAMILIES[family])
    cells = _TAG_CELLS[family]
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, cells * cell_px, borderBits=1)
    pad = margin_cells * cell_px
    return cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


def pinhole_calibration(width: int = 640, height: int = 480, focal_px: float = 600.0,
                        distortion: list[float] | None = None) -> CameraCalibration:
    """A centred pinhole camera (fx = fy = `focal_px`) with optional plumb_bob distortion."""
    k = np.array([[focal_px, 0.0, (width - 1) / 2], [0.0, focal_px, (height - 1) / 2],
                  [0.0, 0.0, 1.0]])
    return CameraCalibration(width=width, height=height, camera_matrix=k,
                             distortion=np.asarray(distortion or [0.0] * 5, dtype=float),
                             camera_name="synthetic")


def render_tag(calibration: CameraCalibration, pose_cam_obj: np.ndarray, tag_id: int = 0,
               tag_size: float = 0.04, background: int | np.ndarray = 128, supersample: int = 3,
               noise_std: float = 0.0, rng: np.random.Generator | None = None,
               family: str = "tag36h11") -> np.ndarray:
    """A mono8 frame (height x width) of tag `tag_id` at T_camera_object `pose_cam_obj` (4x4).

    `tag_size` is the edge of the black square in metres; `background` is a grey level or a
    (height x width) uint8 image. With a distorted calibration the frame is what the raw
    (distorted) camera would see.
    """
    cell_px = 16
    marker = tag_marker_image(tag_id, cell_px, margin_cells=1, family=family)
    metres_per_px = tag_size / (_TAG_CELLS[family] * cell_px)
    return render_plane(calibration, pose_cam_obj, marker, metres_per_px, background,
                        supersample, noise_std, rng)


def render_plane(calibration: CameraCalibration, pose_cam_plane: np.ndarray,
                 texture: np.ndarray, metres_per_px: float,
                 background: int | np.ndarray = 128, supersample: int = 3,
                 noise_std: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """A mono8 frame of a flat grey `texture` centred on the plane frame's origin.

    The texture's columns run along the plane's +x, its rows along -y (image up is +y), each
    texel `metres_per_px` wide; the plane faces the camera with its +z.
    """
    if pose_cam_plane[2, 3] <= 0.0:
        raise ValueError("the plane must be in front of the camera (z > 0)")
    ss = int(supersample)
    # Texel (u, v) -> plane (x, y, 1), texel centres at integers, the texture centred at 0.
    cu, cv = (texture.shape[1] - 1) / 2, (texture.shape[0] - 1) / 2
    texture_to_plane = np.array([[metres_per_px, 0.0, -metres_per_px * cu],
                                 [0.0, -metres_per_px, metres_per_px * cv],
                                 [0.0, 0.0, 1.0]])
    k = calibration.camera_matrix
    k_ss = np.array([[ss, 0.0, (ss - 1) / 2], [0.0, ss, (ss - 1) / 2], [0.0, 0.0, 1.0]]) @ k
    plane_to_image = k_ss @ np.column_stack([pose_cam_plane[:3, 0], pose_cam_plane[:3, 1],
                                             pose_cam_plane[:3, 3]])
    size_ss = (calibration.width * ss, calibration.height * ss)
    if isinstance(background, np.ndarray):
        canvas = cv2.resize(background, size_ss, interpolation=cv2.INTER_LINEAR)
    else:
        canvas = np.full((size_ss[1], size_ss[0]), background, dtype=np.uint8)
    cv2.warpPerspective(texture, plane_to_image @ texture_to_plane, size_ss, dst=canvas,
                        flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
    frame = cv2.resize(canvas, (calibration.width, calibration.height),
                       interpolation=cv2.INTER_AREA)
    if calibration.is_distorted:
        frame = distort(frame, calibration)
    if noise_std > 0.0:
        rng = rng or np.random.default_rng(0)
        noisy = frame.astype(np.float32) + rng.normal(0.0, noise_std, frame.shape)
        frame = np.clip(noisy, 0, 255).astype(np.uint8)
    return frame


def checkerboard_texture(columns: int, rows: int, square_px: int = 16,
                         margin_squares: int = 1) -> np.ndarray:
    """A checkerboard of `columns` x `rows` squares (so (columns-1) x (rows-1) inner corners)
    with a white margin, as a uint8 texture for `render_plane`."""
    board = (np.indices((rows, columns)).sum(axis=0) % 2 == 0).astype(np.uint8) * 255
    board = np.kron(board, np.ones((square_px, square_px), np.uint8))
    pad = margin_squares * square_px
    return cv2.copyMakeBorder(board, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


def distort(ideal: np.ndarray, calibration: CameraCalibration) -> np.ndarray:
    """Bend an ideal pinhole image (intrinsics K) into the raw image of the distorted lens."""
    k = calibration.camera_matrix
    u, v = np.meshgrid(np.arange(calibration.width, dtype=np.float32),
                       np.arange(calibration.height, dtype=np.float32))
    raw_pixels = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    ideal_pixels = cv2.undistortPoints(raw_pixels, k, calibration.distortion, P=k)
    maps = ideal_pixels.reshape(calibration.height, calibration.width, 2)
    return cv2.remap(ideal, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def look_at_pose(distance: float, tilt_x: float = 0.0, tilt_y: float = 0.0, roll: float = 0.0,
                 offset_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """T_camera_object of a tag `distance` m in front of the camera, facing it, then tilted.

    `roll` turns the tag about its normal, `tilt_x`/`tilt_y` about its own x/y axes (rad);
    `offset_xy` shifts it in the camera's x/y (m).
    """
    facing = np.diag([1.0, -1.0, -1.0])  # object z towards the camera, y up in the image
    rotation = (facing @ rotation_about([0, 0, 1], roll) @ rotation_about([1, 0, 0], tilt_x)
                @ rotation_about([0, 1, 0], tilt_y))
    return make_pose(rotation, [offset_xy[0], offset_xy[1], distance])


def clutter_background(width: int, height: int, rng: np.random.Generator,
                       shapes: int = 60) -> np.ndarray:
    """A grey (height x width) scene of random rectangles, lines and blur: edges and corners a
    detector must reject, like a lab bench behind the object."""
    scene = np.full((height, width), 150, np.uint8)
    for _ in range(shapes):
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        w, h = int(rng.integers(5, width // 4)), int(rng.integers(5, height // 4))
        level = int(rng.integers(0, 256))
        if rng.random() < 0.6:
            cv2.rectangle(scene, (x, y), (x + w, y + h), level, -1)
        else:
            cv2.line(scene, (x, y), (x + w, y + h), level, int(rng.integers(1, 6)))
    return cv2.GaussianBlur(scene, (3, 3), 0)
