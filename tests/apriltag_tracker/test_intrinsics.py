"""Intrinsics from synthetic checkerboard views of a known distorted camera."""

import cv2
import numpy as np

from apriltag_tracker.calibration import CameraCalibration, load_calibration, save_calibration
from apriltag_tracker.intrinsics import main
from apriltag_tracker.synthetic import (
    checkerboard_texture,
    look_at_pose,
    pinhole_calibration,
    render_plane,
)
from apriltag_tracker.transforms import make_pose


def test_recovers_focal_length_centre_and_distortion(tmp_path, capsys):
    # An off-centre principal point and barrel distortion, as real lenses have.
    k = np.array([[600.0, 0.0, 325.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])
    truth = CameraCalibration(640, 480, k, distortion=np.array([-0.2, 0.05, 0.0, 0.0, 0.0]))
    rng = np.random.default_rng(3)
    board, square_px, square = (9, 6), 16, 0.025
    texture = checkerboard_texture(board[0] + 1, board[1] + 1, square_px)
    folder = tmp_path / "views"
    folder.mkdir()
    for i in range(12):
        pose = look_at_pose(rng.uniform(0.45, 0.65), rng.uniform(-0.5, 0.5),
                            rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3),
                            tuple(rng.uniform(-0.08, 0.08, 2)))
        frame = render_plane(truth, pose, texture, square / square_px, supersample=2,
                             noise_std=1.0, rng=rng)
        cv2.imwrite(str(folder / f"{i:02d}.png"), frame)
    cv2.imwrite(str(folder / "no_board.png"), np.full((480, 640), 90, np.uint8))
    output = tmp_path / "camera.yaml"
    kept = make_pose(np.eye(3), [0.1, 0.2, 0.3])
    save_calibration(pinhole_calibration(), output)
    previous = load_calibration(output)
    previous.camera_in_palm = kept
    save_calibration(previous, output)

    code = main(["--images", str(folder), "--board", "9x6", "--square", str(square),
                 "--output", str(output), "--name", "bench_cam"])
    assert code == 0
    assert "board found in 12 of 13 images" in capsys.readouterr().out
    result = load_calibration(output)
    assert result.camera_name == "bench_cam"
    fx, fy, cx, cy = result.rectified_params
    assert abs(fx - 600.0) < 6.0 and abs(fy - 600.0) < 6.0
    assert abs(cx - truth.camera_matrix[0, 2]) < 3.0 and abs(cy - truth.camera_matrix[1, 2]) < 3.0
    assert abs(result.distortion[0] - -0.2) < 0.03
    np.testing.assert_allclose(result.camera_in_palm, kept)  # the palm pose survives


def test_too_few_boards_is_an_error(tmp_path, capsys):
    folder = tmp_path / "views"
    folder.mkdir()
    cv2.imwrite(str(folder / "blank.png"), np.full((480, 640), 90, np.uint8))
    code = main(["--images", str(folder), "--board", "9x6", "--square", "0.025",
                 "--output", str(tmp_path / "out.yaml")])
    assert code == 1 and "found in only 0 of 1 images" in capsys.readouterr().err
    assert not (tmp_path / "out.yaml").exists()
