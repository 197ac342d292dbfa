"""Calibration of the tracker's probabilities, commit rule and unknown-task threshold.

:func:`fit_calibration` fits the constants of :class:`Calibration` from per-keyframe records
of held-out training trajectories (:class:`KeyframeRecord`, made by
:mod:`telesdm.intent.cross_validation`): the error scales, the softmax temperatures, the
novelty gate and threshold of the commit rule, and the unknown-task threshold. Everything is
fitted on the training data only; ``docs/intention.md`` has the measured effect of each rule.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

__all__ = ["Calibration", "KeyframeRecord", "fit_calibration"]


@dataclass(frozen=True)
class Calibration:
    """Fitted constants of the tracker.

    Attributes:
        beta, beta_motion, beta_nearest: Temperatures of ``softmax(-beta log E - beta_motion
            log E_motion - beta_nearest log D)`` (:meth:`logits`), by minimum log loss -- only
            when the folds held out whole operators: folds of one operator's runs measure how
            well that operator repeats itself, not how far a new one deviates, so with one
            operator they stay at 1 (odds in proportion to the inverse errors and distances).
        eps, eps_motion, eps_nearest: Floors inside the logarithms.
        error_ref, motion_ref: The median error of the true task (the scale of "a known
            motion"), and the same for the motion error.
        commit_threshold: The smallest probability threshold from ``commit_floor`` (0.9) up
            whose commits on the held-out trajectories (with the novelty gate and the minimum
            evidence) are right with at least ``commit_precision``, with the remaining error
            mass then halved (``1 - (1 - t) / 2``) as a margin for users never seen.
        commit_error_max, commit_nearest_max: The novelty gate: the ``typicality`` quantile
            (default the maximum) of the true task's error and nearest-location distance over
            the held-out keyframes; no commit while the motion is less like the label's memory.
        novelty_threshold: ``xi`` of Eq. 7.2: 3 x the 95th percentile of the novelty over all
            held-out keyframes of known tasks.
        cv_brier, cv_log_loss, cv_commit_precision: How well it did on the held-out data.
        n_trajectories: Held-out trajectories it was fitted on.
    """

    beta: float = 2.0
    beta_motion: float = 2.0
    beta_nearest: float = 0.0
    eps: float = 1e-12
    eps_motion: float = 1e-12
    eps_nearest: float = 1e-12
    error_ref: float = 1.0
    motion_ref: float = 1.0
    commit_threshold: float = 0.95
    commit_error_max: float = math.inf
    commit_nearest_max: float = math.inf
    novelty_threshold: float = math.inf
    cv_brier: float = math.nan
    cv_log_loss: float = math.nan
    cv_commit_precision: float = math.nan
    n_trajectories: int = 0

    def logits(self, errors: np.ndarray, motion: np.ndarray, nearest: np.ndarray) -> np.ndarray:
        """Log-probabilities up to a constant from the mean absolute and motion errors and the
        squared distance to the closest hard location.

        ``-beta log(E + eps) - beta_motion log(E_motion + eps_motion)
        - beta_nearest log(D + eps_nearest)``; works on arrays of shape (..., n_classes).
        """
        return (
            -self.beta * np.log(errors + self.eps)
            - self.beta_motion * np.log(motion + self.eps_motion)
            - self.beta_nearest * np.log(nearest + self.eps_nearest)
        )

    def typical(self, errors: np.ndarray, nearest: np.ndarray, top: np.ndarray) -> np.ndarray:
        """The novelty gate of the commit rule: is the top task's motion as well explained as
        held-out training motions of their own task?

        Args:
            errors: Weighted mean prediction errors, array of shape (n_keyframes, n_classes).
            nearest: Squared distances to each task's closest hard location, same shape.
            top: Index of the top task per keyframe, int array of shape (n_keyframes,).

        Returns:
            Bool array of shape (n_keyframes,): the top task's error is at most
            ``commit_error_max`` and its distance at most ``commit_nearest_max``.
        """
        rows = np.arange(len(top))
        return (errors[rows, top] <= self.commit_error_max) & (
            nearest[rows, top] <= self.commit_nearest_max
        )

    def to_meta(self) -> dict[str, Any]:
        """JSON-able form (infinities as strings)."""
        return {
            k: (repr(v) if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in asdict(self).items()
        }

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> Calibration:
        """Inverse of :meth:`to_meta`."""
        values: dict[str, Any] = {
            k: (float(v) if isinstance(v, str) else v) for k, v in meta.items()
        }
        return cls(**values)


@dataclass(frozen=True)
class KeyframeRecord:
    """Per-keyframe record of one held-out trajectory.

    Attributes:
        errors: Weighted mean error per task, array of shape (n_keyframes, n_classes).
        motion: Weighted mean motion error per task, same shape.
        nearest: Squared distance to each task's closest hard location, same shape.
        novelty: Raw Eq. 7.2 quantity with ``error_ref = 1``, shape (n_keyframes,).
        label: Index of the true task.
    """

    errors: np.ndarray
    motion: np.ndarray
    nearest: np.ndarray
    novelty: np.ndarray
    label: int


def _softmax(logits: np.ndarray) -> np.ndarray:
    logits = logits - logits.max(axis=-1, keepdims=True)
    p = np.exp(logits)
    return p / p.sum(axis=-1, keepdims=True)


def commit_index(
    proba: np.ndarray,
    threshold: float,
    n_stable: int,
    typical: np.ndarray | None = None,
    min_keyframes: int = 0,
) -> int | None:
    """First keyframe at which the commit rule fires, or ``None``.

    Args:
        proba: Probabilities per keyframe, array of shape (n_keyframes, n_classes).
        threshold: Probability the top task must reach.
        n_stable: Consecutive keyframes with the same top task above the threshold.
        typical: Whether the top task's motion is typical at each keyframe (the novelty gate,
            :meth:`Calibration.typical`), bool array of shape (n_keyframes,); ``None``: always.
        min_keyframes: Keyframes that must have been seen before a commit (minimum evidence).
    """
    top = np.argmax(proba, axis=1)
    ok = proba[np.arange(len(top)), top] >= threshold
    if typical is not None:
        ok &= typical
    ok[: max(0, min_keyframes - 1)] = False  # keyframe j is the (j + 1)-th one seen
    run = 0
    for j in range(len(top)):
        run = run + 1 if ok[j] and (run == 0 or top[j] == top[j - 1]) else (1 if ok[j] else 0)
        if run >= n_stable:
            return j
    return None


def fit_calibration(
    records: list[KeyframeRecord],
    *,
    commit_precision: float,
    commit_keyframes: int,
    min_keyframes: int,
    commit_floor: float = 0.9,
    typicality: float = 1.0,
    commit_min_keyframes: int = 0,
    fixed_temperatures: tuple[float, float, float] | None = None,
) -> Calibration:
    """Fit the :class:`Calibration` from cross-validation records (see its attributes).

    ``fixed_temperatures`` (``beta``, ``beta_motion``, ``beta_nearest``) skips the temperature
    fit: the records then serve only the reference scales, the commit threshold and ``xi``.
    """
    usable = [r for r in records if len(r.errors)]
    if not usable:
        return Calibration()
    rows = [r.errors for r in usable]
    mrows = [r.motion for r in usable]
    nrows = [r.nearest for r in usable]
    labels = np.concatenate([np.full(len(e), r.label) for e, r in zip(rows, usable, strict=True)])
    weight = np.concatenate([np.full(len(e), 1.0 / len(e)) for e in rows])
    E, M, N = np.concatenate(rows), np.concatenate(mrows), np.concatenate(nrows)
    idx = np.arange(len(labels))
    on = E.sum(axis=1) > 0
    error_ref = _positive(float(np.median(E[idx, labels][on]))) if on.any() else 1.0
    motion_ref = _positive(float(np.median(M[idx, labels][on]))) if on.any() else 1.0
    near_ref = _positive(float(np.median(N[idx, labels])))
    eps, eps_m, eps_n = 1e-6 * error_ref, 1e-6 * motion_ref, 1e-3 * near_ref
    feats = np.stack(
        [-np.log(E + eps), -np.log(M + eps_m), -np.log(N + eps_n)]
    )  # (3, rows, classes)

    def loss(b: np.ndarray) -> float:
        logits = np.tensordot(b, feats, axes=1)
        logits -= logits.max(axis=1, keepdims=True)
        lse = np.log(np.exp(logits).sum(axis=1))
        return float(np.sum(weight * (lse - logits[idx, labels])) / weight.sum())

    if fixed_temperatures is not None:
        a, m, d = fixed_temperatures
        best = (loss(np.array([a, m, d])), a, m, d)
    else:  # by minimum log loss on a log grid (every trajectory weighs the same)
        grid = np.concatenate([[0.0], np.exp(np.linspace(np.log(0.05), np.log(30.0), 11))])
        best = min(
            (loss(np.array([a, m, d])), a, m, d)
            for a in grid
            for m in grid
            for d in grid
            if a + m + d > 0
        )
    _, beta, beta_m, beta_n = best
    cal = Calibration(
        beta=float(beta),
        beta_motion=float(beta_m),
        beta_nearest=float(beta_n),
        eps=eps,
        eps_motion=eps_m,
        eps_nearest=eps_n,
        error_ref=error_ref,
        motion_ref=motion_ref,
    )
    # Novelty gate: the ``typicality`` quantile of the true task's error (where predictions
    # were compared) and of its nearest-location distance over the held-out keyframes.
    true_e, true_n = E[idx, labels], N[idx, labels]
    err_max = float(np.quantile(true_e[true_e > 0], typicality)) if (true_e > 0).any() else math.inf
    near_max = float(np.quantile(true_n, typicality))
    cal = replace(cal, commit_error_max=err_max, commit_nearest_max=near_max)
    probas = [_softmax(cal.logits(e, m, d)) for e, m, d in zip(rows, mrows, nrows, strict=True)]
    gates = [
        cal.typical(e, d, np.argmax(p, axis=1)) for e, d, p in zip(rows, nrows, probas, strict=True)
    ]
    brier = float(
        np.mean(
            [
                np.mean(np.sum((p - np.eye(p.shape[1])[r.label]) ** 2, axis=1))
                for p, r in zip(probas, usable, strict=True)
            ]
        )
    )
    # Commit threshold: smallest grid value meeting the precision target, then a margin.
    chosen, chosen_prec = 0.999, math.nan
    for t in np.linspace(commit_floor, 0.999, 100):
        right = wrong = 0
        for p, g, r in zip(probas, gates, usable, strict=True):
            j = commit_index(p, float(t), commit_keyframes, g, commit_min_keyframes)
            if j is None:
                continue
            if int(np.argmax(p[j])) == r.label:
                right += 1
            else:
                wrong += 1
        if right + wrong and right / (right + wrong) >= commit_precision:
            chosen, chosen_prec = float(t), right / (right + wrong)
            break
    threshold = 1.0 - (1.0 - chosen) / 2.0
    # Unknown-task threshold xi of Eq. 7.2.
    values = [
        r.novelty[min_keyframes:] / error_ref for r in usable if len(r.novelty) > min_keyframes
    ]
    pooled = np.concatenate(values) if values else np.empty(0)
    xi = 3.0 * float(np.quantile(pooled, 0.95)) if pooled.size else math.inf
    return replace(
        cal,
        commit_threshold=threshold,
        novelty_threshold=xi,
        cv_brier=brier,
        cv_log_loss=float(best[0]),
        cv_commit_precision=chosen_prec,
        n_trajectories=len(usable),
    )


def _positive(v: float) -> float:
    return v if v > 0 and math.isfinite(v) else 1.0
