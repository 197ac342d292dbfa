"""One task's memory: Algorithm 1's completion, and the remembered rest where it falls short."""

from __future__ import annotations

import numpy as np

from telesdm.intent.task_memory import TaskMemory


def _line(start: np.ndarray, end: np.ndarray, n: int) -> np.ndarray:
    return start + np.linspace(0.0, 1.0, n)[:, None] * (end - start)


def _memory() -> tuple[TaskMemory, np.ndarray, np.ndarray]:
    mem = TaskMemory(3, seed=0)
    a = _line(np.zeros(3), np.array([1.0, 0.0, 0.0]), 20)
    b = _line(np.zeros(3), np.array([0.0, 1.0, 1.0]), 20)
    mem.learn(a)
    mem.learn(b)
    return mem, a, b


def test_a_completion_from_a_learnt_state_iterates_the_memory_to_its_end() -> None:
    mem, a, _ = _memory()
    out = mem.complete(a[:6], max_steps=60)
    np.testing.assert_allclose(out[-1], a[-1], atol=1e-6)
    assert len(out) >= len(a) - 7  # step by step along the sequence, not a jump to its end


def test_a_completion_that_reaches_no_end_takes_the_closest_remembered_rest() -> None:
    """With too few steps to reach an end, the rest of the learnt sequence that passes
    closest to the current state is the completion: it ends where that sequence ended."""
    mem, _, b = _memory()
    here = b[5] + np.array([0.0, 0.01, -0.01])  # near b's sixth keyframe, on no sequence
    out = mem.complete(here[None, :], max_steps=1)
    np.testing.assert_allclose(out, b[6:])
    np.testing.assert_allclose(mem.remembered_rest(b[-1]), b[-1:])
