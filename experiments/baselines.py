"""Baselines of the intention evaluation: 1-NN DTW and 1-NN Euclidean on prefixes.

Both see the prefix the multi-SDM sees and nothing of the test trajectory's length; features are
standardised on the training set. Their commit rule is the early-classification literature's
confidence threshold, ``1 - d_best / d_other >= tau``, and their probabilities a softmax of the
log distance to each class' nearest series, ``p_c ∝ d_c^-beta``; ``tau`` (maximum harmonic mean
of accuracy and 1 - earliness) and ``beta`` (minimum log loss) by leave-one-out on training data.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from telesdm.errors import ConfigError

__all__ = ["NearestDTW", "NearestEuclid", "NearestPrefix", "harmonic_mean"]

FRACTIONS = np.linspace(0.05, 1.0, 20)


def harmonic_mean(accuracy: float, earliness: float) -> float:
    """HM of accuracy and ``1 - earliness`` (0 when both are 0)."""
    a, b = accuracy, 1.0 - earliness
    return 0.0 if a + b <= 0 else 2 * a * b / (a + b)


def _resample(x: np.ndarray, n: int) -> np.ndarray:
    t = np.linspace(0.0, len(x) - 1.0, n)
    i = np.arange(len(x))
    return np.stack([np.interp(t, i, x[:, k]) for k in range(x.shape[1])], axis=1)


def _prefix(x: np.ndarray, frac: float) -> np.ndarray:
    return x[: max(2, round(frac * len(x)))]


class NearestPrefix:
    """1-NN on prefixes: what :class:`NearestDTW` and :class:`NearestEuclid` share (``fit``,
    the leave-one-out ``tau_`` and ``beta_``, ``decide``, ``proba``); a subclass gives the
    distances."""

    def __init__(self, stride: int | None = None) -> None:
        self.stride = stride

    def fit(self, X: Sequence[np.ndarray], y: Sequence[str]) -> NearestPrefix:
        data = np.concatenate(X)
        self.mean_ = data.mean(axis=0)
        self.std_ = np.where(data.std(axis=0) > 1e-12, data.std(axis=0), 1.0)
        med = float(np.median([len(x) for x in X]))
        self.stride_ = self.stride or max(1, round(med / 40))
        self.X_ = [self._prep(x) for x in X]
        self.y_ = np.asarray(y)
        self.classes_ = np.array(sorted(set(self.y_)))
        loo = [self.distance_curve(x, skip=i) for i, x in enumerate(X)]
        self.tau_ = self._choose_tau([[self.decide(d) for d in row] for row in loo])
        self.beta_ = self._choose_beta(loo)
        return self

    def _prep(self, x: np.ndarray) -> np.ndarray:
        z = (np.asarray(x, dtype=float) - self.mean_) / self.std_
        return np.ascontiguousarray(z[:: self.stride_] if len(z) > 2 * self.stride_ else z)

    def _distances(self, prefix: np.ndarray, skip: int | None = None) -> np.ndarray:
        raise NotImplementedError

    def decide(self, d: np.ndarray) -> tuple[str, float]:
        """``(label, confidence)`` from the distances ``d`` (n_train,) to the training series."""
        best = int(np.argmin(d))
        label = self.y_[best]
        other = d[self.y_ != label]
        conf = 1.0 - d[best] / other.min() if len(other) and other.min() > 0 else 1.0
        return str(label), float(conf)

    def curve(self, x: np.ndarray, skip: int | None = None) -> list[tuple[str, float]]:
        """``(label, confidence)`` at every fraction of :data:`FRACTIONS`."""
        return [self.decide(d) for d in self.distance_curve(x, skip)]

    def distance_curve(self, x: np.ndarray, skip: int | None = None) -> list[np.ndarray]:
        """Distances (n_train,) of the prefix at every fraction of :data:`FRACTIONS`."""
        return [self._distances(_prefix(x, f), skip) for f in FRACTIONS]

    def proba(self, d: np.ndarray) -> np.ndarray:
        """Class probabilities (n_classes,) from the distances ``d`` (n_train,): a softmax of
        ``-beta_ log d_c`` over the distance ``d_c`` to each class' nearest training series."""
        return _softmax_log(self._class_min(d[None])[0], self.beta_)

    def _class_min(self, d: np.ndarray) -> np.ndarray:
        """(n, n_classes) nearest distance per class from (n, n_train) distances."""
        return np.stack([d[:, self.y_ == c].min(axis=1) for c in self.classes_], axis=1)

    def _choose_beta(self, loo: list[list[np.ndarray]]) -> float:
        d = self._class_min(np.array([v for row in loo for v in row]))  # (n * n_frac, n_cls)
        truth = np.repeat(
            [int(np.flatnonzero(self.classes_ == t)[0]) for t in self.y_], len(FRACTIONS)
        )
        best, best_loss = 1.0, np.inf
        for beta in np.geomspace(0.25, 64.0, 25):
            p = _softmax_log(d, float(beta))
            loss = -float(np.mean(np.log(np.maximum(p[np.arange(len(p)), truth], 1e-12))))
            if loss < best_loss:
                best, best_loss = float(beta), loss
        return best

    def predict_prefix(self, x: np.ndarray, frac: float) -> str:
        """The 1-NN label of the prefix of ``x`` covering ``frac`` of it."""
        return self.decide(self._distances(_prefix(x, frac)))[0]

    def _choose_tau(self, curves: list[list[tuple[str, float]]]) -> float:
        best_tau, best_hm = 0.5, -1.0
        for tau in np.linspace(0.0, 0.95, 20):
            acc, earl = commit_stats(curves, list(self.y_), float(tau))
            hm = harmonic_mean(acc, earl)
            if hm > best_hm:
                best_tau, best_hm = float(tau), hm
        return best_tau


