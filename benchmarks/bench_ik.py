"""IK benchmark: gradient descent (telesdm) against pin-pink and damped least squares.

Targets are reachable by construction (FK of random configurations within the joint limits;
no run starts from the singular all-zero pose):

(a) cold start — each target solved from the neutral pose ``q_home`` with random restarts;
(b) tracking — targets along smooth joint-space paths (tip steps of a few millimetres), each
    warm-started from the previous solution.

The default GD is the Levenberg-Marquardt form of Eq. B.2 (docs/kinematics.md); Eq. B.2 as
written (fixed step c, r_t at every iteration: ``GDConfig.eq_b2()``) runs on subsets as
``gd_literal_cold`` and ``gd_literal_tracking``.

Success: the returned configuration, checked by Pinocchio's FK, is within 1 mm and 1 degree of
the target. The baseline in the same run is pin-pink (one FrameTask + ConfigurationLimit,
QP solver daqp), iterated per target up to the same tolerances as telesdm's solvers.

Usage::

    python benchmarks/bench_ik.py            # 10,000 targets (about a minute, most of it pink)
    python benchmarks/bench_ik.py --n 1000   # quick

The last line is one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from telesdm.kinematics import (
    DampedLeastSquaresIK,
    GDConfig,
    GradientDescentIK,
    IKResult,
    RobotModel,
)
from telesdm.kinematics.rotations import rotation_angle

POS_OK_M = 1e-3
ROT_OK_RAD = np.deg2rad(1.0)


@dataclass
class Run:
    """Per-target outcomes of one solver on one scenario."""

    name: str
    ok: np.ndarray  # (n,) bool
    ms: np.ndarray  # (n,) wall time per call, ms
    iters: np.ndarray  # (n,) iterations (FK + Jacobian evaluations, or QP solves)
    in_limits: np.ndarray  # (n,) bool

    def row(self) -> str:
        return (
            f"{self.name:<30} {100 * self.ok.mean():8.2f} {np.median(self.ms):10.4f} "
            f"{np.percentile(self.ms, 99):10.4f} {np.mean(self.iters):8.2f} "
            f"{int(np.max(self.iters)):6d} {int((~self.in_limits).sum()):6d}"
        )


def cold_targets(model: RobotModel, n: int, rng: np.random.Generator) -> list[pin.SE3]:
    """FK of ``n`` random configurations within the limits."""
    return [pin.SE3(*reversed(model.fk(q))) for q in model.random_configurations(rng, n)]


def tracking_path(
    model: RobotModel, n: int, rng: np.random.Generator, step_m: float = 0.003
) -> tuple[np.ndarray, list[pin.SE3]]:
    """A smooth, curved path of ``n`` reachable targets.

    Each joint follows its own sinusoid ``q_j(t) = mid_j + 0.95 half_range_j sin(w_j t + phi_j)``
    (random frequencies and phases: a Lissajous curve through the whole joint box, through
    singularities, never straight), sampled so that each tip step is ``step_m`` or 1.5 degrees
    of rotation, whichever comes first.
    """
    mid, half = 0.5 * (model.q_max + model.q_min), 0.5 * (model.q_max - model.q_min)
    omega = rng.uniform(0.5, 1.5, model.n_joints)  # rad per unit of t
    phase = rng.uniform(0.0, 2 * np.pi, model.n_joints)
    qs: list[np.ndarray] = []
    t0, last_p, last_r = 0.0, None, None
    while len(qs) < n:
        t = t0 + np.linspace(0.0, 1.0, 4000, endpoint=False)
        fine = mid + 0.95 * half * np.sin(omega * t[:, None] + phase)  # (4000, n_joints)
        pos, rot = model.fk_batch(fine)
        for k in range(len(fine)):
            if last_p is not None:
                d = max(
                    np.linalg.norm(pos[k] - last_p) / step_m,
                    rotation_angle(rot[k], last_r) / np.deg2rad(1.5),
                )
                if d < 1.0:
                    continue
            qs.append(fine[k])
            last_p, last_r = pos[k], rot[k]
        t0 += 1.0
    qs_arr = np.array(qs[:n])
    return qs_arr, [pin.SE3(*reversed(model.fk(qk))) for qk in qs_arr]


def check(model: RobotModel, q: np.ndarray, target: pin.SE3) -> bool:
    pos, rot = model.fk(q)
    return bool(
        np.linalg.norm(pos - target.translation) <= POS_OK_M
        and rotation_angle(rot, target.rotation) <= ROT_OK_RAD
    )


def run_ours(
    name: str,
    model: RobotModel,
    call: Callable[[np.ndarray, np.ndarray, np.ndarray | None], IKResult],
    targets: list[pin.SE3],
    q_start: np.ndarray | None,
) -> Run:
    """Time ``call(pos, rot, q_init)`` per target; ``q_start`` given: warm start chain."""
    n = len(targets)
    ok, ms, iters, lim = np.zeros(n, bool), np.zeros(n), np.zeros(n), np.zeros(n, bool)
    q = q_start
    for k, target in enumerate(targets):
        pos, rot = np.array(target.translation), np.array(target.rotation)
        t0 = time.perf_counter()
        res = call(pos, rot, q)
        ms[k] = 1e3 * (time.perf_counter() - t0)
        if q_start is not None:
            q = res.q
        ok[k] = check(model, res.q, target)
        iters[k] = res.iterations
        lim[k] = model.within_limits(res.q)
    return Run(name, ok, ms, iters, lim)


def run_pink(
    name: str,
    model: RobotModel,
    targets: list[pin.SE3],
    q_start: np.ndarray,
    warm: bool,
    max_iters: int,
    extrapolate: bool = False,
    pos_tol_m: float = 1e-4,
    rot_tol_rad: float = 1e-3,
) -> Run:
    """pink: one FrameTask + ConfigurationLimit, QP steps until the tolerances or the budget."""
    import pink
    from pink.exceptions import PinkError
    from pink.limits import ConfigurationLimit
    from pink.tasks import FrameTask

    pm = model.pin_model
    task = FrameTask(model.tip_frame, position_cost=1.0, orientation_cost=1.0)
    limits = [ConfigurationLimit(pm)]
    conf = pink.Configuration(pm, pm.createData(), q_start.copy())
    errors = 0
    q_prev = q_start.copy()
    n = len(targets)
    ok, ms, iters, lim = np.zeros(n, bool), np.zeros(n), np.zeros(n), np.zeros(n, bool)
    for k, target in enumerate(targets):
        t0 = time.perf_counter()
        if not warm:
            conf.update(q_start.copy())
        elif extrapolate and k > 0:  # the predictor telesdm's track() uses
            q_now = np.array(conf.q)
            conf.update(model.clip(2.0 * q_now - q_prev))
            q_prev = q_now
        task.set_target(target)
        it = 0
        while it < max_iters:
            pose = conf.get_transform_frame_to_world(model.tip_frame)
            if (
                np.linalg.norm(pose.translation - target.translation) <= pos_tol_m
                and rotation_angle(pose.rotation, target.rotation) <= rot_tol_rad
            ):
                break
            try:
                velocity = pink.solve_ik(conf, [task], 1.0, solver="daqp", limits=limits)
            except PinkError:  # e.g. NoSolutionFound: an infeasible QP at a joint limit
                errors += 1
                break
            conf.integrate_inplace(velocity, 1.0)
            it += 1
        ms[k] = 1e3 * (time.perf_counter() - t0)
        q = np.array(conf.q)
        ok[k] = check(model, q, target)
        iters[k] = it
        lim[k] = model.within_limits(q, atol=1e-9)
    if errors:
        print(f"({name}: pink raised on {errors} targets; counted as failures)")
    return Run(name, ok, ms, iters, lim)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=10_000, help="number of targets per scenario")
    parser.add_argument("--n-pink-cold", type=int, default=1000, help="cold targets for pink")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-pink", action="store_true", help="skip the pink baseline")
    parser.add_argument(
        "--n-literal", type=int, default=200, help="cold targets for the literal Eq. B.2"
    )
    args = parser.parse_args()

    model = RobotModel.pa10()
    rng = np.random.default_rng(args.seed)
    cold = cold_targets(model, args.n, rng)
    q_path, track = tracking_path(model, args.n, rng)
    steps = np.linalg.norm(np.diff([t.translation for t in track], axis=0), axis=1)

    gd = GradientDescentIK(model, seed=args.seed)
    dls = DampedLeastSquaresIK(model, seed=args.seed)
    for solver in (gd, dls):  # compile / warm up outside the timings
        solver.solve(cold[0].translation, cold[0].rotation)
    gd_plain_start = GradientDescentIK(model, GDConfig(track_extrapolate=False), seed=args.seed)
    plain = GradientDescentIK(
        model, GDConfig(preconditioner="none", track_max_iters=2000), seed=args.seed
    )
    plain.track(track[1].translation, track[1].rotation, q_path[0])
    literal = GradientDescentIK(model, GDConfig.eq_b2(), seed=args.seed)
    literal.track(track[1].translation, track[1].rotation, q_path[0])

    runs: dict[str, Run] = {}
    runs["gd_cold"] = run_ours("GD cold (<=30 restarts)", model, gd.solve, cold, None)
    runs["dls_cold"] = run_ours("DLS cold (<=30 restarts)", model, dls.solve, cold, None)
    runs["gd_tracking"] = run_ours("GD tracking", model, gd.track, track, q_path[0])
    runs["dls_tracking"] = run_ours("DLS tracking", model, dls.track, track, q_path[0])
    runs["gd_tracking_noextrap"] = run_ours(
        "GD tracking, no extrapolation", model, gd_plain_start.track, track, q_path[0]
    )
    n_plain = min(args.n, 1000)
    runs["plain_tracking"] = run_ours(
        f"steepest descent tracking ({n_plain})", model, plain.track, track[:n_plain], q_path[0]
    )
    n_lit = min(args.n, args.n_literal)
    runs["gd_literal_cold"] = run_ours(
        f"Eq. B.2 literal cold ({n_lit})", model, literal.solve, cold[:n_lit], None
    )
    runs["gd_literal_tracking"] = run_ours(
        f"Eq. B.2 literal tracking ({n_plain})",
        model,
        literal.track,
        track[:n_plain],
        q_path[0],
    )
    if not args.no_pink:
        runs["pink_tracking"] = run_pink(
            "pink tracking", model, track, q_path[0], warm=True, max_iters=20
        )
        runs["pink_tracking_extrap"] = run_pink(
            "pink tracking, extrapolated", model, track, q_path[0], True, 20, extrapolate=True
        )
        n_pc = min(args.n, args.n_pink_cold)
        runs["pink_cold"] = run_pink(
            f"pink cold, no restarts ({n_pc})", model, cold[:n_pc], model.q_home, False, 100
        )

    print(
        f"PA10-6C, {args.n} targets, seed {args.seed}; tracking steps: median "
        f"{1e3 * np.median(steps):.2f} mm, max {1e3 * np.max(steps):.2f} mm"
    )
    print(
        f"success = within {1e3 * POS_OK_M:.0f} mm and {np.rad2deg(ROT_OK_RAD):.0f} deg (Pinocchio FK)"
    )
    print(
        f"{'solver':<30} {'success%':>8} {'median ms':>10} {'p99 ms':>10} {'iters':>8} {'max':>6} {'limit!':>6}"
    )
    for run in runs.values():
        print(run.row())

    figures: dict[str, object] = {"n_targets": args.n, "seed": args.seed}
    for key, run in runs.items():
        figures[f"{key}_success"] = round(float(run.ok.mean()), 5)
        figures[f"{key}_median_ms"] = round(float(np.median(run.ms)), 5)
        figures[f"{key}_p99_ms"] = round(float(np.percentile(run.ms, 99)), 5)
    if "pink_tracking" in runs:
        figures["gd_vs_pink_tracking_time_ratio"] = round(
            float(np.median(runs["gd_tracking"].ms) / np.median(runs["pink_tracking"].ms)), 4
        )
    figures["machine"] = platform.processor() or platform.machine()
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
