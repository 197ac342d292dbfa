"""Warming the IK up builds its kernels and leaves no trace in what it solves next."""

from __future__ import annotations

import numpy as np

from telesdm.kinematics import DampedLeastSquaresIK, GradientDescentIK, RobotModel


def test_warm_up_leaves_the_solver_as_new() -> None:
    model = RobotModel.pa10()
    q = model.q_home + np.array([0.2, -0.1, 0.15, 0.3, -0.2, 0.1])
    pos, rot = model.fk(q)
    for cls in (GradientDescentIK, DampedLeastSquaresIK):
        fresh, warmed = cls(model, seed=3), cls(model, seed=3)
        warmed.warm_up()
        np.testing.assert_array_equal(warmed.q_last, model.q_home)
        a, b = fresh.track(pos, rot), warmed.track(pos, rot)
        np.testing.assert_array_equal(a.q, b.q)
        assert a.iterations == b.iterations
