"""Rigid transforms: rotation matrices, quaternions (x, y, z, w) and 4x4 homogeneous poses.

Conventions: `T_a_b` is the pose of frame b in frame a, so `p_a = T_a_b @ p_b`; rotations are
3x3 orthonormal matrices with determinant +1; quaternions are ROS order (x, y, z, w).
"""

from __future__ import annotations

import numpy as np


def rotation_about(axis: np.ndarray | list[float], angle: float) -> np.ndarray:
    """Rotation matrix (3x3) of `angle` rad about `axis` (any non-zero 3-vector), Rodrigues."""
    a = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(a)
    if norm == 0.0:
        raise ValueError("rotation axis must be non-zero")
    x, y, z = a / norm
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def make_pose(rotation: np.ndarray, translation: np.ndarray | list[float]) -> np.ndarray:
    """4x4 homogeneous pose from a 3x3 rotation and a translation (m)."""
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return pose


def invert_pose(pose: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid pose."""
    rotation = pose[:3, :3]
    return make_pose(rotation.T, -rotation.T @ pose[:3, 3])


def quaternion_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) with w >= 0 of a 3x3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=float)
    trace = np.trace(m)
    if trace > 0.0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    quat = np.asarray(q)
    quat /= np.linalg.norm(quat)
    return -quat if quat[3] < 0.0 else quat


def matrix_from_quaternion(quat: np.ndarray | list[float]) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (x, y, z, w); the quaternion is normalised first."""
    q = np.asarray(quat, dtype=float)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"quaternion {q.tolist()} is not a rotation")
    x, y, z, w = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_from_vector(values: np.ndarray | list[float]) -> np.ndarray:
    """4x4 pose from 7 numbers: translation x, y, z (m) then quaternion x, y, z, w."""
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.shape != (7,):
        raise ValueError(f"a pose needs 7 numbers (x y z qx qy qz qw), got {v.size}")
    return make_pose(matrix_from_quaternion(v[3:]), v[:3])


def pose_to_vector(pose: np.ndarray) -> np.ndarray:
    """The 7 numbers (x, y, z, qx, qy, qz, qw) of a 4x4 pose."""
    return np.concatenate([pose[:3, 3], quaternion_from_matrix(pose[:3, :3])])


def rotation_angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (rad, in [0, pi]) of the rotation taking 3x3 rotation `a` to `b`."""
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))
