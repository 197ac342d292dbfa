"""Small seeded data sets for the tests of the data set format and of what reads it."""

from __future__ import annotations

import numpy as np

from telesdm.protocol.dataset import Trajectory

__all__ = ["trajectory"]


def trajectory(
    n: int, task: str, skill: str = "skilled", seed: int = 0, operator: str = "A"
) -> Trajectory:
    """A seeded random trajectory of ``n`` samples that touches its object at the end."""
    rng = np.random.default_rng(seed)
    touched = np.array([""] * (n - 1) + ["top_object"])
    return Trajectory(
        t=np.arange(n) / 10.0,
        q=rng.normal(size=(n, 6)),
        dq=rng.normal(size=(n, 6)),
        q_cmd=rng.normal(size=(n, 6)),
        tool_pos=rng.normal(size=(n, 3)),
        tool_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        stylus_pos=rng.normal(size=(n, 3)),
        stylus_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        force=rng.normal(size=(n, 3)),
        touched=touched,
        side=np.where(touched != "", "front", ""),
        task=task,
        operator=operator,
        skill=skill,
        success=True,
        rate_hz=10.0,
        run=seed,
        strategy="direct",
    )
