"""Compiled iteration loops of the IK solvers (private; see :mod:`telesdm.kinematics.ik`).

Every loop returns one tuple: ``(q_best (n,), pos_err_m, rot_err_rad, iterations, n_perturbations)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from telesdm.kinematics._chain import fk_jac_into, pose_error_into, solve_spd_into

PRECOND_NONE = 0
"""Plain steepest descent: c_t is a scalar (Cauchy step times an adaptive factor)."""
PRECOND_GAUSS_NEWTON = 1
"""c_t = (J^T W J + mu_t I)^-1: the Levenberg-Marquardt metric (mu_t adapted)."""


@njit(cache=True)
def _cost(err: np.ndarray, w_rot2: float) -> float:
    """0.5 * err^T W err with W = diag(1, 1, 1, w^2, w^2, w^2)."""
    lin = err[0] * err[0] + err[1] * err[1] + err[2] * err[2]
    ang = err[3] * err[3] + err[4] * err[4] + err[5] * err[5]
    return 0.5 * (lin + w_rot2 * ang)


@njit(cache=True)
def gradient_descent(
    q0: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    rots: np.ndarray,
    trans: np.ndarray,
    axes: np.ndarray,
    tip_rot: np.ndarray,
    tip_trans: np.ndarray,
    target_pos: np.ndarray,
    target_rot: np.ndarray,
    use_rot: bool,
    w_rot: float,
    pos_tol: float,
    rot_tol: float,
    max_iters: int,
    settle_iters: int,
    precond: int,
    mu0: float,
    mu_min: float,
    mu_max: float,
    stall_ratio: float,
    noise: np.ndarray,
) -> tuple[np.ndarray, float, float, int, int]:
    """Gradient descent on the pose cost, Eq. B.2: ``q <- clip(q - c_t grad e(q) + r_t)``.

    Args:
        q0: Start, array of shape (n,), rad (clipped into the limits first).
        q_min, q_max: Limits, arrays of shape (n,), rad.
        rots, trans, axes, tip_rot, tip_trans: The chain (:mod:`._chain`).
        target_pos: (3,) m. target_rot: (3, 3), ignored unless ``use_rot``.
        w_rot: Orientation weight, m/rad (cost = 0.5 |dp|^2 + 0.5 w^2 |dtheta|^2).
        pos_tol, rot_tol: Convergence tolerances, m and rad.
        max_iters: Iteration budget (each iteration evaluates FK + Jacobian once).
        settle_iters: No perturbation in the last ``settle_iters`` iterations (epsilon = 0):
            the search restarts from the best point and settles there.
        precond: :data:`PRECOND_GAUSS_NEWTON` or :data:`PRECOND_NONE`.
        mu0: Initial damping mu_0 of the metric, m^2.
        mu_min: Floor of the damping, m^2: keeps the steps short near singularities, where the
            undamped step would flip the arm to a mirrored branch.
        mu_max: A step rejected at a damping above this counts as a stall.
        stall_ratio: An accepted step that lowers the cost by less than this fraction stalls.
        noise: Perturbations r_t, array of shape (n_max_perturb, n), already in [-eps, eps];
            row k is used at the k-th stall. No rows: no perturbation.
    """
    n = q0.shape[0]
    w2 = w_rot * w_rot
    q = np.minimum(np.maximum(q0, q_min), q_max)
    pos = np.empty(3)
    rot = np.empty((3, 3))
    jac = np.empty((6, n))
    err = np.empty(6)
    q_new = np.empty(n)
    pos_new = np.empty(3)
    rot_new = np.empty((3, 3))
    jac_new = np.empty((6, n))
    err_new = np.empty(6)
    grad = np.empty(n)  # (n,) gradient of the cost, m^2/rad
    step = np.empty(n)  # (n,) rad
    h = np.empty((n, n))
    active = np.empty(n, dtype=np.bool_)

    fk_jac_into(q, rots, trans, axes, tip_rot, tip_trans, pos, rot, jac, True)
    pos_err, rot_err = pose_error_into(pos, rot, target_pos, target_rot, use_rot, err)
    cost = _cost(err, w2)
    q_best = q.copy()
    best = (cost, pos_err, rot_err)
    mu = mu0
    alpha = 1.0  # adaptive factor of the plain descent step
    n_perturb = 0
    it = 0
    while it < max_iters:
        if pos_err <= pos_tol and (not use_rot or rot_err <= rot_tol):
            break
        if n_perturb > 0 and it == max_iters - settle_iters and best[0] < cost:
            # Settling phase: epsilon = 0 from here on, starting from the best point.
            q[:] = q_best
            fk_jac_into(q, rots, trans, axes, tip_rot, tip_trans, pos, rot, jac, True)
            pos_err, rot_err = pose_error_into(pos, rot, target_pos, target_rot, use_rot, err)
            cost = _cost(err, w2)
            mu = mu0
        it += 1
        # grad e = -J^T W err; joints at a limit whose descent direction points outwards
        # are held (projected gradient), so that the others can still move.
        for i in range(n):
            g = -(jac[0, i] * err[0] + jac[1, i] * err[1] + jac[2, i] * err[2])
            g -= w2 * (jac[3, i] * err[3] + jac[4, i] * err[4] + jac[5, i] * err[5])
            grad[i] = g
            active[i] = not ((q[i] <= q_min[i] and g > 0.0) or (q[i] >= q_max[i] and g < 0.0))
        gnorm2 = 0.0
        for i in range(n):
            gnorm2 += grad[i] * grad[i] if active[i] else 0.0
        vanished = gnorm2 <= 1e-24 * cost  # a singularity, or a minimum at a joint limit
        if vanished:
            pass
        elif precond == PRECOND_GAUSS_NEWTON:
            for i in range(n):
                for j in range(i + 1):
                    v = 0.0
                    if active[i] and active[j]:
                        v = jac[0, i] * jac[0, j] + jac[1, i] * jac[1, j] + jac[2, i] * jac[2, j]
                        v += w2 * (
                            jac[3, i] * jac[3, j] + jac[4, i] * jac[4, j] + jac[5, i] * jac[5, j]
                        )
                    h[i, j] = v
                    h[j, i] = v
                h[i, i] += mu
            ng = np.empty(n)
            for i in range(n):
                ng[i] = -grad[i] if active[i] else 0.0
            if not solve_spd_into(h, ng, step):
                step[:] = 0.0
        else:
            # Cauchy step on the linearised cost: c = |g|^2 / |W^1/2 J g|^2.
            gg = 0.0
            jg = np.zeros(6)
            for i in range(n):
                if active[i]:
                    gg += grad[i] * grad[i]
                    for k in range(6):
                        jg[k] += jac[k, i] * grad[i]
            den = jg[0] ** 2 + jg[1] ** 2 + jg[2] ** 2 + w2 * (jg[3] ** 2 + jg[4] ** 2 + jg[5] ** 2)
            c = alpha * gg / den if den > 1e-300 else 0.0
            for i in range(n):
                step[i] = -c * grad[i] if active[i] else 0.0
        cost_new = np.inf  # of the candidate q_new = clip(q + step)
        pe = re = 0.0
        if not vanished:
            for i in range(n):
                q_new[i] = min(max(q[i] + step[i], q_min[i]), q_max[i])
            fk_jac_into(
                q_new, rots, trans, axes, tip_rot, tip_trans, pos_new, rot_new, jac_new, True
            )
            pe, re = pose_error_into(pos_new, rot_new, target_pos, target_rot, use_rot, err_new)
            cost_new = _cost(err_new, w2)
        stalled = vanished
        if vanished:
            pass
        elif cost_new < cost:
            stalled = cost - cost_new < stall_ratio * cost
            q, q_new = q_new, q
            pos, pos_new = pos_new, pos
            rot, rot_new = rot_new, rot
            jac, jac_new = jac_new, jac
            err, err_new = err_new, err
            cost, pos_err, rot_err = cost_new, pe, re
            mu = max(mu * 0.3, mu_min)
            alpha = min(alpha * 1.25, 1.0)
            if cost < best[0]:
                q_best[:] = q
                best = (cost, pos_err, rot_err)
        else:
            mu *= 4.0
            alpha *= 0.5
            stalled = mu > mu_max or alpha < 1e-6
        if stalled and n_perturb < noise.shape[0] and it < max_iters - settle_iters:
            # r_t: kick the search out of a vanishing gradient (singularity, local minimum).
            for i in range(n):
                q[i] = min(max(q[i] + noise[n_perturb, i], q_min[i]), q_max[i])
            n_perturb += 1
            fk_jac_into(q, rots, trans, axes, tip_rot, tip_trans, pos, rot, jac, True)
            pos_err, rot_err = pose_error_into(pos, rot, target_pos, target_rot, use_rot, err)
            cost = _cost(err, w2)
            mu = mu0
            alpha = 1.0
            if cost < best[0]:
                q_best[:] = q
                best = (cost, pos_err, rot_err)
        elif vanished or (stalled and (mu > mu_max * 1e3 or alpha < 1e-12)):
            break  # a stationary point that no perturbation may leave
    return q_best, best[1], best[2], it, n_perturb


@njit(cache=True)
def damped_least_squares(
    q0: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    rots: np.ndarray,
    trans: np.ndarray,
    axes: np.ndarray,
    tip_rot: np.ndarray,
    tip_trans: np.ndarray,
    target_pos: np.ndarray,
    target_rot: np.ndarray,
    use_rot: bool,
    w_rot: float,
    pos_tol: float,
    rot_tol: float,
    max_iters: int,
    damping: float,
    max_step: float,
) -> tuple[np.ndarray, float, float, int, int]:
    """Classic damped least squares on the weighted task rows, then clip to the limits.

    With ``A = W^1/2 J`` and ``b = W^1/2 err`` (``W^1/2 = diag(1, 1, 1, w_rot, w_rot, w_rot)``)
    the step is ``dq = A^T (A A^T + lambda^2 I)^-1 b``, that is
    ``dq = J^T W^1/2 (W^1/2 J J^T W^1/2 + lambda^2 I)^-1 W^1/2 err`` with ``lambda = damping``.
    Fixed damping, no line search, no perturbation (the comparison baseline). Task rows are
    weighted as in :func:`gradient_descent`; without ``use_rot`` only the 3 position rows are
    used. Steps longer than ``max_step`` (rad, max-norm) are scaled down.
    """
    n = q0.shape[0]
    m = 6 if use_rot else 3
    q = np.minimum(np.maximum(q0, q_min), q_max)
    pos = np.empty(3)
    rot = np.empty((3, 3))
    jac = np.empty((6, n))
    err = np.empty(6)
    a = np.empty((m, n))  # (m, n) weighted Jacobian
    b = np.empty(m)  # (m,) weighted error
    h = np.empty((m, m))
    y = np.empty(m)
    w2 = w_rot * w_rot
    fk_jac_into(q, rots, trans, axes, tip_rot, tip_trans, pos, rot, jac, True)
    pos_err, rot_err = pose_error_into(pos, rot, target_pos, target_rot, use_rot, err)
    q_best = q.copy()
    best = (_cost(err, w2), pos_err, rot_err)
    it = 0
    while it < max_iters:
        if pos_err <= pos_tol and (not use_rot or rot_err <= rot_tol):
            break
        it += 1
        for k in range(m):
            wk = 1.0 if k < 3 else w_rot
            b[k] = wk * err[k]
            for i in range(n):
                a[k, i] = wk * jac[k, i]
        for k in range(m):
            for j in range(k + 1):
                v = 0.0
                for i in range(n):
                    v += a[k, i] * a[j, i]
                h[k, j] = v
                h[j, k] = v
            h[k, k] += damping * damping
        if not solve_spd_into(h, b, y):
            break
        big = 0.0
        step = np.zeros(n)
        for i in range(n):
            for k in range(m):
                step[i] += a[k, i] * y[k]
            big = max(big, abs(step[i]))
        scale = max_step / big if big > max_step else 1.0
        for i in range(n):
            q[i] = min(max(q[i] + scale * step[i], q_min[i]), q_max[i])
        fk_jac_into(q, rots, trans, axes, tip_rot, tip_trans, pos, rot, jac, True)
        pos_err, rot_err = pose_error_into(pos, rot, target_pos, target_rot, use_rot, err)
        cost = _cost(err, w2)
        if cost < best[0]:
            q_best[:] = q
            best = (cost, pos_err, rot_err)
    return q_best, best[1], best[2], it, 0


@njit(cache=True)
def steepest_descent_literal(
    q0: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    rots: np.ndarray,
    trans: np.ndarray,
    axes: np.ndarray,
    tip_rot: np.ndarray,
    tip_trans: np.ndarray,
    target_pos: np.ndarray,
    target_rot: np.ndarray,
    use_rot: bool,
    w_rot: float,
    pos_tol: float,
    rot_tol: float,
    max_iters: int,
    c: float,
    noise: np.ndarray,
) -> tuple[np.ndarray, float, float, int, int]:
    """Eq. B.2 as written: ``q_{t+1} = clip(q_t - c grad e(q_t) + r_t)``, every iteration.

    A fixed scalar step ``c`` (rad^2/m^2), the random term ``r_t = noise[t]`` (already in
    [-eps, eps]) added at every iteration, every iterate clipped into the limits; no line
    search, no acceptance test. Stops when both errors are within tolerance or after
    ``max_iters`` iterations (``noise`` has at least that many rows) and returns the best
    iterate; the perturbation count is the number of iterations.
    """
    n = q0.shape[0]
    w2 = w_rot * w_rot
    q = np.minimum(np.maximum(q0, q_min), q_max)
    pos = np.empty(3)
    rot = np.empty((3, 3))
    jac = np.empty((6, n))
    err = np.empty(6)
    fk_jac_into(q, rots, trans, axes, tip_rot, tip_trans, pos, rot, jac, True)
    pos_err, rot_err = pose_error_into(pos, rot, target_pos, target_rot, use_rot, err)
    cost = _cost(err, w2)
    q_best = q.copy()
    best = (cost, pos_err, rot_err)
    it = 0
    while it < max_iters:
        if pos_err <= pos_tol and (not use_rot or rot_err <= rot_tol):
            q_best[:] = q  # converged: this iterate, even if a lower-cost one missed a tolerance
            best = (cost, pos_err, rot_err)
            break
        for i in range(n):  # grad e = -J^T W err, m^2/rad
            g = -(jac[0, i] * err[0] + jac[1, i] * err[1] + jac[2, i] * err[2])
            g -= w2 * (jac[3, i] * err[3] + jac[4, i] * err[4] + jac[5, i] * err[5])
            q[i] = min(max(q[i] - c * g + noise[it, i], q_min[i]), q_max[i])
        it += 1
        fk_jac_into(q, rots, trans, axes, tip_rot, tip_trans, pos, rot, jac, True)
        pos_err, rot_err = pose_error_into(pos, rot, target_pos, target_rot, use_rot, err)
        cost = _cost(err, w2)
        if cost < best[0]:
            q_best[:] = q
            best = (cost, pos_err, rot_err)
    return q_best, best[1], best[2], it, it