def _softmax_log(d: np.ndarray, beta: float) -> np.ndarray:
    """Softmax of ``-beta log d`` along the last axis (``d`` of shape (..., n_classes), > 0 or
    inf): the inverse distances raised to ``beta``, normalised."""
    finite = np.isfinite(d)
    scale = float(np.median(d[finite & (d > 0)])) if np.any(finite & (d > 0)) else 1.0
    logits = -beta * np.log(np.where(finite, d, np.inf) / scale + 1e-9)
    logits -= logits.max(axis=-1, keepdims=True)
    p = np.exp(logits)
    return p / p.sum(axis=-1, keepdims=True)


def commit_stats(
    curves: list[list[tuple[str, float]]], y: Sequence[str], tau: float
) -> tuple[float, float]:
    """Accuracy and earliness of the confidence-threshold rule over :data:`FRACTIONS`."""
    right, earl = 0, []
    for curve, label in zip(curves, y, strict=True):
        j = next((i for i, (_, c) in enumerate(curve) if c >= tau), len(curve) - 1)
        right += curve[j][0] == label
        earl.append(FRACTIONS[j])
    return right / len(y), float(np.mean(earl))


class NearestDTW(NearestPrefix):
    """1-NN multivariate DTW on the prefix, open end on the training side.

    ``dtaidistance``'s ``dtw_ndim`` (squared Euclidean inner distance) with the ``psi``
    relaxation on the training side, so a prefix matches the beginning of a training trajectory.
    """

    def _distances(self, prefix: np.ndarray, skip: int | None = None) -> np.ndarray:
        dtw_ndim = _dtw_ndim()
        q = self._prep(prefix) if prefix.shape[1] == self.mean_.shape[0] else prefix
        out = np.empty(len(self.X_))
        for i, s in enumerate(self.X_):
            if i == skip:
                out[i] = np.inf
                continue
            out[i] = dtw_ndim.distance_fast(q, s, psi=(0, 0, 0, len(s)))
        return out

    def distance_curve(self, x: np.ndarray, skip: int | None = None) -> list[np.ndarray]:
        """What :meth:`NearestPrefix.distance_curve` gives, all prefixes in one call of the
        compiled kernel. The training series are padded to one length by repeating their last
        sample: an open end in the padding costs at least as much as one at the series' end,
        so the distances are those of the open end at each series' own length."""
        if not hasattr(self, "padded_"):  # the kernel's open end must not pass a series' end
            longest = max(len(s) for s in self.X_)
            self.padded_ = [
                np.ascontiguousarray(np.concatenate([s, np.repeat(s[-1:], longest - len(s), 0)]))
                for s in self.X_
            ]
        queries = [self._prep(_prefix(x, f)) for f in FRACTIONS]
        series = queries + self.padded_
        n = len(queries)
        m = _dtw_ndim().distance_matrix_fast(
            series,
            block=((0, n), (n, len(series))),
            psi=(0, 0, 0, len(self.padded_[0])),
            parallel=False,
        )
        d = np.array(m[:n, n:], dtype=float)  # (n_fractions, n_train)
        if skip is not None:
            d[:, skip] = np.inf
        return list(d)


def _dtw_ndim() -> Any:
    try:
        from dtaidistance import dtw_ndim  # optional: telesdm[eval] or [bench]
    except ImportError as exc:
        raise ConfigError(
            "baseline", "dtw", "1-NN DTW needs dtaidistance: pip install 'telesdm[eval]'"
        ) from exc
    # Its matrix kernel logs two INFO lines per call: thousands per evaluation.
    logging.getLogger("be.kuleuven.dtai.distance").setLevel(logging.WARNING)
    return dtw_ndim


class NearestEuclid(NearestPrefix):
    """1-NN Euclidean distance on prefixes resampled to ``n_points``.

    The test prefix is compared with every training trajectory's prefixes at 5 %, 10 %, ...,
    100 %, all resampled to ``n_points`` samples.
    """

    def __init__(self, n_points: int = 20) -> None:
        super().__init__(stride=1)
        self.n_points = n_points

    def fit(self, X: Sequence[np.ndarray], y: Sequence[str]) -> NearestEuclid:
        super().fit(X, y)
        return self

    def _bank(self) -> np.ndarray:
        if not hasattr(self, "bank_"):
            self.bank_ = np.stack(
                [
                    np.stack([_resample(_prefix(s, f), self.n_points) for f in FRACTIONS])
                    for s in self.X_
                ]
            )  # (n_train, n_fractions, n_points, n_features)
        return self.bank_

    def _distances(self, prefix: np.ndarray, skip: int | None = None) -> np.ndarray:
        q = _resample(self._prep(prefix), self.n_points)
        d = np.sqrt(np.sum((self._bank() - q) ** 2, axis=(2, 3))).min(axis=1)  # (n_train,)
        if skip is not None:
            d[skip] = np.inf
        return d
