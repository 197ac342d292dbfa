"""Feature handling for the multi-SDM classifier: modality blocks, scaling and keyframes.

A trajectory, an array of shape (n_steps, n_features) in its own units (rad, m, N, ...), is
split into weighted modality blocks (:class:`Blocks`, Sect. 8.2.3), standardised per feature
with scales learnt from the training data (:class:`Scaler`; angles wrapped onto one turn; each
sample optionally followed by its recent motion, :func:`embed`), and
low-pass filtered and resampled by arc length into keyframes (:class:`Keyframer`): keyframes make
the memories indifferent to the operator's speed and pauses, and the horizon ``h`` of
Algorithms 2 and 3 counts them. ``docs/intention.md`` explains each step.
"""

from __future__ import annotations

import collections
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from telesdm.intent.errors import IntentInputError

__all__ = [
    "Blocks",
    "Keyframer",
    "ScaledStream",
    "Scaler",
    "block_path_lengths",
    "embed",
    "keyframes",
    "wrap_centers",
]


@dataclass(frozen=True)
class Blocks:
    """Modality blocks: names, their columns and weights.

    Attributes:
        names: Block names, e.g. ``("joints", "force")``.
        columns: One tuple of column indices per block; together they cover every column once.
        weights: One non-negative weight per block (Sect. 8.2.3's weighting factor).
    """

    names: tuple[str, ...]
    columns: tuple[tuple[int, ...], ...]
    weights: tuple[float, ...]

    @classmethod
    def from_spec(
        cls,
        blocks: Mapping[str, Sequence[int]] | None,
        weights: Mapping[str, float] | None,
        n_features: int,
    ) -> Blocks:
        """Build from a mapping ``name -> columns`` (``None``: one block ``"all"``)."""
        if blocks is None:
            blocks = {"all": tuple(range(n_features))}
        names = tuple(blocks)
        cols = tuple(tuple(int(c) for c in blocks[n]) for n in names)
        flat = sorted(c for group in cols for c in group)
        if flat != list(range(n_features)):
            raise IntentInputError(
                "blocks", f"columns {flat} must cover 0..{n_features - 1} exactly once"
            )
        weights = dict(weights or {})
        unknown = set(weights) - set(names)
        if unknown:
            raise IntentInputError("weights", f"unknown blocks {sorted(unknown)}; have {names}")
        w = tuple(float(weights.get(n, 1.0)) for n in names)
        if any(not np.isfinite(x) or x < 0 for x in w) or not any(x > 0 for x in w):
            raise IntentInputError("weights", f"{w}: must be finite, >= 0, not all 0")
        return cls(names, cols, w)

    def with_motion(self, n_features: int) -> Blocks:
        """The same blocks over features followed by their motion (:func:`embed`): column
        ``c`` of a block brings column ``n_features + c`` along."""
        cols = tuple(c + tuple(n_features + i for i in c) for c in self.columns)
        return Blocks(self.names, cols, self.weights)

    def feature_weights(self, mask: Sequence[str] | None = None) -> np.ndarray:
        """Per-column block weights, array of shape (n_features,), zero for blocks not in
        ``mask`` (``None``: every block). Scaled features already carry 1/sqrt(block width)."""
        if mask is not None:
            unknown = set(mask) - set(self.names)
            if unknown:
                raise IntentInputError(
                    "mask", f"unknown blocks {sorted(unknown)}; have {self.names}"
                )
        n = sum(len(c) for c in self.columns)
        out = np.zeros(n)
        for name, cols, w in zip(self.names, self.columns, self.weights, strict=True):
            if mask is None or name in mask:
                out[list(cols)] = w
        return out


