"""Eq. B.2 as written (``GDConfig.eq_b2()``): fixed step c, the random term r_t every iteration."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from telesdm.errors import ConfigError
from telesdm.kinematics import GDConfig, GradientDescentIK, RobotModel

MODEL = RobotModel.pa10()
W = np.diag([1.0, 1.0, 1.0, 0.01, 0.01, 0.01])  # rot_weight 0.1 m/rad, squared


def _gradient(q: np.ndarray, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """grad e = -J^T W err with err = [p* - p; log(R* R^T)], computed with Pinocchio."""
    p, r = MODEL.fk(q)
    err = np.concatenate([pos - p, pin.log3(rot @ r.T)])
    return -MODEL.jacobian(q).T @ W @ err


def test_literal_eq_b2_converges_on_an_easy_target() -> None:
    ik = GradientDescentIK(MODEL, GDConfig.eq_b2(n_restarts=0), seed=0)
    res = ik.solve(*MODEL.fk(MODEL.q_home + 0.05))
    assert res.converged
    assert res.perturbations == res.iterations  # r_t at every iteration
    lm = GradientDescentIK(MODEL, seed=0).solve(*MODEL.fk(MODEL.q_home + 0.05))
    assert lm.converged and res.iterations > 20 * lm.iterations  # a fixed step is slow


def test_one_literal_iteration_is_q_minus_c_grad_plus_r() -> None:
    q0 = MODEL.q_home.copy()
    pos, rot = MODEL.fk(MODEL.q_home + 0.1)
    step = q0 - 0.05 * _gradient(q0, pos, rot)
    exact = GDConfig.eq_b2(literal_c=0.05, literal_eps_rad=0.0, track_max_iters=1)
    res = GradientDescentIK(MODEL, exact, seed=0).track(pos, rot, q_init=q0)
    np.testing.assert_allclose(res.q, step, atol=1e-12)
    noisy = GDConfig.eq_b2(literal_c=0.05, literal_eps_rad=1e-3, track_max_iters=1)
    a = GradientDescentIK(MODEL, noisy, seed=3).track(pos, rot, q_init=q0)
    b = GradientDescentIK(MODEL, noisy, seed=3).track(pos, rot, q_init=q0)
    np.testing.assert_array_equal(a.q, b.q)  # r_t from the solver's seeded generator
    assert 0 < np.max(np.abs(a.q - step)) <= 1e-3 + 1e-12  # r_t in [-eps, eps]


def test_literal_settings_are_validated() -> None:
    with pytest.raises(ConfigError, match="literal_c"):
        GDConfig.eq_b2(literal_c=0.0)
    with pytest.raises(ConfigError, match="literal_eps_rad"):
        GDConfig.eq_b2(literal_eps_rad=-1.0)
