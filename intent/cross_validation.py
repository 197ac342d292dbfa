"""The calibration's data: every training trajectory tracked by a memory that did not learn it.

:func:`select_reading` chooses the keyframing and the direction weight by how well the aligned
reading classifies training trajectories left out of it. :func:`cross_validated_calibration`
splits the training trajectories into folds (one per operator when there are two or more, else
stratified k-fold), tracks each held-out trajectory with a memory learnt on the other folds,
records what the tracker saw (:class:`~telesdm.intent.calibration.KeyframeRecord`) and fits
the :class:`~telesdm.intent.calibration.Calibration`. Nothing here sees test data.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from telesdm.intent.calibration import Calibration, KeyframeRecord
from telesdm.intent.calibration_fit import fit_calibration, uncalibrated
from telesdm.intent.features import Keyframer
from telesdm.intent.reading import Alignment, Episodes, MemoryUnion, addresses
from telesdm.intent.task_memory import TaskMemory

if TYPE_CHECKING:
    from telesdm.intent.classifier import MultiSDMClassifier

__all__ = [
    "cross_validated_calibration",
    "fold_of",
    "held_out_records",
    "keyframe_record",
    "select_reading",
]

SHARES = (0.1, 0.2, 0.3, 0.5, 1.0)
"""Shares of a held-out trajectory at which :func:`select_reading` scores a reading."""


def cross_validated_calibration(
    clf: MultiSDMClassifier,
    trajs: list[np.ndarray],
    labels: list[str],
    groups: Sequence[Any] | None,
) -> Calibration:
    """The calibration of ``clf`` (fitted on ``trajs``) from its held-out records;
    :func:`~telesdm.intent.calibration_fit.uncalibrated` when there are too few to
    cross-validate."""
    records = held_out_records(clf, trajs, labels, groups)
    if records is None:
        return uncalibrated()
    return fit_calibration(
        records,
        commit_precision=clf.commit_precision,
        commit_keyframes=clf.commit_keyframes,
        min_keyframes=2 * clf.horizon,
        typicality=clf.commit_typicality,
        commit_min_keyframes=clf.commit_min_keyframes,
        decision=clf.decision,
    )


def fold_of(
    labels: list[str], groups: Sequence[Any] | None, cv_folds: int, seed: int
) -> np.ndarray | None:
    """The fold of every trajectory, int array of shape (len(labels),): leave one group out
    with two or more groups, else ``min(cv_folds, smallest task)`` folds stratified by task
    (seeded); ``None`` when there are too few trajectories to cross-validate."""
    counts = {c: labels.count(c) for c in sorted(set(labels))}  # set order varies by process
    k = min(cv_folds, min(counts.values()))
    names = sorted({str(g) for g in groups}) if groups is not None else []
    if len(names) >= 2:  # leave one group out
        return np.array([names.index(str(g)) for g in groups])  # type: ignore[union-attr]
    if k < 2 or len(counts) < 2:
        return None
    rng = np.random.default_rng(seed)
    fold = np.empty(len(labels), dtype=int)
    for c in counts:
        idx = [i for i, lab in enumerate(labels) if lab == c]
        rng.shuffle(idx)
        fold[idx] = np.arange(len(idx)) % k
    return fold


def held_out_records(
    clf: MultiSDMClassifier,
    trajs: list[np.ndarray],
    labels: list[str],
    groups: Sequence[Any] | None,
) -> list[KeyframeRecord] | None:
    """Per-keyframe records of every training trajectory tracked by a classifier that did
    not learn it (:func:`fold_of`); ``None`` when there are too few to cross-validate.

    Args:
        clf: The classifier being fitted (its scales and keyframe step are shared).
        trajs: Training trajectories, each of shape (n_steps_i, n_features).
        labels: Their tasks.
        groups: Who demonstrated each, or ``None``.
    """
    fold = fold_of(labels, groups, clf.cv_folds, clf.seed)
    if fold is None:
        return None
    classes = list(clf.classes_)
    kfs = [clf._keyframes(t) for t in trajs]
    n_folds = int(fold.max()) + 1
    if clf.folds == 1:  # learn every fold once; read the other folds' memories together
        own = [
            _fold_memories(clf, trajs, labels, kfs, [i for i in range(len(trajs)) if fold[i] == f])
            for f in range(n_folds)
        ]
    records: list[KeyframeRecord] = []
    for f in range(n_folds):
        if clf.folds == 1:
            sub = _union(clf, classes, [own[g] for g in range(n_folds) if g != f])
        else:
            sub = _fold_memories(
                clf, trajs, labels, kfs, [i for i in range(len(trajs)) if fold[i] != f]
            )
        if sub is None or list(sub.classes_) != classes:
            continue
        for i in (i for i in range(len(trajs)) if fold[i] == f):
            records.append(keyframe_record(sub, trajs[i], classes.index(labels[i])))
    return records


def _fold_memories(
    clf: MultiSDMClassifier,
    trajs: list[np.ndarray],
    labels: list[str],
    kfs: list[np.ndarray],
    which: list[int],
) -> MultiSDMClassifier:
    """An empty copy of ``clf`` (its scales) that learnt the trajectories ``which``."""
    classes = list(clf.classes_)
    sub = clf._spawn()
    order = sorted(which, key=lambda i: classes.index(labels[i]))  # the full class order
    sub._learn([trajs[i] for i in order], [labels[i] for i in order], [kfs[i] for i in order])
    return sub


def _union(
    clf: MultiSDMClassifier, classes: list[str], parts: list[MultiSDMClassifier]
) -> MultiSDMClassifier | None:
    """A copy of ``clf`` whose task memories are the union of ``parts``' (``None`` when a task
    has no memory in any part)."""
    sub = clf._spawn()
    for label in classes:
        have = [p.memories_[label] for p in parts if label in p.memories_]
        if not have:
            return None
        union = [MemoryUnion([m[b] for m in have]) for b in range(len(have[0]))]
        sub.memories_[label] = cast(list[TaskMemory], union)  # read-only: the index reads it
    sub.classes_ = np.array(classes, dtype=object)
    sub.path_length_ = dict(clf.path_length_)
    sub._index_cache = None
    return sub


def keyframe_record(clf: MultiSDMClassifier, traj: np.ndarray, label: int) -> KeyframeRecord:
    """What ``clf``'s tracker saw at every keyframe of ``traj`` (shape (n_steps, n_features)),
    whose true task is ``clf.classes_[label]``."""
    ev = clf.tracker().evidence(traj)
    return KeyframeRecord(
        ev["errors"],
        ev["motion"],
        ev["nearest"],
        ev["novelty"],
        label,
        ev["aligned"],
        ev["bag"],
        ev["remaining"],
    )


def select_reading(
    clf: MultiSDMClassifier,
    trajs: list[np.ndarray],
    labels: list[str],
    groups: Sequence[Any] | None,
    max_held_out: int = 40,
) -> tuple[str, float, float]:
    """The keyframing and direction weight whose aligned reading best classifies training
    trajectories it does not hold (their operator's, or else their own, sequences left out).

    The score is the accuracy at :data:`SHARES` of each held-out trajectory of the task
    that minimises the aligned plus the bag cost (each over its mean across tasks); at most
    ``max_held_out`` trajectories (stratified, seeded) are held out. Ties keep the earlier
    candidate: by arc length before by time, with direction before without.

    Args:
        clf: The classifier being fitted (scales, ``step_``, ``alpha_``, ``time_stride_``).
        trajs, labels, groups: Its training data.
        max_held_out: Most trajectories scored.

    Returns:
        ``(keyframing, direction, dir_scale)``: ``"path"`` or ``"time"``, the weight, and the
        median distance between consecutive keyframes of that keyframing.
    """
    modes = ("path", "time") if clf.keyframing == "auto" else (clf.keyframing,)
    dirs = (1.0, 0.0) if clf.direction is None else (float(clf.direction),)
    classes = sorted(set(labels), key=labels.index)
    order = sorted(range(len(trajs)), key=lambda i: classes.index(labels[i]))
    cls = [classes.index(labels[i]) for i in order]
    w = clf.blocks_.feature_weights()
    w2 = np.concatenate([w, w]) ** 2
    names = [str(g) for g in groups] if groups is not None else []
    by_group = len(set(names)) >= 2
    held = _stratified(labels, max_held_out, clf.seed)
    best: tuple[float, str, float, float] | None = None
    for mode in modes:
        stride = clf.time_stride_ if mode == "time" else 0
        online = [_online(clf, t, stride) for t in trajs]
        kfs = [k for k, _ in online]  # the sequences as tracked (no settling at the end)
        steps = np.concatenate([np.linalg.norm(np.diff(k, axis=0) * w, axis=1) for k in kfs])
        scale = float(np.median(steps[steps > 0])) if (steps > 0).any() else 1.0
        for d in dirs:
            if len(modes) * len(dirs) == 1:
                return mode, d, scale
            eps = Episodes([addresses(kfs[i], d, scale) for i in order], cls, len(classes))
            right = []
            for i in held:
                out = [
                    order.index(j) for j in range(len(trajs)) if by_group and names[j] == names[i]
                ]
                align = Alignment(
                    eps, w2, clf.open_begin, np.array(out or [order.index(i)]), clf.warp
                )
                a = addresses(kfs[i], d, scale)
                scores = []
                for row in a:
                    al, bag = align.push(row)
                    scores.append(al / max(al.mean(), 1e-300) + bag / max(bag.mean(), 1e-300))
                at = online[i][1]
                n = len(trajs[i])
                for share in SHARES:
                    j = int(np.searchsorted(at, max(2, round(share * n)) - 1, side="right")) - 1
                    right.append(int(np.argmin(scores[max(j, 0)])) == classes.index(labels[i]))
            acc = float(np.mean(right))
            if best is None or acc > best[0]:
                best = (acc, mode, d, scale)
    assert best is not None
    return best[1], best[2], best[3]


def _online(
    clf: MultiSDMClassifier, traj: np.ndarray, stride: int
) -> tuple[np.ndarray, np.ndarray]:
    """The keyframes a tracker would emit for ``traj`` (n_keyframes, n_features) and the
    index of the sample that emitted each, shape (n_keyframes,)."""
    kf = Keyframer(
        clf.step_, clf.alpha_, clf.blocks_.feature_weights(), clf.blocks_.columns, stride
    )
    rows, at = [], []
    for i, z in enumerate(clf.scaler_.transform(traj)):
        k = kf.push(z)
        if k is not None:
            rows.append(k)
            at.append(i)
    return np.asarray(rows), np.asarray(at)


def _stratified(labels: list[str], n: int, seed: int) -> list[int]:
    """At most ``n`` indices, as many of every label as possible (seeded)."""
    rng = np.random.default_rng(seed)
    by = {c: [i for i, lab in enumerate(labels) if lab == c] for c in sorted(set(labels))}
    for v in by.values():
        rng.shuffle(v)
    out: list[int] = []
    k = 0
    while len(out) < min(n, len(labels)):
        for v in by.values():
            if k < len(v) and len(out) < n:
                out.append(v[k])
        k += 1
    return sorted(out)
