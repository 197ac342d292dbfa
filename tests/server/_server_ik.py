"""Test helper: position + tool-axis IK for the PA10 (damped least squares on Pinocchio).

Used by the server tests to drive the arm onto the scene's touch points. Kept local to the
tests so that the server tests do not depend on the IK library under development.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from telesdm.server.sim import default_urdf_path

_MODEL = pin.buildModelFromUrdf(str(default_urdf_path()))
_DATA = _MODEL.createData()
_TIP = _MODEL.getFrameId("tool_tip")


def tip(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool-tip position (3,) and tool axis (3,) (its local z) in the base frame."""
    pin.framesForwardKinematics(_MODEL, _DATA, q)
    oMf = _DATA.oMf[_TIP]
    return oMf.translation.copy(), oMf.rotation[:, 2].copy()


def solve(
    target: np.ndarray, axis: np.ndarray, q0: np.ndarray, iters: int = 300, damping: float = 1e-3
) -> tuple[np.ndarray, float]:
    """Joint angles putting the tip at ``target`` (3,) with the tool pointing along ``axis`` (3,).

    Returns ``(q, error)`` where error is the position error (m) plus the axis error (rad).
    """
    q = np.array(q0, dtype=float)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    lo, hi = _MODEL.lowerPositionLimit, _MODEL.upperPositionLimit
    err = np.inf
    for _ in range(iters):
        pos, z = tip(q)
        e = np.concatenate([target - pos, np.cross(z, axis)])
        err = float(np.linalg.norm(e[:3]) + np.linalg.norm(e[3:]))
        if err < 1e-5:
            break
        J = pin.computeFrameJacobian(_MODEL, _DATA, q, _TIP, pin.LOCAL_WORLD_ALIGNED)
        dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
        q = np.clip(q + np.clip(dq, -0.2, 0.2), lo, hi)
    return q, err
