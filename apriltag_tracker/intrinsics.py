"""Camera intrinsics and lens distortion from checkerboard images, written as camera_info YAML.

    python -m apriltag_tracker.intrinsics --images calib_frames/ --board 9x6 --square 0.025 \\
        --output camera.yaml

`--board` counts the inner corners (columns x rows) of the printed checkerboard and
`--square` is the edge of one square (m). Take 15-30 images with the board at different
distances, tilts and positions, covering the corners of the image. The plumb_bob model
(k1 k2 p1 p2 k3) is fitted with OpenCV; the RMS reprojection error is printed (below about
0.5 px is a good calibration). An existing `camera_in_palm` in the output file is kept.
See docs/calibration.md.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

import cv2
import numpy as np

from apriltag_tracker.calibration import (
    CalibrationError,
    CameraCalibration,
    load_calibration,
    save_calibration,
)
from apriltag_tracker.camera_source import IMAGE_SUFFIXES


def find_board(gray: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners (N, 2) of a checkerboard with `board` = (columns, rows), or None."""
    found, corners = cv2.findChessboardCorners(
        gray, board, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria).reshape(-1, 2)


def calibrate(images: list[np.ndarray], board: tuple[int, int],
              square: float) -> tuple[CameraCalibration, float, int]:
    """(calibration, RMS reprojection error in px, images used) from grey checkerboard views."""
    if not images:
        raise CalibrationError("no images to calibrate from")
    height, width = images[0].shape[:2]
    grid = np.zeros((board[0] * board[1], 3), np.float32)
    grid[:, :2] = np.mgrid[0: board[0], 0: board[1]].T.reshape(-1, 2) * square
    object_points, image_points = [], []
    for gray in images:
        if gray.shape[:2] != (height, width):
            raise CalibrationError("all calibration images must have the same size")
        corners = find_board(gray, board)
        if corners is not None:
            object_points.append(grid)
            image_points.append(corners.astype(np.float32))
    if len(image_points) < 3:
        raise CalibrationError(f"the {board[0]}x{board[1]} board was found in only "
                               f"{len(image_points)} of {len(images)} images (need 3 or more)")
    rms, k, d, _, _ = cv2.calibrateCamera(object_points, image_points, (width, height),
                                          None, None)
    calibration = CameraCalibration(width=width, height=height, camera_matrix=k,
                                    distortion=np.asarray(d).reshape(-1)[:5])
    return calibration, float(rms), len(image_points)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Calibrate intrinsics from checkerboards.")
    parser.add_argument("--images", required=True, help="folder of checkerboard images")
    parser.add_argument("--board", required=True, help="inner corners, COLUMNSxROWS (9x6)")
    parser.add_argument("--square", type=float, required=True, help="square edge (m)")
    parser.add_argument("--output", required=True, help="camera_info YAML to write")
    parser.add_argument("--name", default="camera", help="camera_name in the file")
    args = parser.parse_args(argv)
    try:
        columns, rows = (int(v) for v in args.board.lower().split("x"))
    except ValueError:
        parser.error(f"--board must look like 9x6, got {args.board!r}")
    files = sorted(p for p in Path(args.images).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    images = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in files]
    try:
        calibration, rms, used = calibrate([i for i in images if i is not None],
                                           (columns, rows), args.square)
    except CalibrationError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    calibration.camera_name = args.name
    output = Path(args.output)
    if output.exists():
        with contextlib.suppress(CalibrationError):  # an unreadable old file is replaced
            calibration.camera_in_palm = load_calibration(output).camera_in_palm
    save_calibration(calibration, output)
    fx, fy, cx, cy = calibration.rectified_params
    print(f"board found in {used} of {len(files)} images; RMS reprojection error {rms:.3f} px")
    print(f"fx {fx:.2f} fy {fy:.2f} cx {cx:.2f} cy {cy:.2f} px; distortion "
          f"{', '.join(f'{v:.5f}' for v in calibration.distortion)}")
    print(f"written to {output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
