"""The calibration of the tracker's probabilities, commit rule and unknown-task threshold.

:class:`Calibration` holds the fitted constants and turns the evidence of each keyframe into
logits, the novelty gate and the commit levels; :func:`commit_index` is the commit rule.
:class:`KeyframeRecord` is what the tracker saw at each keyframe of a held-out run, from which
:func:`telesdm.intent.calibration_fit.fit_calibration` fits them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

__all__ = ["DECISIONS", "Calibration", "KeyframeRecord", "commit_index"]

DECISIONS = ("calibrated", "theta", "nearest")
"""The decision rules: every piece of evidence, Eq. 7.1's Theta alone, the nearest location."""

_SLOTS = ("beta", "beta_motion", "beta_nearest", "beta_aligned", "beta_bag")


@dataclass(frozen=True)
class Calibration:
    """Fitted constants of the tracker.

    Attributes:
        beta, beta_motion, beta_nearest, beta_aligned, beta_bag: Weights of the evidence in
            the calibrated rule's logits (:meth:`logits`), by minimum cross-validated log loss.
        theta_beta, nearest_beta: The temperature of the ``theta`` rule (``Theta^-beta``) and
            of the ``nearest`` rule (``D^-beta``), by the same loss (at least 1e-3, so that
            the most probable task is always the argmin).
        gamma: How the aligned and bag costs grow with evidence: they count ``n ** gamma``
            times for ``n`` keyframes seen (0, 0.5 or 1, by log loss).
        eps, eps_motion, eps_nearest: Floors inside the logarithms.
        error_ref, motion_ref, aligned_ref, bag_ref, nearest_ref: The median of the true
            task's error, motion error, aligned cost, bag cost and nearest-location distance on
            held-out keyframes (the scale of "a known motion").
        commit_threshold: The smallest probability, from ``commit_precision`` on (without a
            reach margin: a commit is never less sure than the precision asked of it; with
            one, from ``MARGIN_FLOOR``, 0.8), from which on every higher threshold's commits on the held-out
            trajectories (with the gates and the minimum evidence) are right with at least
            ``commit_precision`` (0.999 if none is); with ``commit_precision=None`` the one
            of highest harmonic mean of accuracy and 1 - earliness (``commit_mode``). The probabilities of a held-out trajectory
            come from weights fitted on the other half of them.
        commit_mode: ``"precision"`` or ``"harmonic mean"``: which rule chose the threshold.
        commit_error_max, commit_nearest_max: The novelty gate: the ``typicality`` quantile
            (default the maximum) of the true task's error and nearest-location distance over
            the held-out keyframes; no commit while the motion is less like the label's memory.
        commit_reach: The reach gate: no commit before the motion's distance to the closest
            end of the label's learnt sequences is at most this share of its distance at the
            first keyframe. The smallest of a grid (0.1 .. 1, or no gate) at which the held-out
            commits still meet issue 13's decision targets -- at least 95 % of the trajectories
            decided without the gate still decided, the median decision at most 40 % into the
            trajectory (or no later than without the gate), no less precise: the delay a
            decision can afford, spent on caution against motions that head for one task's
            end and turn to another (an operator the memory never saw).
        commit_margin: The reach margin: no commit to a task before the motion's share still to
            go to its learnt ends is at most this times the least share of any other task (its
            relative progress towards the label dominates every other task's). Fitted per
            task (``commit_margins``; this is then their least, the strictest): for each task
            the largest of ``MARGIN_GRID`` (0.1 .. 0.5) whose held-out commits to it at the
            floor threshold, and those of every smaller margin, are right with at least
            ``commit_precision`` -- a task far from every other can be committed to early, one
            beside a twin (the same object from the other side) only when the motion has
            chosen between them. Then ``commit_threshold`` is the smallest from the floor
            (``MARGIN_FLOOR``, 0.8) that keeps that precision (the probabilities of an operator the memory never
            saw are tempered by its novelty, the margin is not) and there is no reach gate
            (the margin holds a commit at home, where every task's share is 1). 0.5, the
            threshold at 0.8, when nothing could be cross-validated; ``inf``: no margin (``commit_precision=None``,
            no ``remaining`` recorded, margins that would hold back more than 5 % of the right
            commits, as where motions do not end nearer their own task's ends -- the
            threshold then starts at ``commit_precision`` -- or an archive from before it).
        commit_margins: The margin per task (in ``classes_`` order); empty: ``commit_margin``
            for every task (and for a task learnt after the calibration).
        novelty_threshold: ``xi`` of Eq. 7.2: 3 x the 95th percentile of the novelty over all
            held-out keyframes of known tasks.
        novelty_typical: The 95th percentile of the novelty over all held-out keyframes: the
            calibrated rule's logits are multiplied by ``min(1, novelty_typical / novelty)``,
            so a motion less like every memory than held-out training motions were reads as
            less certain (:meth:`temper`).
        cv_brier, cv_log_loss, cv_commit_precision, cv_decided: How well it did on the
            held-out data (``cv_decided``: the share of held-out trajectories committed).
        n_trajectories: Held-out trajectories it was fitted on.
    """

    beta: float = 2.0
    beta_motion: float = 2.0
    beta_nearest: float = 0.0
    beta_aligned: float = 0.0
    beta_bag: float = 0.0
    theta_beta: float = 1.0
    nearest_beta: float = 1.0
    gamma: float = 0.0
    eps: float = 1e-12
    eps_motion: float = 1e-12
    eps_nearest: float = 1e-12
    error_ref: float = 1.0
    motion_ref: float = 1.0
    aligned_ref: float = 1.0
    nearest_ref: float = 1.0
    bag_ref: float = 1.0
    commit_threshold: float = 0.95
    commit_error_max: float = math.inf
    commit_nearest_max: float = math.inf
    commit_reach: float = math.inf
    commit_margin: float = math.inf
    commit_margins: tuple[float, ...] = ()
    novelty_threshold: float = math.inf
    novelty_typical: float = math.inf
    cv_brier: float = math.nan
    cv_log_loss: float = math.nan
    cv_commit_precision: float = math.nan
    cv_decided: float = math.nan
    commit_mode: str = "precision"
    n_trajectories: int = 0

    def evidence(
        self,
        errors: np.ndarray,
        motion: np.ndarray,
        nearest: np.ndarray,
        aligned: np.ndarray,
        bag: np.ndarray,
        n_keyframes: np.ndarray | float,
    ) -> np.ndarray:
        """The evidence features, array of shape (5, ..., n_classes) (higher = more likely).

        Args:
            errors, motion, nearest, aligned, bag: Per-class arrays of shape (..., n_classes).
            n_keyframes: Keyframes seen, a number or an array of shape (...,).
        """
        grow = np.power(np.maximum(np.asarray(n_keyframes, dtype=float), 1.0), self.gamma)
        grow = np.asarray(grow)[..., None] if np.ndim(grow) else grow
        return np.stack(
            [
                -np.log(errors + self.eps),
                -np.log(motion + self.eps_motion),
                -np.log(nearest + self.eps_nearest),
                -grow * np.log(aligned / self.aligned_ref + 1e-3),
                -grow * np.log(bag / self.bag_ref + 1e-3),
            ]
        )

    def temper(self, novelty: np.ndarray | float) -> np.ndarray:
        """The factor on the calibrated logits, ``min(1, novelty_typical / novelty)``, of the
        shape of ``novelty``."""
        nov = np.asarray(novelty, dtype=float)
        return np.minimum(1.0, self.novelty_typical / np.maximum(nov, 1e-300))

    def weights(self) -> np.ndarray:
        """The evidence weights in :meth:`evidence` order, shape (5,)."""
        return np.array([getattr(self, k) for k in _SLOTS])

    def logits(
        self,
        errors: np.ndarray,
        motion: np.ndarray,
        nearest: np.ndarray,
        aligned: np.ndarray | None = None,
        bag: np.ndarray | None = None,
        n_keyframes: np.ndarray | float = 1.0,
        decision: str = "calibrated",
        novelty: np.ndarray | float | None = None,
    ) -> np.ndarray:
        """Log-probabilities up to a constant, shape (..., n_classes), of a decision rule:
        ``calibrated``: ``-beta log(E + eps) - beta_motion log(E_motion + eps_motion) -
        beta_nearest log(D + eps_nearest) - n^gamma (beta_aligned log(A / A_ref + 0.001) +
        beta_bag log(B / B_ref + 0.001))``; ``theta``: ``-theta_beta log(E + eps)``; ``nearest``: ``-nearest_beta
        log(D + eps_nearest)``."""
        if decision == "theta":
            return -self.theta_beta * np.log(errors + self.eps)
        if decision == "nearest":
            return -self.nearest_beta * np.log(nearest + self.eps_nearest)
        zero = np.zeros_like(errors)
        feats = self.evidence(
            errors,
            motion,
            nearest,
            zero if aligned is None else aligned,
            zero if bag is None else bag,
            n_keyframes,
        )
        out = _combine(self.weights(), feats)
        if novelty is not None:
            t = self.temper(novelty)
            out = out * (t[..., None] if np.ndim(t) else t)
        return out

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

    def reached(self, remaining: np.ndarray, top: np.ndarray) -> np.ndarray:
        """The reach gate and the reach margin of the commit rule: has the motion come near
        enough to the top task's learnt ends, and nearer than to any other task's?

        Args:
            remaining: Per task, the share of the distance to its learnt ends still to go
                (:attr:`KeyframeRecord.remaining`), array of shape (n_keyframes, n_classes).
            top: Index of the top task per keyframe, int array of shape (n_keyframes,).

        Returns:
            Bool array of shape (n_keyframes,): the top task's share is at most
            ``commit_reach`` and at most its margin (:meth:`margin_of`) times the least share
            of the others.
        """
        rem = np.asarray(remaining, dtype=float)
        top = np.asarray(top, dtype=int)
        rows = np.arange(len(top))
        own = rem[rows, top]
        ok = own <= self.commit_reach
        if rem.shape[1] > 1:
            per_task = np.array([self.margin_of(k) for k in range(rem.shape[1])], dtype=float)
            margin = per_task[top]
            others = np.where(np.arange(rem.shape[1]) == top[:, None], np.inf, rem)
            bound = np.where(np.isfinite(margin), margin * others.min(axis=1), np.inf)
            ok &= own <= bound
        return ok

    def margin_of(self, k: int) -> float:
        """The reach margin of task ``k``: ``commit_margins[k]``, else (no per-task margins, or
        a task added after the calibration by ``partial_fit``) ``commit_margin``, the least."""
        return float(self.commit_margins[k]) if k < len(self.commit_margins) else self.commit_margin

    def to_meta(self) -> dict[str, Any]:
        """JSON-able form (infinities and NaN as strings)."""
        return {k: _json_float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> Calibration:
        """Inverse of :meth:`to_meta` (fields it does not name keep their defaults)."""
        kinds = {f.name: type(f.default) for f in fields(cls)}
        values: dict[str, Any] = {}
        for k, v in meta.items():
            if k not in kinds:
                continue
            if kinds[k] is tuple:
                values[k] = tuple(float(x) for x in v)
            else:
                values[k] = float(v) if isinstance(v, str) and kinds[k] is float else v
        return cls(**values)


def _json_float(v: Any) -> Any:
    """``v`` with infinite and NaN floats (also inside a tuple) as their ``repr`` strings."""
    if isinstance(v, tuple):
        return [_json_float(x) for x in v]
    return repr(v) if isinstance(v, float) and not math.isfinite(v) else v


@dataclass(frozen=True)
class KeyframeRecord:
    """Per-keyframe record of one held-out trajectory.

    Attributes:
        errors: Weighted mean error per task, array of shape (n_keyframes, n_classes).
        motion: Weighted mean motion error per task, same shape.
        nearest: Squared distance to each task's closest hard location, same shape.
        novelty: Raw Eq. 7.2 quantity with ``nearest_ref = 1``, shape (n_keyframes,).
        label: Index of the true task.
        aligned: Mean aligned cost per task, same shape as ``errors``.
        bag: Mean nearest-keyframe cost per task, same shape.
        remaining: Per task, the distance still to go to its closest learnt end over that at
            the first keyframe, same shape (``None``: not recorded, no reach gate).
    """

    errors: np.ndarray
    motion: np.ndarray
    nearest: np.ndarray
    novelty: np.ndarray
    label: int
    aligned: np.ndarray
    bag: np.ndarray
    remaining: np.ndarray | None = None


def _combine(w: np.ndarray, feats: np.ndarray) -> np.ndarray:
    """``sum_k w[k] feats[k]``, skipping zero weights; shape ``feats.shape[1:]``."""
    out = np.zeros(feats.shape[1:])
    for k in np.flatnonzero(w):
        out += w[k] * feats[k]
    return out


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
    j = _commit_levels(proba, n_stable, typical, min_keyframes)
    hit = np.flatnonzero(j >= threshold)
    return int(hit[0]) if len(hit) else None


def _commit_levels(
    proba: np.ndarray, n_stable: int, typical: np.ndarray | None, min_keyframes: int
) -> np.ndarray:
    """The highest threshold at which the commit rule fires at each keyframe, (n_keyframes,):
    the least top probability over the last ``n_stable`` keyframes if they share their top
    task and pass the gate and the evidence, else -1."""
    top = np.argmax(proba, axis=1)
    p = proba[np.arange(len(top)), top]
    ok = np.ones(len(top), bool) if typical is None else np.asarray(typical, bool).copy()
    ok[: max(0, min_keyframes - 1)] = False  # keyframe j is the (j + 1)-th one seen
    n = max(1, int(n_stable))
    level = np.full(len(top), -1.0)
    for j in range(n - 1, len(top)):
        w = slice(j - n + 1, j + 1)
        if ok[w].all() and (top[w] == top[j]).all():
            level[j] = float(p[w].min())
    return level
