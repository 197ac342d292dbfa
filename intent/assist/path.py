"""The joint path of a completion: velocity- and acceleration-limited, ending at the goal.

:func:`plan_path` turns the SDM's completion (keyframes in joint space) into one target per
control period: a look-ahead speed profile along the keyframe polyline (sharp corners slowly),
sampled, then smoothed by the shortest moving average that meets the acceleration bound. The
bounds are checked on the sampled path itself, so they hold whatever the keyframes.
"""

from __future__ import annotations

import numpy as np

__all__ = ["plan_path"]


def plan_path(
    q_start: np.ndarray,
    keyframes: np.ndarray,
    v_max: np.ndarray | float,
    dt_s: float,
    a_max: np.ndarray | float = 2.0,
    blend_s: float = 0.1,
) -> np.ndarray:
    """A dense joint path from ``q_start`` (at rest) through ``keyframes``, ending at rest.

    Three stages:

    1. **Speed along the polyline** from the current pose through the keyframes. At full speed a
       segment ``i`` moves with the joint velocity ``u_i`` (its slowest joint at ``v_max``); the
       path runs at ``sigma(t) * u_i`` with a speed scale ``0 <= sigma <= 1``. At a keyframe the
       velocity jumps by ``sigma * (u_{i+1} - u_i)``, so the scale there is capped to keep that
       jump within ``a_max * blend_s / 2`` (sharp corners are taken slowly, straight ones at full
       speed); along a segment ``sigma`` changes at most as fast as gives ``a_max / 2`` on every
       joint. A forward and a backward pass over the keyframes (as in the look-ahead planners of
       CNC controllers) give the fastest such profile from rest to rest, trapezoidal per segment.
    2. **Sampling** it at the control period: every step is an average of velocities within
       ``v_max``, so within ``v_max`` itself.
    3. **A moving average** of the steps over ``w`` periods (a FIR filter, as in Biagiotti &
       Melchiorri's filter-based trajectory planning) smooths the velocity jumps left at the
       keyframes, the start and the stop into ramps. Averages of velocities within ``v_max`` stay
       within it; consecutive averages differ by ``(v[k] - v[k-w]) / w``, and ``w`` is the
       smallest window that keeps every such change within ``a_max * dt`` on every joint — about
       ``blend_s / dt`` after stage 1, which bounds how much a corner is rounded. The steps still
       sum to the same displacement: the path ends exactly at the last keyframe.

    The bounds are checked on the sampled path itself (stage 3), so they hold whatever the
    keyframes; stage 1 only keeps the window, the rounding and the duration small.

    Args:
        q_start: Current joint angles, shape (n_joints,), rad.
        keyframes: Completion keyframes, shape (n, n_joints), rad.
        v_max: Joint speed limits, shape (n_joints,) or a scalar, rad/s (use a fraction of
            the robot's).
        dt_s: Control period, s.
        a_max: Joint acceleration limits, shape (n_joints,) or a scalar, rad/s^2.
        blend_s: Time over which a corner's change of velocity is spread, s: longer rounds
            corners more and takes them faster.

    Returns:
        Targets, one per control period, array of shape (n_steps, n_joints): with
        ``q_start`` before the first and the last held after it, every step's velocity
        (difference / ``dt_s``) is within ``v_max`` and every change of velocity (second
        difference / ``dt_s**2``) within ``a_max``; the last row is the last keyframe.

    Raises:
        ValueError: If a limit, the period or ``blend_s`` is not positive and finite.
    """
    q0 = np.asarray(q_start, dtype=float)
    pts = np.vstack([q0[None], np.asarray(keyframes, dtype=float)])
    n_j = pts.shape[1]
    v = np.broadcast_to(np.asarray(v_max, dtype=float), (n_j,))
    a = np.broadcast_to(np.asarray(a_max, dtype=float), (n_j,))
    for name, val in (("v_max", v), ("a_max", a), ("dt_s", dt_s), ("blend_s", blend_s)):
        arr = np.asarray(val, dtype=float)
        if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
            raise ValueError(f"plan_path: {name} must be positive and finite, got {val}")
    seg = np.diff(pts, axis=0)
    tau = np.max(np.abs(seg) / v, axis=1)  # full-speed time of each segment, s
    keep = tau > 0
    if not keep.any():
        return pts[-1:].copy()
    seg, tau = seg[keep], tau[keep]
    pts = np.vstack([q0[None], q0 + np.cumsum(seg, axis=0)])
    pts[-1] = keyframes[-1]
    s_at = _speed_profile(seg / tau[:, None], tau, a, blend_s, dt_s)
    knots = np.concatenate([[0.0], np.cumsum(tau)])
    poly = np.stack([np.interp(s_at, knots, pts[:, j]) for j in range(n_j)], axis=1)
    poly[-1] = pts[-1]
    step = np.diff(np.vstack([q0[None], poly]), axis=0)  # (n, n_joints), |step| <= v dt
    w = _window(step, a * dt_s * dt_s)
    # Moving average with rest before and after: n + w - 1 steps, the same sum.
    n = len(step)
    c = np.vstack([np.zeros((1, n_j)), np.cumsum(step, axis=0)])
    k = np.arange(n + w - 1)
    avg = (c[np.minimum(k + 1, n)] - c[np.maximum(k + 1 - w, 0)]) / w
    out = q0 + np.cumsum(avg, axis=0)
    out[-1] = pts[-1]  # equal up to rounding: make it exact
    return out


