"""Gradient-descent and damped-least-squares IK: convergence, joint limits, unreachable
targets against a dense sampled set, singular starts, tracking, determinism, bad input."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.errors import ConfigError
from telesdm.kinematics import (
    DampedLeastSquaresIK,
    GDConfig,
    GradientDescentIK,
    IKSolver,
    InvalidInputError,
    RobotModel,
    quat_to_matrix,
)
from telesdm.kinematics.rotations import rotation_angle

MODEL = RobotModel.pa10()
SOLVERS = [GradientDescentIK, DampedLeastSquaresIK]


def _dense_tip_positions(n: int = 200_000) -> np.ndarray:
    """Tip positions of many configurations drawn within the limits, (n, 3) m."""
    qs = MODEL.random_configurations(np.random.default_rng(12345), n)
    return MODEL.fk_batch(qs)[0]


DENSE = _dense_tip_positions()


def _targets(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return [MODEL.fk(q) for q in MODEL.random_configurations(np.random.default_rng(seed), n)]


@pytest.mark.parametrize("solver_cls", SOLVERS)
def test_cold_start_reaches_random_reachable_poses(solver_cls: type[IKSolver]) -> None:
    ik = solver_cls(MODEL, seed=0)
    targets = _targets(150, seed=7)
    ok = 0
    for pos, rot in targets:
        res = ik.solve(pos, rot)
        assert MODEL.within_limits(res.q)
        reached, reached_rot = MODEL.fk(res.q)
        # the reported errors are the true errors of the returned configuration
        assert res.pos_err_m == pytest.approx(np.linalg.norm(reached - pos), abs=1e-9)
        assert res.rot_err_rad == pytest.approx(rotation_angle(reached_rot, rot), abs=1e-6)
        ok += res.converged and res.pos_err_m <= 1e-3 and res.rot_err_rad <= np.deg2rad(1.0)
    assert ok >= 0.98 * len(targets)


def test_gd_cold_start_succeeds_on_all_of_a_sample() -> None:
    ik = GradientDescentIK(MODEL, seed=1)
    results = [ik.solve(pos, rot) for pos, rot in _targets(300, seed=11)]
    assert sum(r.converged for r in results) >= 299
    assert max(r.restarts for r in results) > 0  # some targets did need restarts


@pytest.mark.parametrize("solver_cls", SOLVERS)
def test_tracking_a_smooth_path_is_continuous(solver_cls: type[IKSolver]) -> None:
    ik = solver_cls(MODEL, seed=0)
    q_a = MODEL.q_home
    q_b = MODEL.q_home + np.array([0.6, -0.3, 0.4, 0.5, -0.4, 0.8])
    path = [MODEL.fk(q_a + s * (q_b - q_a)) for s in np.linspace(0.0, 1.0, 300)]
    q = q_a.copy()
    for pos, rot in path:
        res = ik.track(pos, rot, q_init=q)
        assert res.converged and res.restarts == 0
        assert np.max(np.abs(res.q - q)) < 0.05  # no jumps between ticks (steps ~2 mm)
        q = res.q
    assert ik.q_last is q


def test_tracking_through_the_elbow_singularity_stays_on_the_moving_branch() -> None:
    """E1 passes through 0 (arm stretched): the extrapolated start carries it through."""
    q_a = np.array([0.3, 0.4, 0.3, 0.5, 0.8, 0.2])
    q_b = q_a.copy()
    q_b[2] = -0.3
    path = [MODEL.fk(q_a + s * (q_b - q_a)) for s in np.linspace(0.0, 1.0, 61)]
    finals = {}
    for extrapolate in (True, False):
        ik = GradientDescentIK(MODEL, GDConfig(track_extrapolate=extrapolate), seed=0)
        q = q_a
        for pos, rot in path:
            res = ik.track(pos, rot, q_init=q)
            assert res.converged
            q = res.q
        finals[extrapolate] = q
    np.testing.assert_allclose(finals[True], q_b, atol=1e-3)  # followed the path's branch
    assert finals[False][2] > 0.0  # reflected onto the mirrored elbow


def test_track_defaults_to_the_last_solution_and_keeps_redundant_joints() -> None:
    ik = GradientDescentIK(MODEL, seed=0)
    pos, _ = MODEL.fk(MODEL.q_home)
    res = ik.track(pos + np.array([0.002, 0.0, 0.0]))  # position only: 3 redundant DoF
    assert res.converged
    # redundancy resolved towards the current configuration: a tiny joint motion
    assert np.linalg.norm(res.q - MODEL.q_home) < 0.02
    res2 = ik.track(pos + np.array([0.004, 0.0, 0.0]))
    assert np.linalg.norm(res2.q - res.q) < 0.02


def test_track_after_solve_starts_from_the_solution_without_extrapolating() -> None:
    ik = GradientDescentIK(MODEL, seed=0)
    pos, _ = MODEL.fk(MODEL.q_home)
    ik.track(pos + np.array([0.01, 0.0, 0.0]))
    ik.track(pos + np.array([0.02, 0.0, 0.0]))
    q_far = MODEL.q_home + np.array([1.0, -0.3, 0.5, 1.0, 0.5, -1.0])
    target, target_rot = MODEL.fk(q_far)
    solved = ik.solve(target, target_rot)
    assert solved.converged and ik.q_last is solved.q
    res = ik.track(target, target_rot)  # same target: nothing to do, no jump
    assert res.converged and res.iterations == 0
    np.testing.assert_array_equal(res.q, solved.q)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    st.tuples(*[st.floats(-2.2, 2.2) for _ in range(3)]),
    st.integers(0, 2**16),
)
def test_outputs_within_limits_and_unreachable_targets_end_closest(
    target: tuple[float, float, float], seed: int
) -> None:
    target_pos = np.array(target)
    res = GradientDescentIK(MODEL, seed=seed).solve(target_pos)
    assert MODEL.within_limits(res.q)
    best_sampled = float(np.min(np.linalg.norm(DENSE - target_pos, axis=1)))
    assert res.pos_err_m <= best_sampled + 1e-3
    reach = 0.45 + 0.48 + 0.07 + 0.10  # from the shoulder, m
    if np.linalg.norm(target_pos - [0.0, 0.0, 0.317]) > reach + 1e-3:  # certainly unreachable
        assert not res.converged


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    st.tuples(*[st.floats(-2.0, 2.0) for _ in range(3)]),
    st.tuples(*[st.floats(-1.0, 1.0) for _ in range(4)]).filter(
        lambda v: sum(x * x for x in v) > 1e-3
    ),
)
def test_pose_targets_anywhere_give_outputs_within_limits_with_true_errors(
    target: tuple[float, float, float], quat: tuple[float, float, float, float]
) -> None:
    rot = quat_to_matrix(np.array(quat))
    ik = GradientDescentIK(MODEL, GDConfig(n_restarts=3), seed=0)
    res = ik.solve(np.array(target), rot)
    assert MODEL.within_limits(res.q)
    reached, reached_rot = MODEL.fk(res.q)
    assert res.pos_err_m == pytest.approx(np.linalg.norm(reached - np.array(target)), abs=1e-9)
    assert res.rot_err_rad == pytest.approx(rotation_angle(reached_rot, rot), abs=1e-6)
    assert res.converged == (res.pos_err_m <= 1e-4 and res.rot_err_rad <= 1e-3)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.lists(st.floats(-10.0, 10.0), min_size=6, max_size=6), st.integers(0, 1000))
def test_any_start_even_outside_the_limits_gives_an_output_within_them(
    q_init: list[float], seed: int
) -> None:
    rng = np.random.default_rng(seed)
    pos, rot = MODEL.fk(MODEL.random_configurations(rng, 1)[0])
    for ik in (GradientDescentIK(MODEL, seed=seed), DampedLeastSquaresIK(MODEL, seed=seed)):
        assert MODEL.within_limits(ik.track(pos, rot, q_init=np.array(q_init)).q)
        assert MODEL.within_limits(ik.solve(pos, None, q_init=np.array(q_init)).q)


def test_far_away_target_gives_the_stretched_arm_towards_it() -> None:
    res = GradientDescentIK(MODEL, seed=0).solve(np.array([5.0, 0.0, 0.317]))
    assert not res.converged
    reach = 0.45 + 0.48 + 0.07 + 0.10  # from the shoulder
    assert res.pos_err_m == pytest.approx(5.0 - reach, abs=1e-3)


def test_singular_start_needs_the_perturbation() -> None:
    """From the straight-up pose a target below the tip along the arm has zero gradient."""
    target = np.array([0.0, 0.0, 1.0])
    with_r = GradientDescentIK(MODEL, GDConfig(n_restarts=0), seed=0).solve(
        target, q_init=np.zeros(6)
    )
    without_r = GradientDescentIK(MODEL, GDConfig(n_restarts=0, eps_rad=0.0), seed=0).solve(
        target, q_init=np.zeros(6)
    )
    assert with_r.converged and with_r.perturbations >= 1
    assert not without_r.converged and without_r.perturbations == 0
    assert without_r.pos_err_m == pytest.approx(0.417, abs=1e-6)  # stuck where it started


def test_plain_steepest_descent_also_converges_nearby() -> None:
    cfg = GDConfig(preconditioner="none", track_max_iters=3000, pos_tol_m=5e-4, rot_tol_rad=5e-3)
    ik = GradientDescentIK(MODEL, cfg, seed=0)
    pos, rot = MODEL.fk(MODEL.q_home + 0.05)
    res = ik.track(pos, rot, q_init=MODEL.q_home)
    assert res.converged
    assert res.iterations > 5  # much slower than the preconditioned step


@pytest.mark.parametrize("solver_cls", SOLVERS)
def test_same_seed_same_answers(solver_cls: type[IKSolver]) -> None:
    targets = [*_targets(20, seed=5), (np.array([3.0, 1.0, 0.0]), np.eye(3))]
    a, b = solver_cls(MODEL, seed=42), solver_cls(MODEL, seed=42)
    for pos, rot in targets:
        np.testing.assert_array_equal(a.solve(pos, rot).q, b.solve(pos, rot).q)
    a.reset()
    b.reset()
    np.testing.assert_array_equal(a.track(*targets[0]).q, b.track(*targets[0]).q)


@pytest.mark.parametrize("solver_cls", SOLVERS)
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"target_pos": np.array([np.nan, 0.0, 0.5])}, "target_pos"),
        ({"target_pos": np.array([np.inf, 0.0, 0.5])}, "target_pos"),
        ({"target_pos": np.zeros(4)}, "target_pos"),
        ({"target_pos": np.zeros(3), "target_rot": np.zeros((3, 3))}, "target_rot"),
        ({"target_pos": np.zeros(3), "target_rot": np.eye(4)}, "target_rot"),
        ({"target_pos": np.zeros(3), "q_init": np.zeros(7)}, "q_init"),
        ({"target_pos": np.zeros(3), "q_init": np.full(6, np.nan)}, "q_init"),
    ],
)
def test_bad_input_raises_a_clear_error(
    solver_cls: type[IKSolver], kwargs: dict[str, np.ndarray], name: str
) -> None:
    ik = solver_cls(MODEL)
    for call in (ik.solve, ik.track):
        with pytest.raises(InvalidInputError) as info:
            call(**kwargs)
        assert info.value.name == name
        assert isinstance(info.value, ValueError)


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError):
        GDConfig(max_iters=0)
    with pytest.raises(ConfigError):
        GDConfig(preconditioner="newton")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        GDConfig(eps_rad=-1.0)


def test_time_budget_stops_restarts() -> None:
    ik = GradientDescentIK(MODEL, GDConfig(n_restarts=10_000, max_time_ms=20.0), seed=0)
    t0 = time.perf_counter()
    res = ik.solve(np.array([4.0, 0.0, 0.0]))  # unreachable: would restart 10,000 times
    elapsed_s = time.perf_counter() - t0
    assert not res.converged
    assert 0 < res.restarts < 10_000
    assert elapsed_s < 2.0  # the budget plus at most one attempt (generous: shared machine)
