"""The calibration's data: every training trajectory tracked by a memory that did not learn it.

:func:`cross_validated_calibration` splits the training trajectories into folds (one per
operator when there are two or more, else stratified k-fold), tracks each held-out trajectory
with a memory learnt on the other folds, records the per-keyframe errors
(:class:`~telesdm.intent.calibration.KeyframeRecord`) and fits the
:class:`~telesdm.intent.calibration.Calibration` from them. Nothing here sees test data.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from telesdm.intent.calibration import Calibration, KeyframeRecord, fit_calibration

if TYPE_CHECKING:
    from telesdm.intent.classifier import MultiSDMClassifier

__all__ = ["cross_validated_calibration", "fold_of", "held_out_records", "keyframe_record"]


def cross_validated_calibration(
    clf: MultiSDMClassifier,
    trajs: list[np.ndarray],
    labels: list[str],
    groups: Sequence[Any] | None,
) -> Calibration:
    """The calibration of ``clf`` (fitted on ``trajs``) from its held-out records; the default
    :class:`~telesdm.intent.calibration.Calibration` when there are too few to cross-validate.
    With one group (operator) or none the temperatures stay at 1 (``docs/intention.md``)."""
    records = held_out_records(clf, trajs, labels, groups)
    if records is None:
        return Calibration()
    n_groups = len({str(g) for g in groups}) if groups is not None else 1
    return fit_calibration(
        records,
        commit_precision=clf.commit_precision,
        commit_keyframes=clf.commit_keyframes,
        min_keyframes=2 * clf.horizon,
        typicality=clf.commit_typicality,
        commit_min_keyframes=clf.commit_min_keyframes,
        fixed_temperatures=None if n_groups >= 2 else (1.0, 1.0, 1.0),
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
    records: list[KeyframeRecord] = []
    for f in range(int(fold.max()) + 1):
        sub = clf._spawn()
        train = [i for i in range(len(trajs)) if fold[i] != f]
        order = sorted(train, key=lambda i: classes.index(labels[i]))  # the full class order
        sub._learn([trajs[i] for i in order], [labels[i] for i in order], [kfs[i] for i in order])
        if list(sub.classes_) != classes:
            continue
        for i in (i for i in range(len(trajs)) if fold[i] == f):
            records.append(keyframe_record(sub, trajs[i], classes.index(labels[i])))
    return records


def keyframe_record(clf: MultiSDMClassifier, traj: np.ndarray, label: int) -> KeyframeRecord:
    """What ``clf``'s tracker saw at every keyframe of ``traj`` (shape (n_steps, n_features)),
    whose true task is ``clf.classes_[label]``."""
    tracker = clf.tracker()
    errors, motion, near, novelty = [], [], [], []
    last = 0
    for x in traj:
        est = tracker.update(x)
        if est.n_keyframes > last:
            last = est.n_keyframes
            errors.append(est.errors)
            motion.append(est.motion_errors)
            near.append(est.nearest)
            novelty.append(est.novelty * clf.calibration_.error_ref)
    return KeyframeRecord(
        np.asarray(errors), np.asarray(motion), np.asarray(near), np.asarray(novelty), label
    )