def _speed_profile(
    u: np.ndarray, tau: np.ndarray, a: np.ndarray, blend_s: float, dt_s: float
) -> np.ndarray:
    """Stage 1 and 2: the position along the polyline at each sample time.

    Args:
        u: Full-speed joint velocity of each segment, shape (m, n_joints), rad/s.
        tau: Full-speed duration of each segment, shape (m,), s.
        a: Joint acceleration limits, shape (n_joints,), rad/s^2.
        blend_s: See :func:`plan_path`.
        dt_s: Control period, s.

    Returns:
        The position along the polyline, in full-speed seconds, at the times ``dt, 2 dt,
        ...`` up to the end (the last is the total), array of shape (n,).
    """
    m = len(tau)
    # Speed-scale acceleration per segment: half the budget of its most loaded joint.
    alpha = np.min(0.5 * a / np.maximum(np.abs(u), 1e-12), axis=1)
    jump = np.abs(np.diff(u, axis=0))  # (m - 1, n_joints)
    with np.errstate(divide="ignore"):
        cap = np.min(np.where(jump > 0, 0.5 * a * blend_s / jump, np.inf), axis=1)
    sig = np.concatenate([[0.0], np.minimum(cap, 1.0), [0.0]])  # at the m + 1 points
    for i in range(m):  # forward: reachable from the start
        sig[i + 1] = min(sig[i + 1], np.sqrt(sig[i] ** 2 + 2 * alpha[i] * tau[i]))
    for i in reversed(range(m)):  # backward: able to stop in time
        sig[i] = min(sig[i], np.sqrt(sig[i + 1] ** 2 + 2 * alpha[i] * tau[i]))
    # Each segment: accelerate, cruise, decelerate (phases of constant d sigma / dt).
    starts, s0, v0, acc = [], [], [], []
    t = s = 0.0
    for i in range(m):
        s_in, s_out, al, length = sig[i], sig[i + 1], alpha[i], tau[i]
        peak = min(1.0, np.sqrt(max((s_in**2 + s_out**2) / 2 + al * length, 0.0)))
        d_acc = max((peak**2 - s_in**2) / (2 * al), 0.0)
        d_dec = max((peak**2 - s_out**2) / (2 * al), 0.0)
        d_cruise = max(length - d_acc - d_dec, 0.0)
        for dur, speed, dv in (
            ((peak - s_in) / al, s_in, al),
            (d_cruise / peak, peak, 0.0),
            ((peak - s_out) / al, peak, -al),
        ):
            if dur > 0:
                starts.append(t)
                s0.append(s)
                v0.append(speed)
                acc.append(dv)
                t += dur
                s += speed * dur + 0.5 * dv * dur**2
    total_s, total_t = float(np.sum(tau)), t
    n = max(int(np.ceil(total_t / dt_s - 1e-9)), 1)
    ts = np.arange(1, n + 1) * dt_s
    idx = np.clip(np.searchsorted(np.asarray(starts), ts, side="right") - 1, 0, len(starts) - 1)
    dt_in = ts - np.asarray(starts)[idx]
    s_at = np.asarray(s0)[idx] + np.asarray(v0)[idx] * dt_in + 0.5 * np.asarray(acc)[idx] * dt_in**2
    s_at = np.clip(np.maximum.accumulate(s_at), 0.0, total_s)
    s_at[ts >= total_t] = total_s
    return s_at


def _window(step: np.ndarray, max_change: np.ndarray) -> int:
    """The smallest moving-average window that keeps every per-period change of ``step``
    (array of shape (n, n_joints), with rest before and after) within ``max_change``."""
    peak = np.max(np.abs(step), axis=0)
    # The start from rest and the stop change the velocity by step[0] / w and step[-1] / w;
    # any window of 2 max|step| / max_change or more works (each change <= 2 max|step| / w).
    ends = np.maximum(np.abs(step[0]), np.abs(step[-1]))
    lower = max(int(np.ceil(np.max(ends / max_change))), 1)
    upper = max(int(np.ceil(np.max(2.0 * peak / max_change))), lower)
    for w in range(lower, upper):
        # The averaged velocity changes by (step[k] - step[k - w]) / w, k = 0 .. n + w - 1.
        pad = np.zeros((w, step.shape[1]))
        change = np.vstack([step, pad]) - np.vstack([pad, step])
        if np.all(np.abs(change) <= w * max_change):
            return w
    return upper
