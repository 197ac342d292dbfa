"""Sequence memories: x_t -> x_{t+1}, k folds, complete() and the thesis' prediction errors."""

from __future__ import annotations

import numpy as np
import pytest

from telesdm.errors import NotFittedError
from telesdm.memory import Encoder, Field, MemoryInputError, SequenceMemory
from telesdm.memory.sequence import locate


def smooth_path(n: int = 150, d: int = 6, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)[:, None]
    freq, phase = rng.uniform(0.5, 2.0, d), rng.uniform(0, np.pi, d)
    return 0.8 * np.sin(2 * np.pi * freq * t + phase)


def figure_eight(loops: int = 2, per_loop: int = 120) -> np.ndarray:
    """A joint-space figure eight that crosses itself (same state, other direction)."""
    u = np.array([1.0, 0, 0, 0.5, 0, 0.3])
    v = np.array([0, 1.0, -0.5, 0, 0.4, 0])
    s = np.linspace(0, 2 * np.pi * loops, per_loop * loops, endpoint=False)[:, None]
    home = np.array([0, 0.5, 1.2, 0, 0.8, 0])
    return (
        home + 0.5 * np.sin(s) * u / np.linalg.norm(u) + 0.3 * np.sin(2 * s) * v / np.linalg.norm(v)
    )


def test_learn_predict_and_complete_a_trajectory() -> None:
    traj = smooth_path()
    mem = SequenceMemory(6, seed=0)
    with pytest.raises(NotFittedError):
        mem.predict(traj[:1])
    mem.learn(traj)
    for t in (0, 40, 99):
        np.testing.assert_array_equal(mem.predict(traj[: t + 1]), traj[t + 1])
    np.testing.assert_array_equal(mem.predict_many(traj[:3], 4), traj[3:7])
    assert mem.nearest_distance(traj[10]) == 0.0
    assert mem.nearest_distance(traj[10] + 0.1) > 0.0
    done = mem.complete(traj[:1], max_steps=500)
    assert done.stopped == "end" and done.first_error is None
    np.testing.assert_array_equal(done.states, traj[1:])
    ref = mem.complete(traj[:1], max_steps=500, reference=traj)
    assert ref.stopped == "end" and ref.first_error is None and len(ref.states) == len(traj) - 1


def test_k_folded_memory_stores_x_t_minus_j_to_x_t_plus_1() -> None:
    traj = smooth_path(60)
    mem = SequenceMemory(6, folds=3, seed=0)
    mem.learn(traj)
    # each fold alone, addressed by x_{t-j}, points to x_{t+1}
    for j in range(3):
        idx, _ = mem.sdm.activate(traj[20 - j])
        np.testing.assert_allclose(mem.sdm.stores[j].read(idx), traj[21])  # type: ignore[arg-type]
    np.testing.assert_allclose(mem.predict(traj[18:21]), traj[21])


def test_cross_sequence_one_fold_fails_three_and_five_do_not() -> None:
    """Sect. 5.2.3: at the crossing a first-order memory cannot tell the branches apart."""
    traj = figure_eight()
    results = {}
    for folds in (1, 3, 5):
        mem = SequenceMemory(6, folds=folds, k_active=3, seed=0)
        mem.learn(traj)
        run = mem.complete(traj[:folds], 2 * len(traj), reference=traj, start_index=folds - 1)
        results[folds] = run
    assert results[1].stopped != "end" or len(results[1].errors) > 20
    for folds in (3, 5):
        assert results[folds].stopped == "end"
        assert len(results[folds].errors) < len(results[1].errors) / 10


def test_prediction_errors_without_a_reference() -> None:
    traj = np.linspace(0, 1, 20)[:, None] * np.ones((1, 2))
    mem = SequenceMemory(2, seed=0)
    mem.learn(traj)
    mem.learn(traj[::-1][:10])  # the same states backwards: a step back at the crossing
    run = mem.complete(traj[:6], max_steps=50)
    assert run.first_error is not None


def test_binary_sum_code_sequence() -> None:
    traj = np.round(smooth_path(80, d=3) * 10) / 10  # on the quantisation grid
    enc = Encoder([Field(f"j{i}", -1, 1, levels=21) for i in range(3)], code="sum")
    for storage in ("bit", "counter"):
        mem = SequenceMemory(3, mode="binary", encoder=enc, storage=storage, k_active=1, seed=0)  # type: ignore[arg-type]
        mem.learn(traj)
        np.testing.assert_allclose(mem.predict(traj[:5]), traj[5], atol=1e-12)
        assert mem.nearest_distance(traj[7]) == 0.0
    with pytest.raises(MemoryInputError, match="j1"):
        mem.learn(np.full((3, 3), 0.5) + np.array([0.0, 1.0, 0.0]))
    with pytest.raises(MemoryInputError, match="encoder"):
        SequenceMemory(3, mode="binary")


def test_partial_cue_compares_only_some_features() -> None:
    traj = smooth_path(50, d=4)
    mem = SequenceMemory(4, seed=0)
    mem.learn(traj)
    cue = traj[30].copy()
    cue[2:] = 5.0  # garbage in the masked features
    np.testing.assert_array_equal(mem.predict(cue, weights=[1, 1, 0, 0]), traj[31])
    assert mem.nearest_distance(cue, weights=[1, 1, 0, 0]) == 0.0


def test_damage_sdm_versus_ram() -> None:
    """Sect. 5.2.2: a distributed SDM survives erased locations; a RAM stops at the first."""
    traj = smooth_path(100)
    sdm = SequenceMemory(6, k_active=3, seed=0)  # each successor stored in three locations
    ram = SequenceMemory(6, radius=0.0, fallback="none", seed=0)
    for mem in (sdm, ram):
        mem.learn(traj)
        assert mem.damage(0.2, seed=1) == 20
    runs = [m.complete(traj[:1], 200, reference=traj, start_index=0) for m in (sdm, ram)]
    reach = [len(r.states) if r.first_error is None else r.first_error for r in runs]
    assert reach[0] > reach[1]


def test_inputs_are_checked() -> None:
    mem = SequenceMemory(3)
    with pytest.raises(MemoryInputError, match="traj"):
        mem.learn(np.zeros((4, 2)))
    with pytest.raises(MemoryInputError, match=r"traj\[1, 2\]"):
        mem.learn(np.array([[0.0, 0, 0], [0, 0, np.nan]]))
    with pytest.raises(MemoryInputError, match="folds"):
        SequenceMemory(3, folds=0)


def test_locate_tracks_repeated_loops() -> None:
    ref = figure_eight(loops=2)
    assert locate(ref, ref[130], around=128, window=5) == 130
    assert locate(ref, ref[10]) == 10


def test_the_thesis_cap_of_10000_locations_holds() -> None:
    """Sect. 5.3.5: N' is capped at 10 000; beyond it the memory forgets, it does not grow."""
    rng = np.random.default_rng(0)
    states = np.cumsum(rng.normal(0, 1.0, (10_300, 3)), axis=0)  # all distinct
    mem = SequenceMemory(3, seed=0)
    assert mem.sdm.allocation is not None and mem.sdm.allocation.max_locations == 10_000
    mem.learn(states)
    assert mem.n_locations == 10_000
    assert np.all(np.isfinite(mem.predict(states[-2])))
