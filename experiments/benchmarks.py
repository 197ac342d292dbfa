"""Scoring one benchmark: the multi-SDM, its ablations and 1-NN DTW / Euclid on the same folds.

A :class:`Benchmark` is a name, folds of training and test demonstrations, and how to fit the
classifier on a training fold. :func:`evaluate` fits once per fold, tracks every test run
sample by sample and scores, beside it, Θ alone (the thesis' argmin of Eq. 7.1), the nearest
hard location alone, 1-NN DTW (open end) and 1-NN Euclid on the same prefixes; :func:`summary`
gives the figures of the JSON line (``acc_10``, ``dtw_acc_10``, ``hm``, ``brier_10``, ...).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from telesdm.experiments.baselines import (
    FRACTIONS,
    NearestDTW,
    NearestEuclid,
    NearestPrefix,
    commit_stats,
)
from telesdm.experiments.baselines import harmonic_mean as hm_of
from telesdm.experiments.scoring import PREFIXES
from telesdm.intent.arm import Demo
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.tracker import Trace

__all__ = [
    "Benchmark",
    "Run",
    "as_trace",
    "evaluate",
    "score_baseline",
    "score_run",
    "summary",
    "track",
]

Fit = Callable[[list[Demo]], MultiSDMClassifier]
_FRAC_IDX = [int(np.argmin(np.abs(FRACTIONS - p))) for p in PREFIXES]
_CURVE_POINTS = 50  # progress resolution of the belief curves kept for the plots


@dataclass
class Benchmark:
    """One benchmark.

    Attributes:
        name: Its name in the tables and the JSON line.
        folds: ``(train, test)`` pairs of demonstrations; test runs are never trained on.
        fit: Fits a classifier on a training fold (any choice it makes sees that fold only).
        description: One line for the tables.
    """

    name: str
    folds: list[tuple[list[Demo], list[Demo]]]
    fit: Fit
    description: str = ""


@dataclass
class Run:
    """What one test run gave, for every method (shares of :data:`PREFIXES` per method).

    Attributes:
        task, operator: The run's true task and who performed it.
        acc: Method -> correct at each share: ``sdm`` (calibrated rule), ``theta`` (Θ alone),
            ``nearest`` (nearest location alone), ``dtw``, ``euclid``.
        commit: Method (``sdm``, ``dtw``, ``euclid``) -> (right at the commit, earliness,
            decided at all).
        brier_10: Method (``sdm``, ``dtw``) -> Brier score of the probabilities at 10 %.
        time_to_correct: Share after which the calibrated label stays right (1 if never).
        belief, proba: The true task's belief (Eq. 8.5) and probability over progress,
            arrays of shape (50,).
    """

    task: str
    operator: str
    acc: dict[str, tuple[bool, ...]] = field(default_factory=dict)
    commit: dict[str, tuple[bool, float, bool]] = field(default_factory=dict)
    brier_10: dict[str, float] = field(default_factory=dict)
    time_to_correct: float = 1.0
    belief: np.ndarray = field(default_factory=lambda: np.zeros(_CURVE_POINTS))
    proba: np.ndarray = field(default_factory=lambda: np.zeros(_CURVE_POINTS))


def track(clf: MultiSDMClassifier, x: np.ndarray) -> dict[str, np.ndarray]:
    """Track one trajectory (n_steps, n_features) sample by sample.

    Returns:
        ``proba``, ``belief``, ``errors`` (Eq. 7.1's Θ over its weight), ``nearest`` of shape
        (n_steps, n_classes) and ``decided``, ``unknown``, ``novelty`` of shape (n_steps,).
    """
    tracker = clf.tracker()
    ests = [tracker.update(row) for row in np.asarray(x, dtype=float)]
    keys = ("proba", "belief", "errors", "nearest", "decided", "unknown", "novelty")
    return {k: np.array([getattr(e, k) for e in ests]) for k in keys}


def as_trace(tr: dict[str, np.ndarray]) -> Trace:
    """The :class:`~telesdm.intent.tracker.Trace` of a :func:`track` result."""
    return Trace(
        proba=tr["proba"],
        decided=tr["decided"],
        unknown=tr["unknown"],
        novelty=tr["novelty"],
        errors=tr["errors"],
    )


def _at(labels: np.ndarray, truth: int) -> tuple[bool, ...]:
    n = len(labels)
    return tuple(bool(labels[max(0, round(f * n) - 1)] == truth) for f in PREFIXES)


def _brier(p: np.ndarray, truth: int) -> float:
    onehot = np.zeros(len(p))
    if truth >= 0:
        onehot[truth] = 1.0
    return float(np.sum((p - onehot) ** 2))


def _curve(v: np.ndarray) -> np.ndarray:
    grid = np.linspace(0.0, len(v) - 1.0, _CURVE_POINTS)
    return np.interp(grid, np.arange(len(v)), v)


def _theta_labels(clf: MultiSDMClassifier, x: np.ndarray, tr: dict[str, np.ndarray]) -> np.ndarray:
    """Θ alone: the classifier's own ``decision="theta"`` when it has one, else the argmin of
    the tracker's Eq. 7.1 errors (ties, before any interval was compared, go to the first)."""
    if "decision" not in clf.get_params():
        return np.argmin(tr["errors"], axis=1)
    old = clf.get_params()["decision"]
    clf.set_params(decision="theta")
    try:
        return np.argmax(track(clf, x)["proba"], axis=1)
    finally:
        clf.set_params(decision=old)


def score_run(clf: MultiSDMClassifier, d: Demo, tr: dict[str, np.ndarray] | None = None) -> Run:
    """Score the calibrated rule, Θ alone and nearest alone on the test run ``d`` (tracked
    here unless its :func:`track` result ``tr`` is given)."""
    classes = list(clf.classes_)
    truth = classes.index(d.task) if d.task in classes else -1
    tr = track(clf, d.x) if tr is None else tr
    labels = np.argmax(tr["proba"], axis=1)
    n = len(labels)
    right = labels == truth
    wrong = np.flatnonzero(~right)
    first_ok = 0 if len(wrong) == 0 else int(wrong[-1]) + 1
    ttc = (first_ok + 1) / n if right[-1] else 1.0  # share seen when it is right for good
    dec = np.flatnonzero(tr["decided"])
    j = int(dec[0]) if len(dec) else n - 1
    k10 = max(0, round(0.1 * n) - 1)
    run = Run(task=d.task, operator=d.operator, time_to_correct=float(ttc))
    run.acc["sdm"] = _at(labels, truth)
    run.acc["theta"] = _at(_theta_labels(clf, d.x, tr), truth)
    run.acc["nearest"] = _at(np.argmin(tr["nearest"], axis=1), truth)
    run.commit["sdm"] = (bool(right[j]), (j + 1) / n if len(dec) else 1.0, bool(len(dec)))
    run.brier_10["sdm"] = _brier(tr["proba"][k10], truth)
    if truth >= 0:
        run.belief, run.proba = _curve(tr["belief"][:, truth]), _curve(tr["proba"][:, truth])
    return run


def score_baseline(b: NearestPrefix, name: str, test: list[Demo], runs: list[Run]) -> None:
    """Add the fitted baseline ``b``'s figures, as method ``name``, to each run of ``test``."""
    classes = list(b.classes_)
    for d, run in zip(test, runs, strict=True):
        dists = b.distance_curve(d.x)
        curve = [b.decide(v) for v in dists]
        run.acc[name] = tuple(curve[i][0] == d.task for i in _FRAC_IDX)
        acc, earl = commit_stats([curve], [d.task], b.tau_)
        decided = any(c >= b.tau_ for _, c in curve)
        run.commit[name] = (bool(acc == 1.0), float(earl), decided)
        if name == "dtw":
            truth = classes.index(d.task) if d.task in classes else -1
            run.brier_10[name] = _brier(b.proba(dists[_FRAC_IDX[0]]), truth)


def evaluate(bench: Benchmark, baselines: bool = True) -> tuple[list[Run], dict[str, float]]:
    """Fit on every fold, score every test run with every method.

    Returns:
        The runs (all folds) and the costs: ``fit_s`` (mean per fold), ``track_ms`` (mean per
        test run).
    """
    runs: list[Run] = []
    fit_s, track_s = [], []
    for train, test in bench.folds:
        t0 = time.perf_counter()
        clf = bench.fit(train)
        fit_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fold = [score_run(clf, d) for d in test]
        track_s.append((time.perf_counter() - t0) / max(1, len(test)))
        if baselines:
            X, y = [d.x for d in train], [d.task for d in train]
            score_baseline(NearestDTW().fit(X, y), "dtw", test, fold)
            score_baseline(NearestEuclid().fit(X, y), "euclid", test, fold)
        runs += fold
    return runs, {"fit_s": float(np.mean(fit_s)), "track_ms": 1e3 * float(np.mean(track_s))}


def _mean(v: Sequence[float]) -> float:
    return float(np.mean(v)) if len(v) else float("nan")


def summary(runs: list[Run]) -> dict[str, float]:
    """The figures of one benchmark over its runs.

    ``acc_10``/``acc_30``/``acc_100``: the calibrated label right at 10 / 30 / 100 % of the
    run; ``theta_*``, ``nearest_*``, ``dtw_*``, ``euclid_*`` the same for Θ alone, the nearest
    location alone, 1-NN DTW and 1-NN Euclid. ``hm``: harmonic mean of the commit rule's
    accuracy and 1 - earliness (a run never decided counts its final label at earliness 1);
    ``hm_dtw``/``hm_euclid`` the same for their confidence threshold. ``brier_10`` /
    ``brier_10_dtw``: Brier score at 10 % (multi-SDM / DTW-softmax). ``decided_rate``: runs
    with a decision; ``wrong_decided_rate``: decisions that named the wrong task, over the
    decisions; ``median_time_to_correct``.
    """
    out: dict[str, float] = {"n_test": float(len(runs))}
    for method in ("sdm", "theta", "nearest", "dtw", "euclid"):
        have = [r for r in runs if method in r.acc]
        if not have:
            continue
        prefix = "" if method == "sdm" else f"{method}_"
        for k, share in enumerate(PREFIXES):
            if share in (0.1, 0.3, 1.0):
                out[f"{prefix}acc_{round(100 * share)}"] = _mean([r.acc[method][k] for r in have])
    for method in ("sdm", "dtw", "euclid"):
        commits = [r.commit[method] for r in runs if method in r.commit]
        if not commits:
            continue
        suffix = "" if method == "sdm" else f"_{method}"
        acc, earl = _mean([c[0] for c in commits]), _mean([c[1] for c in commits])
        out[f"hm{suffix}"] = hm_of(acc, earl)
        out[f"earliness{suffix}"] = earl
        out[f"decided_acc{suffix}"] = acc
    for method, key in (("sdm", "brier_10"), ("dtw", "brier_10_dtw")):
        have_b = [r.brier_10[method] for r in runs if method in r.brier_10]
        if have_b:
            out[key] = _mean(have_b)
    decided = [r.commit["sdm"] for r in runs if r.commit["sdm"][2]]
    out["decided_rate"] = len(decided) / max(1, len(runs))
    out["wrong_decided_rate"] = _mean([not c[0] for c in decided]) if decided else 0.0
    ttc = [r.time_to_correct for r in runs if r.acc["sdm"][-1]]
    out["median_time_to_correct"] = float(np.median(ttc)) if ttc else 1.0
    return out
