"""Online intention tracking: Algorithm 3 of the thesis, one sample at a time.

An :class:`IntentTracker` follows one trajectory. Whenever a sample completes a keyframe
(:mod:`telesdm.intent.features`) it is compared with what each task's SDM predicted for it, and
every ``h`` keyframes each SDM predicts the next ``h`` (Algorithm 2). The index-weighted squared
errors (Eq. 7.1) give the :class:`Estimate`: calibrated probabilities, the belief (Eq. 8.5), the
commit rule (``decided``) and the novelty (Eq. 7.2, ``unknown``); ``docs/intention.md`` has the
equations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from telesdm.intent.errors import IntentInputError
from telesdm.intent.features import Keyframer

if TYPE_CHECKING:
    from telesdm.intent.classifier import MultiSDMClassifier

__all__ = ["Estimate", "IntentTracker", "Trace"]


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
            keyframe on, while the motion is typical of the label's memory (the novelty gate,
            :class:`~telesdm.intent.calibration.Calibration`) and never while ``unknown``;
            once decided it stays decided while the label holds.
        novelty: Eq. 7.2 quantity; higher = less like any learnt task.
        unknown: ``novelty`` exceeds the calibrated threshold.
        progress: Path length so far over the learnt path length of ``label``, 0..1.
        n_samples: Samples seen.
        n_keyframes: Keyframes seen.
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
        self._last_err_done: np.ndarray | None = None
        self._kf = Keyframer(clf.step_, clf.alpha_, self._err_w, clf.blocks_.columns)
        self._history: list[np.ndarray] = []
        n = len(self.classes)
        self._theta = np.zeros(n)  # Eq. 7.1 numerator per class (absolute error)
        self._theta_mot = np.zeros(n)  # the same for the error of the predicted motion
        self._pred_origin = np.zeros((n, clf.n_features_in_))
        self._novel_run = 0
        self._novel_kf = -1
        self._near = np.zeros(n)  # squared distance of the keyframe to each task's locations
        self._norm = 0.0  # sum of interval weights over compared keyframes
        self._last_err = np.zeros(n)  # error sum of the latest interval
        self._last_cnt = 0
        self._q = 0  # index of the current interval
        self._pred: np.ndarray | None = None  # (n_classes, h, n_features) predictions of interval q
        self._pred_start = 0
        self._n = 0
        self._stable = 0
        self._committed: str | None = None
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
        key = self._kf.push(self.clf.scaler_.transform(x))
        if key is None:
            self._est = _with_samples(self._est, self._n)
            return self._est
        self._on_keyframe(key)
        self._est = self._estimate()
        return self._est

    # ------------------------------------------------------------------------------------------

    def _on_keyframe(self, key: np.ndarray) -> None:
        j = len(self._history)
        self._history.append(key)
        self._near = self.clf._nearest(key, self._block_w)
        h = self.clf.horizon
        if self._pred is not None and 0 < j - self._pred_start <= h:
            p = self._pred[:, j - self._pred_start - 1, :]  # (n_classes, n_features)
            err = np.sum(((p - key) * self._err_w) ** 2, axis=1)  # (n_classes,)
            moved = key - self._history[self._pred_start]  # observed motion since the trigger
            mot = np.sum(((p - self._pred_origin - moved) * self._err_w) ** 2, axis=1)
            self._theta += self._q * err
            self._theta_mot += self._q * mot
            self._norm += self._q
            self._last_err += err
            self._last_cnt += 1
        if j % h == 0:
            self._q += 1
            hist = np.asarray(self._history)
            self._pred = self.clf._predict_ahead(hist, h, self._block_w)
            # Where each memory would have put the trigger itself (its prediction from the
            # keyframe before): the origin of its predicted motion.
            self._pred_origin = (
                self.clf._predict_ahead(hist[:-1], 1, self._block_w)[:, 0, :] if j else hist[-1:]
            )
            self._pred_start = j
            if self._last_cnt:
                self._last_err_done = self._last_err / self._last_cnt
            self._last_err = np.zeros(len(self.classes))
            self._last_cnt = 0

    def _estimate(self) -> Estimate:
        clf = self.clf
        cal = clf.calibration_
        n = len(self.classes)
        if self._history:
            errors = self._theta / self._norm if self._norm > 0 else np.zeros(n)
            motion = self._theta_mot / self._norm if self._norm > 0 else np.zeros(n)
            logits = cal.logits(errors, motion, self._near)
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
        novelty = 0.0
        if self._norm > 0:
            theta = errors[k] / cal.error_ref
            recent = self._last_err / self._last_cnt if self._last_cnt else None
            if recent is None:
                recent = self._last_err_done if self._last_err_done is not None else errors
            delta = float(np.clip(recent[k] / max(errors[k], 1e-12), 0.5, 2.0))
            novelty = float(theta * delta)
        n_kf = len(self._history)
        above = novelty > cal.novelty_threshold and n_kf >= 2 * clf.horizon
        if n_kf != self._novel_kf:  # count consecutive keyframes above xi
            self._novel_kf = n_kf
            self._novel_run = self._novel_run + 1 if above else 0
        unknown = bool(above and self._novel_run >= 2)
        # Commit rule with a latch.
        typical = bool(cal.typical(errors[None], self._near[None], np.array([k]))[0])
        evidence = n_kf >= clf.commit_min_keyframes
        if conf >= cal.commit_threshold and typical and evidence:
            prev = self._est.label if hasattr(self, "_est") else None
            self._stable = self._stable + 1 if prev == label else 1
        else:
            self._stable = 0
        if self._committed is not None and label != self._committed:
            self._committed = None
        if self._committed is None and self._stable >= clf.commit_keyframes and not unknown:
            self._committed = label
        decided = self._committed is not None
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
        )


def _with_samples(est: Estimate, n: int) -> Estimate:
    return Estimate(
        proba=est.proba,
        belief=est.belief,
        errors=est.errors,
        motion_errors=est.motion_errors,
        nearest=est.nearest,
        label=est.label,
        confidence=est.confidence,
        decided=est.decided,
        novelty=est.novelty,
        unknown=est.unknown,
        progress=est.progress,
        n_samples=n,
        n_keyframes=est.n_keyframes,
    )
