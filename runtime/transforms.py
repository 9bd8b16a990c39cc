"""Rigid transforms (SE(3)) as 4 x 4 homogeneous numpy matrices.

Naming: ``T_a_from_b`` maps points expressed in frame ``b`` into frame ``a``
(``p_a = T_a_from_b @ p_b``). Units are metres and radians throughout.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = [
    "rot_z",
    "make_se3",
    "invert_se3",
    "apply_se3",
    "is_rigid",
    "check_rigid",
    "yaw_from_se3",
    "rot_x",
    "rot_y",
    "quat_to_rot",
    "rot_to_quat",
    "yaw_to_quat",
    "quat_to_yaw",
    "pose_to_se3",
]


def rot_x(angle: float) -> np.ndarray:
    """3 x 3 rotation about +x by ``angle`` radians (roll)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """3 x 3 rotation about +y by ``angle`` radians (pitch; positive tips +x down)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """3 x 3 rotation about +z by ``angle`` radians (counter-clockwise seen from above)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_se3(rotation: np.ndarray | None = None, translation: np.ndarray | None = None) -> np.ndarray:
    """Build a 4 x 4 transform from a 3 x 3 rotation and a 3-vector translation (metres)."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = np.asarray(rotation, dtype=np.float64)
    if translation is not None:
        T[:3, 3] = np.asarray(translation, dtype=np.float64).reshape(3)
    return T


def invert_se3(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4 x 4 transform (uses R^T, not a general matrix inverse)."""
    T = np.asarray(T, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def apply_se3(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Transform ``points`` (N x 3, or N x C with xyz in the first three columns) by ``T``.

    Extra columns (e.g. intensity) are passed through unchanged. Returns a new array with the
    input dtype.
    """
    points = np.asarray(points)
    T = np.asarray(T, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"apply_se3: expected (N, >=3) points, got shape {points.shape}")
    out = points.copy()
    cols = [points[:, k].astype(np.float64) for k in range(3)]
    for i in range(3):  # column by column, float64: ~10x a (N, 3) @ (3, 3) matmul on a 65k-point sweep
        out[:, i] = T[i, 0] * cols[0] + T[i, 1] * cols[1] + T[i, 2] * cols[2] + T[i, 3]
    return out


def is_rigid(T: np.ndarray, atol: float = 1e-5) -> bool:
    """True when ``T`` is a finite 4 x 4 rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return (
        np.allclose(R.T @ R, np.eye(3), atol=atol)
        and abs(np.linalg.det(R) - 1.0) < atol
        and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=atol)
    )


def check_rigid(T: np.ndarray, name: str = "transform", atol: float = 1e-5) -> np.ndarray:
    """Return ``T`` as float64 or raise ``ValueError`` naming ``name`` when it is not rigid."""
    T = np.asarray(T, dtype=np.float64)
    if not is_rigid(T, atol=atol):
        raise ValueError(f"{name} is not a rigid 4x4 transform (orthonormal R, det +1, last row 0 0 0 1): {T.tolist()}")
    return T


def yaw_from_se3(T: np.ndarray) -> float:
    """Heading (rotation about +z, radians) of a transform's x axis, ignoring roll and pitch."""
    T = np.asarray(T, dtype=np.float64)
    return float(np.arctan2(T[1, 0], T[0, 0]))


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(qx, qy, qz, qw)`` (ROS / OptiTrack order) -> 3 x 3 rotation; normalises the input.

    Raises ``ValueError`` on a zero or non-finite quaternion.
    """
    q = np.asarray(q, dtype=np.float64).reshape(4)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"invalid quaternion {q.tolist()}")
    x, y, z, w = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """3 x 3 rotation -> unit quaternion ``(qx, qy, qz, qw)`` with ``qw >= 0``."""
    R = np.asarray(R, dtype=np.float64)
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def yaw_to_quat(yaw: float) -> tuple[float, float, float, float]:
    """Rotation about +z by ``yaw`` rad -> unit quaternion ``(qx, qy, qz, qw)``."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quat_to_yaw(q: Sequence[float]) -> float:
    """Quaternion ``(qx, qy, qz, qw)`` -> heading about +z (rad, in [-pi, pi])."""
    x, y, z, w = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def pose_to_se3(position: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Position (metres) and quaternion ``(qx, qy, qz, qw)`` -> 4 x 4 transform."""
    return make_se3(quat_to_rot(quaternion_xyzw), position)
