"""The completion path: velocity-limited, smooth, ending at the learnt end."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.memory.intent_assist import plan_path


@settings(deadline=None, max_examples=30)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 12), dt=st.sampled_from([0.01, 0.02]))
def test_plan_path_respects_the_speed_limits(seed: int, n: int, dt: float) -> None:
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-1, 1, 6)
    keys = q0 + np.cumsum(rng.normal(scale=0.2, size=(n, 6)), axis=0)
    v_max = rng.uniform(0.2, 1.0, 6)
    path = plan_path(q0, keys, v_max, dt)
    np.testing.assert_allclose(path[-1], keys[-1])
    steps = np.diff(np.vstack([q0[None], path]), axis=0) / dt  # rad/s
    assert np.all(np.abs(steps) <= v_max * (1 + 1e-6) + 1e-9)
    speed = np.max(np.abs(steps) / v_max, axis=1)
    assert speed[0] < 0.5 and speed[-1] < 0.5  # ramps up and down: no jump at either end
