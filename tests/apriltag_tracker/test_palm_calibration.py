"""camera_in_palm measured from frames of a tag lying at a known pose on the palm."""

import cv2
import numpy as np

from apriltag_tracker.calibration import load_calibration, save_calibration
from apriltag_tracker.palm_calibration import average_pose, main
from apriltag_tracker.synthetic import pinhole_calibration, render_tag
from apriltag_tracker.transforms import (
    invert_pose,
    make_pose,
    pose_to_vector,
    rotation_about,
    rotation_angle_between,
)


def test_average_pose_of_noisy_copies():
    rng = np.random.default_rng(0)
    truth = make_pose(rotation_about([1, 1, 0], 2.5), [0.1, 0.2, 0.3])
    noisy = [make_pose(rotation_about(rng.normal(size=3), 0.01) @ truth[:3, :3],
                       truth[:3, 3] + rng.normal(0, 0.001, 3)) for _ in range(50)]
    mean = average_pose(noisy)
    assert np.linalg.norm(mean[:3, 3] - truth[:3, 3]) < 0.0005
    assert rotation_angle_between(mean[:3, :3], truth[:3, :3]) < 0.003


def test_cli_recovers_the_camera_pose_and_writes_it(tmp_path, capsys):
    camera = pinhole_calibration()
    calibration_file = tmp_path / "camera.yaml"
    save_calibration(camera, calibration_file)
    # Camera 0.4 m from the palm, looking down at it 20 degrees off its normal.
    camera_in_palm_truth = make_pose(
        rotation_about([1, 0, 0], np.radians(200)), [0.0, -0.137, 0.376])
    tag_in_palm = make_pose(rotation_about([0, 0, 1], 0.4), [0.01, -0.02, 0.003])
    tag_in_camera = invert_pose(camera_in_palm_truth) @ tag_in_palm
    assert tag_in_camera[2, 3] > 0.3
    rng = np.random.default_rng(1)
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(6):
        frame = render_tag(camera, tag_in_camera, 2, 0.05, noise_std=2.0, rng=rng)
        cv2.imwrite(str(frames / f"{i:02d}.png"), frame)

    code = main(["--calibration", str(calibration_file), "--source", str(frames),
                 "--tag-id", "2", "--tag-size", "0.05", "--frames", "6", "--write",
                 "--tag-in-palm", *map(str, pose_to_vector(tag_in_palm))])
    assert code == 0
    assert "tag seen in 6 of 6 frames" in capsys.readouterr().out
    measured = load_calibration(calibration_file).camera_in_palm
    assert np.linalg.norm(measured[:3, 3] - camera_in_palm_truth[:3, 3]) < 0.003
    assert np.degrees(rotation_angle_between(measured[:3, :3],
                                             camera_in_palm_truth[:3, :3])) < 0.5


def test_cli_reports_an_unseen_tag(tmp_path, capsys):
    camera = pinhole_calibration()
    calibration_file = tmp_path / "camera.yaml"
    save_calibration(camera, calibration_file)
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "blank.png"), np.full((480, 640), 128, np.uint8))
    code = main(["--calibration", str(calibration_file), "--source", str(frames),
                 "--tag-size", "0.05", "--tag-in-palm", "0", "0", "0", "0", "0", "0", "1"])
    assert code == 1
    assert "not seen" in capsys.readouterr().err
    assert load_calibration(calibration_file).camera_in_palm is None
