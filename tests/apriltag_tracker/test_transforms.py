"""Rotation, quaternion and pose helpers."""

import numpy as np
import pytest

from apriltag_tracker.transforms import (
    invert_pose,
    make_pose,
    matrix_from_quaternion,
    pose_from_vector,
    pose_to_vector,
    quaternion_from_matrix,
    rotation_about,
    rotation_angle_between,
)


def test_rotation_about_is_right_handed():
    np.testing.assert_allclose(rotation_about([0, 0, 1], np.pi / 2) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-12)


def test_quaternion_round_trip_over_random_rotations():
    rng = np.random.default_rng(0)
    for _ in range(200):
        rotation = rotation_about(rng.normal(size=3), rng.uniform(-np.pi, np.pi))
        quat = quaternion_from_matrix(rotation)
        assert quat[3] >= 0.0 and np.isclose(np.linalg.norm(quat), 1.0)
        np.testing.assert_allclose(matrix_from_quaternion(quat), rotation, atol=1e-9)
    # 90 degrees about z is (0, 0, sin 45, cos 45) in ROS order.
    np.testing.assert_allclose(quaternion_from_matrix(rotation_about([0, 0, 1], np.pi / 2)),
                               [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)


def test_pose_vector_round_trip_and_inverse():
    pose = make_pose(rotation_about([1, 2, 3], 0.7), [0.1, -0.2, 0.3])
    np.testing.assert_allclose(pose_from_vector(pose_to_vector(pose)), pose, atol=1e-12)
    np.testing.assert_allclose(invert_pose(pose) @ pose, np.eye(4), atol=1e-12)
    assert rotation_angle_between(pose[:3, :3], np.eye(3)) == pytest.approx(0.7)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="7 numbers"):
        pose_from_vector([0, 0, 0, 1])
    with pytest.raises(ValueError, match="not a rotation"):
        matrix_from_quaternion([0, 0, 0, 0])
    with pytest.raises(ValueError, match="non-zero"):
        rotation_about([0, 0, 0], 1.0)
