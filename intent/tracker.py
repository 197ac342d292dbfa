"""Online intention tracking: Algorithm 3 of the thesis, one sample at a time.

An :class:`IntentTracker` follows one trajectory. Whenever a sample completes a keyframe
(:mod:`telesdm.intent.features`) it is compared with what each task's SDM predicted for it, and
every ``h`` keyframes each SDM predicts the next ``h`` (Algorithm 2). The index-weighted squared
errors (Eq. 7.1), with the aligned reading of the memories
(:class:`~telesdm.intent.reading.Alignment`), give the :class:`Estimate`: probabilities, the
belief (Eq. 8.5), the commit rule (``decided``, or the ``reason`` it is not) and the novelty
(Eq. 7.2, ``unknown``); ``docs/intention.md`` has the equations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from telesdm.intent.errors import IntentInputError
from telesdm.intent.features import Keyframer
from telesdm.intent.reading import Alignment, Episodes

if TYPE_CHECKING:
    from telesdm.intent.classifier import MultiSDMClassifier

__all__ = ["REASONS", "Estimate", "IntentTracker", "Trace"]

_EVIDENCE = ("errors", "motion", "nearest", "aligned", "bag", "novelty", "remaining")

REASONS = ("threshold", "reach", "consecutive keyframes", "novelty gate", "unknown", "")
"""Why an estimate is not decided (:attr:`Estimate.reason`); ``""`` when it is."""


@dataclass(frozen=True)
class Estimate:
    """The tracker's view after one sample.

    Attributes:
        proba: Probability per task, array of shape (n_classes,), columns follow ``classes_``.
        belief: Belief value per task (Eq. 8.5), array of shape (n_classes,).
        errors: Weighted mean prediction error per task (``Theta / N``), shape (n_classes,).
        motion_errors: The same for the predicted motion (prediction minus the memory's own
            prediction of the trigger, against the observed motion since the trigger).
        nearest: Squared distance of the latest keyframe to each task's closest hard location.
        label: The most probable task.
        confidence: ``proba`` of ``label``.
        decided: Confident enough to offer completion: ``proba[label] >= commit_threshold``
            for ``commit_keyframes`` keyframes in a row, from the ``commit_min_keyframes``-th
            keyframe on, once the distance to the closest end of the label's learnt
            sequences is at most ``commit_reach`` times what it was at the first keyframe
            (the reach gate, ``remaining``) and at most ``commit_margin`` times the least such
            share of any other task (the reach margin; after the commit it is withheld while
            the motion is farther from those ends than at the commit and nearer to another
            task's, a re-target), while the motion is typical of the label's memory (the novelty gate,
            :class:`~telesdm.intent.calibration.Calibration`) and never while ``unknown``;
            once decided it stays decided while the label holds (and the motion does not turn
            away).
        novelty: Eq. 7.2 quantity; higher = less like any learnt task.
        unknown: ``novelty`` exceeds the calibrated threshold.
        progress: Path length so far over the learnt path length of ``label``, 0..1.
        n_samples: Samples seen.
        n_keyframes: Keyframes seen.
        aligned: Mean cost of the aligned reading per task (:class:`Alignment`), (n_classes,).
        remaining: Per task, the distance to the closest end of its learnt sequences over
            that distance at the first keyframe (1 at the start, 0 at a learnt end), the
            quantity of the reach gate, (n_classes,).
        reason: Why it is not decided, one of :data:`REASONS`: ``"unknown"`` (the motion is
            unlike every task), ``"threshold"`` (``confidence`` below the commit threshold),
            ``"novelty gate"`` (the label's memory explains the motion less well than it
            explained every held-out training motion), ``"reach"`` (the motion has not yet
            come near enough to the label's learnt ends, or not enough nearer to them than to
            any other task's: the reach gate and margin), ``"consecutive keyframes"`` (above
            the threshold and past every gate, but not yet for ``commit_keyframes`` keyframes
            in a row, or fewer than ``commit_min_keyframes`` seen); ``""`` when decided.
    """

    proba: np.ndarray
    belief: np.ndarray
    errors: np.ndarray
    motion_errors: np.ndarray
    nearest: np.ndarray
    label: str
    confidence: float
    decided: bool
    novelty: float
    unknown: bool
    progress: float
    n_samples: int
    n_keyframes: int
    aligned: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reason: str = "threshold"
    remaining: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass
class Trace:
    """Per-sample record of one trajectory (what the evaluation needs).

    Attributes:
        proba: Array of shape (n_steps, n_classes).
        decided: Array of shape (n_steps,), bool.
        unknown: Array of shape (n_steps,), bool.
        novelty: Array of shape (n_steps,).
        errors: Array of shape (n_steps, n_classes), weighted mean errors (Fig. 7.8).
    """

    proba: np.ndarray
    decided: np.ndarray
    unknown: np.ndarray
    novelty: np.ndarray
    errors: np.ndarray
    labels: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.labels = np.argmax(self.proba, axis=1)


class IntentTracker:
    """Online classifier of one unfolding trajectory (build with ``clf.tracker()``).

    Args:
        clf: A fitted :class:`~telesdm.intent.classifier.MultiSDMClassifier`.
        mask: Names of the modality blocks that take part (``None``: all); the others are
            ignored both for keyframing and for the prediction errors (Sect. 8.2.3).
    """

    def __init__(self, clf: MultiSDMClassifier, mask: Sequence[str] | None = None) -> None:
        clf._check_fitted()
        self.clf = clf
        self.classes = list(clf.classes_)
        self._block_w = np.array(
            [
                w if (mask is None or n in mask) else 0.0
                for n, w in zip(clf.blocks_.names, clf.blocks_.weights, strict=True)
            ]
        )
        # Scaled features already carry 1/sqrt(block width): apply the block weight only.
        self._err_w = clf.blocks_.feature_weights(mask)
        self._kf = Keyframer(clf.step_, clf.alpha_, self._err_w, clf.blocks_.columns, clf.stride_)
        self._scaled = clf.scaler_.stream()
        self._history: list[np.ndarray] = []
        self._index = clf._index()
        self._align = Alignment(
            self._index.episodes,
            np.concatenate([self._err_w, self._err_w]) ** 2,
            clf.open_begin,
            warp=clf.warp,
        )
        n = len(self.classes)
        self._aligned = np.zeros(n)
        self._bag = np.zeros(n)
        self._nearest_seen: list[float] = []  # distance to the closest location of any task
        width = self._index.n_features  # the features and their motion columns, if any
        self._ends, self._end_class = _episode_ends(self._index.episodes, width)
        self._end_dist0 = np.zeros(0)  # distance of the first keyframe to each task's ends
        self._remaining = np.ones(n)  # the share of that distance still to go, per task
        self._theta = np.zeros(n)  # Eq. 7.1 numerator per class (absolute error)
        self._theta_mot = np.zeros(n)  # the same for the error of the predicted motion
        self._pred_origin = np.zeros((n, width))
        self._novel_run = 0
        self._novel_kf = -1
        self._near = np.zeros(n)  # squared distance of the keyframe to each task's locations
        self._norm = 0.0  # sum of interval weights over compared keyframes
        self._q = 0  # index of the current interval
        self._steps: list[np.ndarray] = []  # predictions of interval q, (n_classes, n_features)
        self._next_origin = np.zeros((n, width))
        self._pred_start = 0
        self._n = 0
        self._stable = 0
        self._committed: str | None = None
        self._at_commit = (1.0, 1.0)  # remaining of the label and least of the others then
        self._turned = False  # the motion turned from the committed label's ends to another's
        self._est = self._estimate()

    @property
    def keyframes(self) -> np.ndarray:
        """The keyframes seen so far, array of shape (n_keyframes, n_features), scaled."""
        return np.asarray(self._history)

    @property
    def estimate(self) -> Estimate:
        """The latest estimate."""
        return self._est

    def update(self, x_t: np.ndarray) -> Estimate:
        """Feed one sample of shape (n_features,) in the caller's units; return the estimate."""
        x = np.asarray(x_t, dtype=float)
        if x.shape != (self.clf.n_features_in_,):
            raise IntentInputError(
                "x_t", f"expected shape ({self.clf.n_features_in_},), got {x.shape}"
            )
        if not np.isfinite(x).all():
            raise IntentInputError("x_t", "holds NaN or inf")
        self._n += 1
        key = self._kf.push(self._scaled.push(x))
        if key is None:
            self._est = _with_samples(self._est, self._n)
            return self._est
        self._on_keyframe(key)
        self._est = self._estimate()
        return self._est

    def evidence(self, trajectory: np.ndarray) -> dict[str, np.ndarray]:
        """What this (fresh) tracker sees at every keyframe of ``trajectory`` (n_steps,
        n_features), without estimates (the calibration's records).

        Returns:
            ``errors``, ``motion``, ``nearest``, ``aligned``, ``bag`` of shape (n_keyframes,
            n_classes) and ``novelty`` (Eq. 7.2 with reference 1) of shape (n_keyframes,).
        """
        n = len(self.classes)
        rows: dict[str, list[np.ndarray | float]] = {k: [] for k in _EVIDENCE}
        for z in self.clf.scaler_.transform(np.asarray(trajectory, dtype=float)):
            key = self._kf.push(z)
            if key is None:
                continue
            self._on_keyframe(key)
            norm = self._norm if self._norm > 0 else np.inf
            rows["errors"].append(self._theta / norm if self._norm > 0 else np.zeros(n))
            rows["motion"].append(self._theta_mot / norm if self._norm > 0 else np.zeros(n))
            rows["nearest"].append(self._near)
            rows["aligned"].append(self._aligned)
            rows["bag"].append(self._bag)
            rows["novelty"].append(self._novelty(1.0))
            rows["remaining"].append(self._remaining)
        return {k: np.asarray(v) for k, v in rows.items()}

    # ------------------------------------------------------------------------------------------

    def _on_keyframe(self, key: np.ndarray) -> None:
        j = len(self._history)
        prev = self._history[-1] if self._history else key
        self._history.append(key)
        clf = self.clf
        address = np.concatenate([key, (key - prev) * (clf.direction_ / clf.dir_scale_)])
        self._aligned, self._bag = self._align.push(address)
        self._near = self._index.nearest(key, self._block_w)
        self._nearest_seen.append(float(self._near.min()))
        self._remaining = self._still_to_go(key)
        h = clf.horizon
        # Algorithm 2: at every h-th keyframe (the trigger) each SDM predicts the next h by
        # iterating its read; the i-th step is read when keyframe trigger + i arrives (the same
        # values, the cost spread over the interval).
        i = j - self._pred_start
        if self._steps and 0 < i <= h:
            if len(self._steps) < i:
                self._steps.append(self._index.predict(self._steps[-1], self._block_w))
            p = self._steps[i - 1]  # (n_classes, n_features)
            err = np.sum(((p - key) * self._err_w) ** 2, axis=1)  # (n_classes,)
            moved = key - self._history[self._pred_start]  # observed motion since the trigger
            mot = np.sum(((p - self._pred_origin - moved) * self._err_w) ** 2, axis=1)
            self._theta += self._q * err
            self._theta_mot += self._q * mot
            self._norm += self._q
        if j % h == 0:
            self._q += 1
            self._pred_origin = self._next_origin if j else self._repeat(key)
            self._steps = [self._index.predict(self._repeat(key), self._block_w)]
            self._pred_start = j
        if (j + 1) % h == 0:
            # Where each memory will have put the next trigger itself (its read of this
            # keyframe): the origin of the motion it predicts from there.
            self._next_origin = (
                self._steps[0] if h == 1 else self._index.predict(self._repeat(key), self._block_w)
            )

    def _still_to_go(self, key: np.ndarray) -> np.ndarray:
        """Per task, the distance of ``key`` to the closest end of the task's learnt sequences
        over that of the first keyframe (1 at the start, 0 at a learnt end), (n_classes,)."""
        n = len(self.classes)
        d = np.sqrt(np.sum(((self._ends - key) * self._err_w) ** 2, axis=1))
        per = np.full(n, np.inf)
        np.minimum.at(per, self._end_class, d)
        if not len(self._end_dist0):
            self._end_dist0 = np.maximum(per, 1e-12)
        return np.where(np.isfinite(per), per / self._end_dist0, 1.0)

    def _turned_away(self, k: int) -> bool:
        """Whether the commit to task ``k`` is withheld: the motion went farther from ``k``'s
        learnt ends than it was at the commit while it came nearer to another task's (a
        re-target), until it is back as near to ``k``'s ends as at the commit."""
        rem, others = float(self._remaining[k]), _others_nearest(self._remaining, k)
        if self._turned:
            return rem > self._at_commit[0]
        return rem > self._at_commit[0] and others < self._at_commit[1]

    def _repeat(self, key: np.ndarray) -> np.ndarray:
        return np.repeat(key[None], len(self.classes), axis=0)

    def _estimate(self) -> Estimate:
        clf = self.clf
        cal = clf.calibration_
        n = len(self.classes)
        n_kf = len(self._history)
        novelty = self._novelty(cal.nearest_ref)
        if self._history:
            errors = self._theta / self._norm if self._norm > 0 else np.zeros(n)
            motion = self._theta_mot / self._norm if self._norm > 0 else np.zeros(n)
            logits = cal.logits(
                errors, motion, self._near, self._aligned, self._bag, n_kf, clf.decision, novelty
            )
            logits -= logits.max()
            proba = np.exp(logits)
            proba /= proba.sum()
            total = self._theta.sum()
            denom = n * total - total
            belief = (total - self._theta) / denom if denom > 0 else np.full(n, 1.0 / n)
        else:
            errors = np.zeros(n)
            motion = np.zeros(n)
            proba = np.full(n, 1.0 / n)
            belief = np.full(n, 1.0 / n)
        k = int(np.argmax(proba))
        label = self.classes[k]
        conf = float(proba[k])
        above = novelty > cal.novelty_threshold and n_kf >= 2 * clf.horizon
        if n_kf != self._novel_kf:  # count consecutive keyframes above xi
            self._novel_kf = n_kf
            self._novel_run = self._novel_run + 1 if above else 0
        unknown = bool(above and self._novel_run >= 2)
        # Commit rule with a latch.
        typical = bool(cal.typical(errors[None], self._near[None], np.array([k]))[0])
        reached = bool(cal.reached(self._remaining[None], np.array([k]))[0])
        above_t = conf >= cal.commit_threshold
        if above_t and typical and reached and n_kf >= clf.commit_min_keyframes and not unknown:
            prev = self._est.label if hasattr(self, "_est") else None
            self._stable = self._stable + 1 if prev == label else 1
        else:
            self._stable = 0
        if self._committed is not None and label != self._committed:
            self._committed = None
        if self._committed is None and self._stable >= clf.commit_keyframes and not unknown:
            self._committed = label
            self._at_commit = (float(self._remaining[k]), _others_nearest(self._remaining, k))
            self._turned = False
        elif self._committed is not None:
            self._turned = self._turned_away(k)
        decided = self._committed is not None and not self._turned
        reason = (
            ""
            if decided
            else "unknown"
            if unknown
            else "threshold"
            if not above_t
            else "novelty gate"
            if not typical
            else "reach"
            if not reached
            else "consecutive keyframes"
        )
        length = clf.path_length_.get(label, 0.0)
        progress = float(np.clip(self._kf.path_length / length, 0.0, 1.0)) if length > 0 else 0.0
        return Estimate(
            proba=proba,
            belief=belief,
            errors=errors,
            motion_errors=motion,
            nearest=self._near.copy(),
            label=label,
            confidence=conf,
            decided=decided,
            novelty=novelty,
            unknown=unknown,
            progress=progress,
            n_samples=self._n,
            n_keyframes=n_kf,
            aligned=self._aligned.copy(),
            reason=reason,
            remaining=self._remaining.copy(),
        )

    def _novelty(self, ref: float) -> float:
        """Eq. 7.2, ``theta * delta``: the squared distance of the keyframe to the closest hard
        location of any task over its reference (``theta``: an address far from everything the
        memories hold is new, Sect. 5.2), times its tendency, the mean over the last ``h``
        keyframes over the mean over all (``delta``, clipped to [0.5, 2])."""
        seen = self._nearest_seen
        if not seen:
            return 0.0
        h = self.clf.horizon
        mean = float(np.mean(seen))
        delta = float(np.clip(np.mean(seen[-h:]) / mean, 0.5, 2.0)) if mean > 0 else 1.0
        return float(seen[-1] / ref * delta)


def _episode_ends(episodes: Episodes, n_features: int) -> tuple[np.ndarray, np.ndarray]:
    """The last keyframe of every learnt sequence, (n_episodes, n_features), and its task."""
    if not len(episodes.refs):
        return np.zeros((0, n_features)), np.zeros(0, dtype=int)
    last = np.append(episodes.ref_episode[1:] != episodes.ref_episode[:-1], True)
    return episodes.refs[last, :n_features], episodes.ref_class[last]


def _others_nearest(remaining: np.ndarray, k: int) -> float:
    """The least ``remaining`` of the tasks other than ``k`` (``inf`` with one task)."""
    others = np.delete(remaining, k)
    return float(others.min()) if len(others) else np.inf


def _with_samples(est: Estimate, n: int) -> Estimate:
    return replace(est, n_samples=n)
