"""The completion path: velocity- and acceleration-limited, smooth, ending at the learnt end."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.intent.assist.plan import plan_path


def _velocities_and_accelerations(
    q0: np.ndarray, path: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step velocities from rest at ``q0`` to rest at the path's end, and their changes."""
    full = np.vstack([q0[None], path, path[-1:]])  # the last target is held afterwards
    vel = np.diff(full, axis=0) / dt
    acc = np.diff(np.vstack([np.zeros((1, full.shape[1])), vel]), axis=0) / dt
    return vel, acc


@settings(deadline=None, max_examples=40)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 12),
    dt=st.sampled_from([0.01, 0.02]),
    a_max=st.floats(0.5, 20.0),
)
def test_plan_path_respects_the_speed_and_acceleration_limits(
    seed: int, n: int, dt: float, a_max: float
) -> None:
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-1, 1, 6)
    keys = q0 + np.cumsum(rng.normal(scale=0.2, size=(n, 6)), axis=0)
    v_max = rng.uniform(0.2, 1.0, 6)
    path = plan_path(q0, keys, v_max, dt, a_max)
    assert np.array_equal(path[-1], keys[-1])  # exactly at the learnt end
    vel, acc = _velocities_and_accelerations(q0, path, dt)
    assert np.all(np.abs(vel) <= v_max * (1 + 1e-9) + 1e-9)
    assert np.all(np.abs(acc) <= a_max * (1 + 1e-9) + 1e-9)  # at the corners, start and stop
    # Never slower than stopping at every keyframe with half the acceleration (and a ramp).
    seg_s = np.max(np.abs(np.diff(np.vstack([q0, keys]), axis=0)) / v_max, axis=1)
    ramp_s = 2 * float(np.max(v_max)) / a_max
    assert len(path) * dt <= float(np.sum(seg_s[seg_s > 0] + ramp_s)) + ramp_s + 2 * dt


def test_straight_keyframes_are_followed_without_slowing_down() -> None:
    q0, goal = np.zeros(6), np.linspace(0.2, 0.7, 6)
    on_the_way = q0 + np.linspace(0, 1, 9)[1:, None] * goal  # 8 keyframes on one line
    v_max = np.full(6, 0.5)
    straight = plan_path(q0, goal[None], v_max, 0.01, a_max=2.0)
    assert abs(len(plan_path(q0, on_the_way, v_max, 0.01, a_max=2.0)) - len(straight)) <= 2


def test_a_sharp_reversal_is_slowed_down_not_jumped() -> None:
    q0 = np.zeros(2)
    keys = np.array([[0.5, 0.0], [0.0, 0.0]])  # there and straight back
    path = plan_path(q0, keys, 1.0, 0.01, a_max=2.0)
    _, acc = _velocities_and_accelerations(q0, path, 0.01)
    assert np.max(np.abs(acc)) <= 2.0 + 1e-9
    assert np.max(path[:, 0]) > 0.49  # slows down to turn: goes (almost) all the way out
    assert np.array_equal(path[-1], keys[-1])


def test_plan_path_without_motion_and_bad_limits() -> None:
    q0 = np.ones(6)
    assert np.array_equal(plan_path(q0, q0[None], 0.5, 0.01), q0[None])
    with pytest.raises(ValueError, match="a_max"):
        plan_path(q0, q0[None] + 0.1, 0.5, 0.01, a_max=0.0)
