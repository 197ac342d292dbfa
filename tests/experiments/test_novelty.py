"""The unknown-task study: AUROC, and novelty ranked against the nearest DTW template."""

from __future__ import annotations

import numpy as np
import pytest

from telesdm.experiments.novelty import auroc, novelty_auroc
from telesdm.experiments.synthetic import make_tasks
from telesdm.intent.arm import Demo
from telesdm.intent.classifier import MultiSDMClassifier


def test_auroc_counts_pairs_and_ties() -> None:
    assert auroc([2.0, 3.0], [0.0, 1.0]) == 1.0
    assert auroc([0.0], [1.0]) == 0.0
    assert auroc([1.0, 1.0], [1.0]) == 0.5
    rng = np.random.default_rng(0)
    assert abs(auroc(rng.normal(size=400), rng.normal(size=400)) - 0.5) < 0.05
    assert np.isnan(auroc([], [1.0]))


def _demos(n: int, seed: int, op: str) -> list[Demo]:
    X, y = make_tasks(n_per_task=n, n_tasks=4, seed=seed)
    return [Demo(x, str(t), op, True) for x, t in zip(X, y, strict=True)]


def test_novelty_auroc_ranks_left_out_tasks_above_chance() -> None:
    pytest.importorskip("dtaidistance")
    train, test = _demos(4, 0, "A"), _demos(2, 1, "B")

    def fit(runs: list[Demo]) -> MultiSDMClassifier:
        return MultiSDMClassifier(seed=0, cv_folds=2).fit(
            [d.x for d in runs], [d.task for d in runs]
        )

    out = novelty_auroc(train, test, fit, shares=(0.1, 0.8))
    assert out["n_folds"] == 4.0
    assert set(out) == {"n_folds", "auroc_10", "dtw_auroc_10", "auroc_80", "dtw_auroc_80"}
    # at 80 % the tasks have parted: a left-out task's runs are farther from every memory
    assert out["auroc_80"] > 0.8
    assert out["dtw_auroc_80"] > 0.8
