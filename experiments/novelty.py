"""Unknown tasks ranked: novelty AUROC on held-out tasks beside the nearest DTW template.

Each task is left out of the training runs in turn; the test runs of the left-out task are the
positives, those of the learnt tasks the negatives. At 10 % and 30 % of every test run the
classifier's novelty (Eq. 7.2, :attr:`~telesdm.intent.tracker.Estimate.novelty`) and the
baseline's score (the open-end DTW distance of the prefix to the nearest training run,
:class:`~telesdm.experiments.baselines.NearestDTW`) rank them; the AUROC of each is the mean over
the left-out tasks (a fold has one model, so its scores are comparable within it only).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from telesdm.experiments.baselines import FRACTIONS, NearestDTW
from telesdm.experiments.benchmarks import Fit, track
from telesdm.experiments.public_sets import PUBLIC_SETS, load_public_set
from telesdm.experiments.suite import public_fit
from telesdm.intent.arm import Demo

__all__ = ["SHARES", "UNKNOWN_TEST", "auroc", "novelty_auroc", "unknown_benchmarks"]

SHARES = (0.1, 0.3)
"""Shares of a test run at which its novelty is read."""


def auroc(positive: Sequence[float], negative: Sequence[float]) -> float:
    """Area under the ROC curve of scores (higher = more novel): the probability that a
    positive scores above a negative, ties counting half (Mann-Whitney U / (n_p n_n)).

    >>> auroc([3.0, 2.0], [1.0, 2.0])
    0.875
    """
    p = np.asarray(positive, dtype=float)
    n = np.asarray(negative, dtype=float)
    if not len(p) or not len(n):
        return float("nan")
    above = (p[:, None] > n[None, :]).sum() + 0.5 * (p[:, None] == n[None, :]).sum()
    return float(above / (len(p) * len(n)))


def _at(n: int, share: float) -> int:
    return max(0, round(share * n) - 1)


def novelty_auroc(
    train: list[Demo], test: list[Demo], fit: Fit, shares: Sequence[float] = SHARES
) -> dict[str, float]:
    """Leave each task out of ``train`` in turn and rank ``test`` by novelty.

    Args:
        train: Training runs (each fold fits on those of the other tasks).
        test: Test runs, never trained on; a fold's positives are those of its left-out task.
        fit: Fits a classifier on a training fold.
        shares: Shares of each test run at which the scores are read.

    Returns:
        ``auroc_<p>`` (the classifier's novelty) and ``dtw_auroc_<p>`` (the nearest DTW
        template) for each share ``p`` in percent, the means over the left-out tasks, and
        ``n_folds`` (tasks left out; none with fewer than three tasks).
    """
    tasks = sorted({d.task for d in train} & {d.task for d in test})
    frac = [int(np.argmin(np.abs(FRACTIONS - s))) for s in shares]
    per: dict[str, list[float]] = {}
    folds = 0
    for t in tasks:
        learnt = [d for d in train if d.task != t]
        if len({d.task for d in learnt}) < 2:  # one task left: nothing to tell apart
            continue
        folds += 1
        clf = fit(learnt)
        dtw = NearestDTW().fit([d.x for d in learnt], [d.task for d in learnt])
        sdm: list[list[float]] = [[] for _ in shares]
        base: list[list[float]] = [[] for _ in shares]
        for d in test:
            nov = track(clf, d.x)["novelty"]
            dists = dtw.distance_curve(d.x)
            for k, (s, f) in enumerate(zip(shares, frac, strict=True)):
                sdm[k].append(float(nov[_at(len(nov), s)]))
                base[k].append(float(np.min(dists[f])))
        new = np.array([d.task == t for d in test])
        for k, s in enumerate(shares):
            key = f"{round(100 * s)}"
            for name, scores in ((f"auroc_{key}", sdm[k]), (f"dtw_auroc_{key}", base[k])):
                v = np.asarray(scores)
                per.setdefault(name, []).append(auroc(v[new], v[~new]))
    out = {k: float(np.nanmean(v)) for k, v in per.items()}
    out["n_folds"] = float(folds)
    return out


UNKNOWN_TEST = 40
"""A public set's test series used by the unknown-task study: every k-th, at most this many."""


def unknown_benchmarks(
    arm: tuple[list[Demo], list[Demo]] | None,
    arm_fit: Fit,
    seed: int,
    public: bool = True,
) -> dict[str, dict[str, float]]:
    """The unknown-task study on the arm and on the public sets of three or more classes.

    Args:
        arm: Training and test runs of the arm (experiment D's split), or ``None``.
        arm_fit: Fits the arm's classifier on a training fold.
        seed: Seed of the public sets' classifiers.
        public: Whether to study the public sets (those installed).

    Returns:
        Name (``arm``, ``public:<set>``) -> :func:`novelty_auroc`'s figures.
    """
    out: dict[str, dict[str, float]] = {}
    if arm is not None:
        out["arm"] = novelty_auroc(arm[0], arm[1], arm_fit)
    for name in PUBLIC_SETS if public else ():
        s = load_public_set(name)
        if s is None or len(set(s.y_train)) < 3:
            continue
        train = [Demo(x, y, "train", False) for x, y in zip(s.X_train, s.y_train, strict=True)]
        test = [Demo(x, y, "test", False) for x, y in zip(s.X_test, s.y_test, strict=True)]
        test = test[:: -(-len(test) // UNKNOWN_TEST)]
        out[f"public:{name}"] = novelty_auroc(train, test, public_fit(seed, (40,)))
    print("\n## Unknown tasks: novelty AUROC, each task left out in turn (mean over them)")
    print(f"{'set':<30} {'folds':>5}   {'10 %':>5} {'DTW':>5}   {'30 %':>5} {'DTW':>5}")
    for name, f in out.items():
        print(
            f"{name:<30} {int(f['n_folds']):>5}   {f['auroc_10']:5.3f} {f['dtw_auroc_10']:5.3f}"
            f"   {f['auroc_30']:5.3f} {f['dtw_auroc_30']:5.3f}"
        )
    return out
