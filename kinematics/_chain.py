"""Compiled forward kinematics and Jacobian of a serial chain of revolute joints (:class:`Chain`).

The IK loops evaluate FK and the Jacobian many times per solve, and a Python round trip into
Pinocchio (~5 µs) would dominate them; :class:`telesdm.kinematics.RobotModel` extracts the chain
from Pinocchio's model into these numba kernels, which the tests hold to Pinocchio to 1e-12.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class Chain(NamedTuple):
    """A serial chain of revolute joints, as the kernels take it (all float64, C-contiguous).

    Attributes:
        rots: Array of shape (n, 3, 3), rotation of joint i's frame in its parent joint's frame
            at q_i = 0 (the base frame for joint 0).
        trans: Array of shape (n, 3), origin of joint i's frame in its parent's frame, m.
        axes: Array of shape (n, 3), unit rotation axis of joint i in its own frame.
        tip_rot: Array of shape (3, 3), the tip frame in the last joint's frame.
        tip_trans: Array of shape (3,), the tip frame's origin in the last joint's frame, m.
    """

    rots: np.ndarray
    trans: np.ndarray
    axes: np.ndarray
    tip_rot: np.ndarray
    tip_trans: np.ndarray


@njit(cache=True)
def _axis_angle_matrix(axis: np.ndarray, angle: float, out: np.ndarray) -> None:
    """Rodrigues' formula: rotation by ``angle`` (rad) about the unit ``axis`` into ``out``."""
    c = np.cos(angle)
    s = np.sin(angle)
    v = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    out[0, 0] = c + x * x * v
    out[0, 1] = x * y * v - z * s
    out[0, 2] = x * z * v + y * s
    out[1, 0] = y * x * v + z * s
    out[1, 1] = c + y * y * v
    out[1, 2] = y * z * v - x * s
    out[2, 0] = z * x * v - y * s
    out[2, 1] = z * y * v + x * s
    out[2, 2] = c + z * z * v


