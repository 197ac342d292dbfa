"""Rotation helpers: unit quaternions (w, x, y, z) <-> rotation matrices, rotation vectors.

>>> q = np.array([np.cos(0.25), 0.0, 0.0, np.sin(0.25)])   # 0.5 rad about z
>>> bool(np.allclose(matrix_to_quat(quat_to_matrix(q)), q))
True
"""

from __future__ import annotations

import numpy as np

from telesdm.kinematics._chain import log3_into
from telesdm.kinematics.errors import InvalidInputError

__all__ = ["as_rotation_matrix", "matrix_to_quat", "quat_to_matrix", "rotation_angle"]


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (4,) in (w, x, y, z) order (normalised first).

    Raises:
        InvalidInputError: wrong shape, NaN/inf or a zero quaternion.
    """
    q = np.asarray(quat, dtype=np.float64)
    if q.shape != (4,):
        raise InvalidInputError("quat", q.shape, (4,), "wrong shape")
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm < 1e-12:
        raise InvalidInputError("quat", q.shape, (4,), f"not a finite non-zero quaternion: {q}")
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) in (w, x, y, z) order with w >= 0 of a rotation matrix (3, 3)."""
    r = np.asarray(rot, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise InvalidInputError("rot", r.shape, (3, 3), "not a finite 3x3 matrix")
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array(
            [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        )
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array(
            [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
        )
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array(
            [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
        )
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array(
            [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
        )
    q /= np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def as_rotation_matrix(name: str, rot: np.ndarray) -> np.ndarray:
    """Accept a rotation matrix (3, 3) or a (w, x, y, z) quaternion (4,); return a (3, 3) matrix."""
    arr = np.asarray(rot, dtype=np.float64)
    if arr.shape == (4,):
        return quat_to_matrix(arr)
    if arr.shape != (3, 3):
        raise InvalidInputError(
            name, arr.shape, (3, 3), "expected a rotation matrix or a quaternion"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(name, arr.shape, (3, 3), "not finite")
    return np.ascontiguousarray(arr)


def rotation_angle(rot_a: np.ndarray, rot_b: np.ndarray) -> float:
    """Angle of the rotation between two rotation matrices (3, 3), rad in [0, pi]."""
    rel = np.ascontiguousarray(np.asarray(rot_a, dtype=np.float64) @ np.asarray(rot_b).T)
    return float(log3_into(rel, np.empty(3)))