@dataclass(frozen=True)
class Scaler:
    """Per-feature standardisation learnt from training trajectories.

    Angles (``periodic`` columns, rad) are first wrapped onto one turn around ``wrap_center``:
    a revolute joint at ``q`` and at ``q + 2 pi`` puts the arm in the same pose, and without the
    wrap two demonstrations ending in the same pose on different windings of a joint look
    unrelated. The cut of the turn lies in the widest arc that no training sample visits, so
    training trajectories are never cut (see :func:`wrap_centers`).

    Attributes:
        center: Mean of every feature, array of shape (n_features,).
        scale: Standard deviation (floored), array of shape (n_features,).
        block_scale: ``1 / sqrt(block width)`` per column, array of shape (n_features,).
        periodic: Columns that are angles in rad (period 2 pi).
        wrap_center: Centre of the turn each periodic column is wrapped onto, array of shape
            (len(periodic),).
        lag: Samples over which the motion columns are taken (0: none; see :func:`embed`).

    Example:
        >>> import numpy as np
        >>> blocks = Blocks.from_spec(None, None, n_features=2)
        >>> scaler = Scaler.fit([np.array([[0.0, 0.0], [2.0, 4.0]])], blocks)
        >>> scaler.transform(np.array([[1.0, 2.0]])).round(3).tolist()
        [[0.0, 0.0]]
    """

    center: np.ndarray
    scale: np.ndarray
    block_scale: np.ndarray
    periodic: tuple[int, ...] = ()
    wrap_center: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lag: int = 0

    @classmethod
    def fit(
        cls,
        X: Sequence[np.ndarray],
        blocks: Blocks,
        y: Sequence[str] | None = None,
        periodic: Sequence[int] = (),
        lag: int = 0,
        velocity: float = 1.0,
    ) -> Scaler:
        """Learn centre and scale from trajectories of shape (n_steps_i, n_features).

        With labels ``y`` the scale also carries each feature's relevance: the square root of
        its Fisher ratio (between-task over within-task variance, averaged over 20 points of
        the time-normalised trajectories), relative to the block's mean and clipped to
        [0.2, 2]. A joint that every task uses alike (the tool roll when touching a sphere)
        then counts less than one that tells the tasks apart.

        Args:
            X: Training trajectories.
            blocks: The modality blocks.
            y: Task labels (for the relevance weights), or ``None``.
            periodic: Columns that are angles in rad, wrapped onto one turn first.
            lag: With ``lag >= 1`` every sample is followed by its motion over the last
                ``lag`` samples, ``x_t - x_{t-lag}`` (see :func:`embed`); ``blocks`` must then
                cover those columns too (:meth:`Blocks.with_motion`).
            velocity: Weight of the motion columns against the states (with ``lag``).
        """
        periodic = tuple(int(c) for c in periodic)
        n = np.asarray(X[0]).shape[1]
        if any(not 0 <= c < n for c in periodic) or len(set(periodic)) != len(periodic):
            raise IntentInputError(
                "periodic", f"{periodic}: columns must be distinct, in 0..{n - 1}"
            )
        data = np.concatenate([np.asarray(x, dtype=float) for x in X], axis=0)
        centers = wrap_centers(data[:, list(periodic)])
        X = [embed(_wrap(np.asarray(x, dtype=float), periodic, centers), lag) for x in X]
        data = np.concatenate(X, axis=0)
        center = data.mean(axis=0)
        scale = data.std(axis=0)
        floor = max(1e-9, 1e-6 * float(scale.max(initial=0.0)))
        scale = np.where(scale > floor, scale, 1.0)  # constant columns: leave them unscaled
        if y is not None and len(set(y)) >= 2:
            scale = scale / _relevance(X, y, blocks)
        if lag:
            scale[n:] /= max(float(velocity), 1e-12)
        block_scale = np.zeros(data.shape[1])
        for cols in blocks.columns:
            block_scale[list(cols)] = 1.0 / np.sqrt(len(cols))
        return cls(center, scale, block_scale, periodic, centers, int(lag))

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Scaled features of a trajectory (n_steps, n) or, without ``lag``, of one sample
        (n,): ``(embed(wrap(x)) - center) / scale / sqrt(block width)``, of width ``2 n``
        with ``lag`` (one sample at a time: :meth:`stream`), else ``n``."""
        x = _wrap(np.asarray(x, dtype=float), self.periodic, self.wrap_center)
        if self.lag:
            if x.ndim != 2:
                raise IntentInputError("x", "a scaler with motion columns reads trajectories")
            x = embed(x, self.lag)
        return (x - self.center) / self.scale * self.block_scale

    def stream(self) -> ScaledStream:
        """A transform of one sample at a time that remembers the last ``lag`` samples."""
        return ScaledStream(self)

    def inverse(self, z: np.ndarray, like: np.ndarray | None = None) -> np.ndarray:
        """Back to the caller's units: the inverse of :meth:`transform`.

        Args:
            z: Scaled features, array of shape (n_steps, n_features).
            like: A sample in the caller's units, shape (n_features,): periodic columns are
                then unwrapped into a continuous path that starts on the winding of ``like``
                (so a completion continues from where the joints actually are). ``None``:
                periodic columns stay on the wrapped turn.
        """
        n = len(self.center) // 2 if self.lag else len(self.center)
        z = np.asarray(z, dtype=float)[..., :n]  # the states; the motion columns follow them
        x = z / self.block_scale[:n] * self.scale[:n] + self.center[:n]
        if like is None or not self.periodic:
            return x
        cols = list(self.periodic)
        ref = np.asarray(like, dtype=float)[cols]
        path = np.concatenate([ref[None], x[:, cols]], axis=0)
        x[:, cols] = np.unwrap(path, axis=0)[1:]
        return x


class ScaledStream:
    """:meth:`Scaler.transform` one sample at a time (see :meth:`Scaler.stream`): the motion
    columns need the sample ``lag`` steps back, before the first sample the first one.

    Args:
        scaler: The fitted scaler.
    """

    def __init__(self, scaler: Scaler) -> None:
        self.scaler = scaler
        self._past: collections.deque[np.ndarray] = collections.deque(maxlen=scaler.lag + 1)

    def push(self, x: np.ndarray) -> np.ndarray:
        """Scaled features of the next sample (n,), shape (n,) or (2 n,) with ``lag``."""
        sc = self.scaler
        w = _wrap(np.asarray(x, dtype=float), sc.periodic, sc.wrap_center)
        if sc.lag:
            self._past.append(w)
            w = np.concatenate([w, w - self._past[0]])
        return (w - sc.center) / sc.scale * sc.block_scale


def embed(x: np.ndarray, lag: int) -> np.ndarray:
    """Each sample of a trajectory (n_steps, n) followed by its motion over ``lag`` samples,
    ``x_t - x_{t-lag}`` (``x_0`` before the start), shape (n_steps, 2 n); ``x`` itself when
    ``lag`` is 0. A state alone does not tell where a one-dimensional signal goes next (it
    passes every level going up and going down); with its motion it does (a delay embedding).

    >>> embed(np.array([[0.0], [1.0], [3.0]]), 1).tolist()
    [[0.0, 0.0], [1.0, 1.0], [3.0, 2.0]]
    """
    if not lag:
        return x
    past = np.concatenate([np.repeat(x[:1], lag, axis=0), x], axis=0)[: len(x)]
    return np.concatenate([x, x - past], axis=1)


def wrap_centers(angles: np.ndarray) -> np.ndarray:
    """Centre of the turn to wrap each column of angles onto, shape (n_columns,).

    The turn's cut (centre + pi) is put in the middle of the widest arc that no sample visits,
    and the centre moved by whole turns next to the samples' median, so that data already on
    one turn is left as it is.

    Args:
        angles: Samples in rad, array of shape (n_samples, n_columns).
    """
    out = np.zeros(angles.shape[1])
    for j in range(angles.shape[1]):
        a = np.sort(np.mod(angles[:, j], 2 * np.pi))
        if a.size == 0:
            continue
        gaps = np.diff(np.concatenate([a, a[:1] + 2 * np.pi]))
        k = int(np.argmax(gaps))
        cut = a[k] + gaps[k] / 2.0
        center = cut - np.pi
        med = float(np.median(angles[:, j]))
        out[j] = center + 2 * np.pi * np.round((med - center) / (2 * np.pi))
    return out


def _wrap(x: np.ndarray, periodic: tuple[int, ...], centers: np.ndarray) -> np.ndarray:
    """``x`` with its periodic columns wrapped onto ``center +- pi``."""
    if not periodic:
        return x
    x = x.copy()
    cols = list(periodic)
    x[..., cols] = centers + np.mod(x[..., cols] - centers + np.pi, 2 * np.pi) - np.pi
    return x


def _relevance(X: Sequence[np.ndarray], y: Sequence[str], blocks: Blocks) -> np.ndarray:
    """Per-feature relevance weights in [0.2, 2] (see :meth:`Scaler.fit`), shape (n_features,)."""
    t = np.linspace(0.0, 1.0, 20)
    R = np.stack(
        [
            np.stack(
                [np.interp(t, np.linspace(0, 1, len(x)), x[:, j]) for j in range(x.shape[1])], 1
            )
            for x in X
        ]
    )  # (n_traj, 20, n_features)
    labels = np.asarray(y)
    classes = sorted(set(labels))
    means = np.stack([R[labels == c].mean(axis=0) for c in classes])  # (n_classes, 20, n_f)
    within = np.mean([R[labels == c].var(axis=0) for c in classes], axis=0)  # (20, n_f)
    between = means.var(axis=0)  # (20, n_f)
    ratio = np.mean(between / (within + 1e-3 * (between + within).mean() + 1e-12), axis=0)
    w = np.ones(R.shape[2])
    for cols in blocks.columns:
        c = list(cols)
        m = float(np.mean(ratio[c]))
        if m > 0:
            w[c] = np.clip(np.sqrt(ratio[c] / m), 0.2, 2.0)
    return w


class Keyframer:
    """Streaming low-pass filter and resampler (one per trajectory).

    By arc length (``stride == 0``): every modality block has its own keyframe step; a new
    keyframe is emitted as soon as any taking part block has moved by its step since the last
    keyframe, so masking a block leaves the keyframes of the other blocks as they were during
    training. By time (``stride >= 1``): every ``stride``-th filtered sample is a keyframe
    (signals whose meaning is in their rhythm, not their path: activity, gestures).

    Args:
        step: Keyframe step per block, array of shape (n_blocks,) (scaled units).
        alpha: EMA factor in (0, 1]; 1 = no filtering.
        weights: Per-column block weights, array of shape (n_features,) (zero for masked
            columns), as :meth:`Blocks.feature_weights`.
        columns: The columns of every block.
        stride: 0 = by arc length; ``k >= 1`` = every k-th sample.
    """

    def __init__(
        self,
        step: np.ndarray,
        alpha: float,
        weights: np.ndarray,
        columns: Sequence[Sequence[int]],
        stride: int = 0,
    ) -> None:
        self.stride = int(stride)
        self._count = 0
        self.step = np.asarray(step, dtype=float)
        self.alpha = float(alpha)
        self.weights = np.asarray(weights, dtype=float)
        n = len(self.weights)
        self._block = np.zeros(n, dtype=np.int64)  # block index of every column
        for b, cols in enumerate(columns):
            self._block[list(cols)] = b
        self._inv_step = np.where(self.step > 0, 1.0 / np.maximum(self.step, 1e-300), 0.0)
        self._y: np.ndarray | None = None
        self._last: np.ndarray | None = None
        self.path_length = 0.0

    def _ratio(self, delta: np.ndarray) -> tuple[float, float]:
        sq = (self.weights * delta) ** 2  # (n_features,)
        per_block = np.sqrt(np.bincount(self._block, sq, minlength=len(self.step)))
        return float(np.max(per_block * self._inv_step)), float(np.sqrt(sq.sum()))

    def push(self, z: np.ndarray) -> np.ndarray | None:
        """Feed one scaled sample (n_features,); return a keyframe (n_features,) or ``None``."""
        if self._y is None:
            self._y = z.copy()
            self._last = z.copy()
            return self._y.copy()
        self._y += self.alpha * (z - self._y)
        assert self._last is not None
        ratio, dist = self._ratio(self._y - self._last)
        self._count += 1
        if (self.stride and self._count % self.stride == 0) or (not self.stride and ratio >= 1.0):
            self.path_length += dist
            self._last = self._y.copy()
            return self._y.copy()
        return None

    @property
    def current(self) -> np.ndarray | None:
        """The filtered current sample (n_features,), or ``None`` before the first one."""
        return None if self._y is None else self._y.copy()


def keyframes(
    z: np.ndarray,
    step: np.ndarray,
    alpha: float,
    weights: np.ndarray,
    columns: Sequence[Sequence[int]],
    close: bool = True,
    stride: int = 0,
) -> np.ndarray:
    """Keyframes of a whole scaled trajectory, array of shape (n_keyframes, n_features).

    Args:
        z: Scaled trajectory, array of shape (n_steps, n_features).
        step, alpha, weights, columns, stride: As :class:`Keyframer`.
        close: Let the filter settle on the last sample and end exactly there (the learnt end
            of the task; training uses it, online tracking does not). By time, the last
            sample is appended instead.
    """
    kf = Keyframer(step, alpha, weights, columns, stride)
    out = [k for k in (kf.push(row) for row in z) if k is not None]
    if close and stride:
        if len(z) > 1 and (len(z) - 1) % stride:
            out.append(np.asarray(kf.current))
        return np.asarray(out)
    if close:
        for _ in range(int(np.ceil(np.log(1e-3) / np.log(max(1e-9, 1.0 - alpha)))) + 1):
            k = kf.push(z[-1])
            if k is not None:
                out.append(k)
        last = np.asarray(z[-1], dtype=float)
        if kf._ratio(last - out[-1])[0] > 1e-3:
            out.append(last.copy())
        else:
            out[-1] = last.copy()
    return np.asarray(out)


def block_path_lengths(
    z: np.ndarray, weights: np.ndarray, columns: Sequence[Sequence[int]]
) -> np.ndarray:
    """Weighted arc length of each block of a scaled trajectory, shape (n_blocks,)."""
    d = np.diff(z, axis=0) * weights
    return np.array([float(np.sum(np.linalg.norm(d[:, list(c)], axis=1))) for c in columns])
