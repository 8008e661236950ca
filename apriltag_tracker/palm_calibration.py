"""Measure camera_in_palm (the camera's pose in the palm frame) from a tag at a known palm pose.

Put a flat tag on the palm at a pose you know in the palm frame (`--tag-in-palm`), keep the
camera where it will stay, and run:

    python -m apriltag_tracker.palm_calibration --calibration camera.yaml --source 0 \\
        --tag-id 0 --tag-size 0.04 --tag-in-palm 0 0 0.002 0 0 0 1 --frames 30 --write

It averages the tag's pose over `--frames` detections, computes
T_palm_camera = T_palm_tag @ inv(T_camera_tag), prints it with the spread of the measurements,
and with `--write` stores it as `camera_in_palm` in the calibration file. See
docs/calibration.md.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from apriltag_tracker.calibration import Undistorter, load_calibration, save_calibration
from apriltag_tracker.camera_source import CameraError, SourceConfig, StreamEnded, open_source
from apriltag_tracker.detector import DetectorConfig, TagDetector, TagObservation
from apriltag_tracker.image_codec import to_gray
from apriltag_tracker.transforms import (
    invert_pose,
    make_pose,
    matrix_from_quaternion,
    pose_from_vector,
    pose_to_vector,
    quaternion_from_matrix,
    rotation_angle_between,
)


def average_pose(poses: list[np.ndarray]) -> np.ndarray:
    """Mean of 4x4 poses: mean translation, normalised mean of sign-aligned quaternions."""
    if not poses:
        raise ValueError("no poses to average")
    quats = np.array([quaternion_from_matrix(p[:3, :3]) for p in poses])
    quats[quats @ quats[0] < 0.0] *= -1.0
    mean_rotation = matrix_from_quaternion(quats.mean(axis=0))
    return make_pose(mean_rotation, np.mean([p[:3, 3] for p in poses], axis=0))


def consistent_tag_poses(observations: list[TagObservation]) -> list[np.ndarray]:
    """T_camera_tag per observation, taking whichever ambiguity solution agrees with the first."""
    reference = observations[0].pose
    chosen = []
    for obs in observations:
        options = [obs.pose] + ([obs.alternative] if obs.alternative is not None else [])
        chosen.append(min(options, key=lambda p: rotation_angle_between(p[:3, :3],
                                                                       reference[:3, :3])))
    return chosen


def camera_in_palm(tag_in_camera: list[np.ndarray], tag_in_palm: np.ndarray) -> np.ndarray:
    """T_palm_camera from measured T_camera_tag poses and the tag's known pose T_palm_tag."""
    return tag_in_palm @ invert_pose(average_pose(tag_in_camera))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Measure camera_in_palm with a tag on the palm.")
    parser.add_argument("--calibration", required=True, help="camera_info YAML of the camera")
    parser.add_argument("--source", default="0", help="device, video file or image folder")
    parser.add_argument("--tag-id", type=int, default=0)
    parser.add_argument("--tag-size", type=float, required=True, help="black square edge (m)")
    parser.add_argument("--tag-in-palm", type=float, nargs=7, required=True,
                        metavar=("X", "Y", "Z", "QX", "QY", "QZ", "QW"),
                        help="the tag's pose in the palm frame (m, quaternion)")
    parser.add_argument("--frames", type=int, default=30, help="detections to average")
    parser.add_argument("--write", action="store_true", help="store it in the calibration file")
    args = parser.parse_args(argv)

    calibration = load_calibration(args.calibration)
    undistort = Undistorter(calibration)
    detector = TagDetector(DetectorConfig(tag_ids=[args.tag_id], tag_size=args.tag_size))
    observations: list[TagObservation] = []
    attempts = 0
    try:
        with open_source(SourceConfig(source=args.source, width=calibration.width,
                                      height=calibration.height)) as source:
            while len(observations) < args.frames and attempts < 20 * args.frames:
                attempts += 1
                image = source.read().image
                gray = image if image.ndim == 2 else to_gray(image, "bgr8")
                found = detector.detect(undistort(gray), calibration.rectified_params)
                observations.extend(found[:1])
    except StreamEnded:
        pass  # a file or folder with fewer frames than asked: use what was seen
    except CameraError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    if not observations:
        print(f"error: tag {args.tag_id} not seen in {attempts} frames", file=sys.stderr)
        return 1

    poses = consistent_tag_poses(observations)
    result = camera_in_palm(poses, pose_from_vector(args.tag_in_palm))
    spread_mm = 1e3 * np.std([p[:3, 3] for p in poses], axis=0).max()
    mean_tag = average_pose(poses)
    spread_deg = np.degrees(max(rotation_angle_between(p[:3, :3], mean_tag[:3, :3])
                                for p in poses))
    vector = pose_to_vector(result)
    print(f"tag seen in {len(poses)} of {attempts} frames; spread {spread_mm:.2f} mm, "
          f"{spread_deg:.2f} deg")
    print("camera_in_palm:")
    print(f"  translation: [{', '.join(f'{v:.6f}' for v in vector[:3])}]")
    print(f"  quaternion: [{', '.join(f'{v:.6f}' for v in vector[3:])}]")
    if args.write:
        calibration.camera_in_palm = result
        save_calibration(calibration, args.calibration)
        print(f"written to {args.calibration}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