@njit(cache=True)
def _matmul3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` for 3x3 matrices (``out`` must not alias ``a`` or ``b``)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True)
def fk_jac_into(
    q: np.ndarray,
    rots: np.ndarray,
    trans: np.ndarray,
    axes: np.ndarray,
    tip_rot: np.ndarray,
    tip_trans: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    jac: np.ndarray,
    want_jac: bool,
) -> None:
    """Tip pose and (optionally) its LOCAL_WORLD_ALIGNED Jacobian, written into the outputs.

    Args:
        q: Joint angles, array of shape (n,), rad.
        rots, trans, axes, tip_rot, tip_trans: The chain (see :class:`Chain`).
        pos: Output tip position, array of shape (3,), m.
        rot: Output tip rotation, array of shape (3, 3).
        jac: Output Jacobian, array of shape (6, n): rows [linear (m/rad); angular (1)].
        want_jac: Skip the Jacobian when False.
    """
    n = q.shape[0]
    r = np.eye(3)  # (3, 3) current frame in base
    tmp = np.empty((3, 3))
    jrot = np.empty((3, 3))
    p = np.zeros(3)  # (3,) m, current frame origin in base
    origins = np.empty((n, 3))  # (n, 3) m, joint origins in base
    zs = np.empty((n, 3))  # (n, 3) joint axes in base
    for i in range(n):
        for k in range(3):
            p[k] += r[k, 0] * trans[i, 0] + r[k, 1] * trans[i, 1] + r[k, 2] * trans[i, 2]
        _matmul3(r, rots[i], tmp)
        for k in range(3):
            origins[i, k] = p[k]
            zs[i, k] = tmp[k, 0] * axes[i, 0] + tmp[k, 1] * axes[i, 1] + tmp[k, 2] * axes[i, 2]
        _axis_angle_matrix(axes[i], q[i], jrot)
        _matmul3(tmp, jrot, r)
    for k in range(3):
        pos[k] = p[k] + r[k, 0] * tip_trans[0] + r[k, 1] * tip_trans[1] + r[k, 2] * tip_trans[2]
    _matmul3(r, tip_rot, rot)
    if not want_jac:
        return
    for i in range(n):
        dx = pos[0] - origins[i, 0]
        dy = pos[1] - origins[i, 1]
        dz = pos[2] - origins[i, 2]
        zx, zy, zz = zs[i, 0], zs[i, 1], zs[i, 2]
        jac[0, i] = zy * dz - zz * dy
        jac[1, i] = zz * dx - zx * dz
        jac[2, i] = zx * dy - zy * dx
        jac[3, i] = zx
        jac[4, i] = zy
        jac[5, i] = zz


@njit(cache=True)
def log3_into(r: np.ndarray, out: np.ndarray) -> float:
    """Rotation vector (axis * angle, rad) of the rotation matrix ``r``; returns the angle."""
    cos_t = 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)
    cos_t = min(1.0, max(-1.0, cos_t))
    sx = 0.5 * (r[2, 1] - r[1, 2])
    sy = 0.5 * (r[0, 2] - r[2, 0])
    sz = 0.5 * (r[1, 0] - r[0, 1])
    sin_t = np.sqrt(sx * sx + sy * sy + sz * sz)
    theta = np.arctan2(sin_t, cos_t)
    if theta < 1e-8:
        out[0], out[1], out[2] = sx, sy, sz
        return sin_t
    if theta < np.pi - 1e-4:
        k = theta / sin_t
        out[0], out[1], out[2] = sx * k, sy * k, sz * k
        return theta
    # Near pi: the axis from the symmetric part, its sign from the antisymmetric part.
    v = 1.0 - cos_t
    ax = np.sqrt(max(0.0, (r[0, 0] - cos_t) / v))
    ay = np.sqrt(max(0.0, (r[1, 1] - cos_t) / v))
    az = np.sqrt(max(0.0, (r[2, 2] - cos_t) / v))
    if ax >= ay and ax >= az:
        ay = np.copysign(ay, r[0, 1] + r[1, 0])
        az = np.copysign(az, r[0, 2] + r[2, 0])
        if sx < 0.0:
            ax, ay, az = -ax, -ay, -az
    elif ay >= az:
        ax = np.copysign(ax, r[0, 1] + r[1, 0])
        az = np.copysign(az, r[1, 2] + r[2, 1])
        if sy < 0.0:
            ax, ay, az = -ax, -ay, -az
    else:
        ax = np.copysign(ax, r[0, 2] + r[2, 0])
        ay = np.copysign(ay, r[1, 2] + r[2, 1])
        if sz < 0.0:
            ax, ay, az = -ax, -ay, -az
    norm = np.sqrt(ax * ax + ay * ay + az * az)
    out[0], out[1], out[2] = ax / norm * theta, ay / norm * theta, az / norm * theta
    return theta


@njit(cache=True)
def pose_error_into(
    pos: np.ndarray,
    rot: np.ndarray,
    target_pos: np.ndarray,
    target_rot: np.ndarray,
    use_rot: bool,
    err: np.ndarray,
) -> tuple[float, float]:
    """Pose error ``[p* - p; log(R* R^T)]`` into ``err`` (6,); returns (pos_err_m, rot_err_rad).

    The angular part is expressed in the base frame, so that ``J @ dq ~= err`` for the
    LOCAL_WORLD_ALIGNED Jacobian. Without ``use_rot`` it is zero.
    """
    for k in range(3):
        err[k] = target_pos[k] - pos[k]
    pos_err = np.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2])
    if not use_rot:
        err[3] = err[4] = err[5] = 0.0
        return pos_err, 0.0
    rel = np.empty((3, 3))  # R* R^T
    for i in range(3):
        for j in range(3):
            rel[i, j] = (
                target_rot[i, 0] * rot[j, 0]
                + target_rot[i, 1] * rot[j, 1]
                + target_rot[i, 2] * rot[j, 2]
            )
    w = np.empty(3)
    rot_err = log3_into(rel, w)
    err[3], err[4], err[5] = w[0], w[1], w[2]
    return pos_err, rot_err


@njit(cache=True)
def solve_spd_into(h: np.ndarray, b: np.ndarray, out: np.ndarray) -> bool:
    """Solve ``h @ out = b`` for a symmetric positive-definite ``h`` (n, n) by Cholesky.

    ``h`` is overwritten. Returns False (and leaves ``out`` undefined) if ``h`` is not
    numerically positive definite.
    """
    n = h.shape[0]
    for j in range(n):
        d = h[j, j]
        for k in range(j):
            d -= h[j, k] * h[j, k]
        if d <= 1e-300:
            return False
        d = np.sqrt(d)
        h[j, j] = d
        for i in range(j + 1, n):
            s = h[i, j]
            for k in range(j):
                s -= h[i, k] * h[j, k]
            h[i, j] = s / d
    for i in range(n):  # forward: L y = b
        s = b[i]
        for k in range(i):
            s -= h[i, k] * out[k]
        out[i] = s / h[i, i]
    for i in range(n - 1, -1, -1):  # backward: L^T x = y
        s = out[i]
        for k in range(i + 1, n):
            s -= h[k, i] * out[k]
        out[i] = s / h[i, i]
    return True


@njit(cache=True)
def fk_batch(
    qs: np.ndarray,
    rots: np.ndarray,
    trans: np.ndarray,
    axes: np.ndarray,
    tip_rot: np.ndarray,
    tip_trans: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Tip positions (m, 3) and rotations (m, 3, 3) of configurations ``qs`` (m, n)."""
    m, n = qs.shape
    pos = np.empty((m, 3))
    rot = np.empty((m, 3, 3))
    jac = np.empty((6, n))
    for k in range(m):
        fk_jac_into(qs[k], rots, trans, axes, tip_rot, tip_trans, pos[k], rot[k], jac, False)
    return pos, rot


@njit(cache=True)
def all_finite(a: np.ndarray) -> bool:
    """True if no entry of ``a`` (any shape) is NaN or inf."""
    for x in a.flat:
        if not np.isfinite(x):
            return False
    return True


@njit(cache=True)
def rotation_defect(r: np.ndarray) -> float:
    """Largest entry of ``|r r^T - I|`` for a (3, 3) ``r``; inf if it is not finite or det < 0."""
    if not all_finite(r):
        return np.inf
    worst = 0.0
    for i in range(3):
        for j in range(3):
            d = r[i, 0] * r[j, 0] + r[i, 1] * r[j, 1] + r[i, 2] * r[j, 2] - (1.0 if i == j else 0.0)
            worst = max(worst, abs(d))
    det = (
        r[0, 0] * (r[1, 1] * r[2, 2] - r[1, 2] * r[2, 1])
        - r[0, 1] * (r[1, 0] * r[2, 2] - r[1, 2] * r[2, 0])
        + r[0, 2] * (r[1, 0] * r[2, 1] - r[1, 1] * r[2, 0])
    )
    return worst if det > 0.0 else np.inf
