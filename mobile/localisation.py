"""Crossmodal room localisation by a multi-SDM (Sect. 8.2): one memory per room.

Every room's SDM learns the crossmodal vectors of Eq. 8.4 (laser ranges, then omni edge slices)
of its training visits. A trigger is read by every SDM with a partial cue (Sect. 8.2.3): the
laser portion, the vision portion, or both with modality weights; theta is the distance to what
an SDM recalls (Algorithm 1) and the beliefs are Eq. 8.5 (``combine="beliefs"``: the crossmodal
belief is the mean of the two unimodal ones). The radius comes from the data's noise (Sect. 6.2:
the mean distance between visits of one place). :class:`NearestNeighbourRooms` is the baseline
on the same features, weights and rule.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telesdm.errors import ConfigError, NotFittedError
from telesdm.memory.encoders import Encoder, Field
from telesdm.memory.sdm import SDM
from telesdm.memory.spaces import BinarySpace, RealSpace

__all__ = [
    "CUES",
    "MultiSDMLocaliser",
    "NearestNeighbourRooms",
    "balanced_vision_weight",
    "belief",
    "cue_weights",
    "noise_level",
]

Cue = Literal["laser", "vision", "crossmodal"]
CUES: tuple[Cue, ...] = ("laser", "vision", "crossmodal")
Combine = Literal["vector", "beliefs"]


def belief(theta: ArrayLike) -> NDArray[np.float64]:
    """Eq. 8.5: ``Psi_i = (sum_j theta_j - theta_i) / sum_k (sum_j theta_j - theta_k)``.

    Args:
        theta: Errors of the l SDMs, shape (l,) or (n, l); smaller is better.

    Returns:
        Beliefs of the same shape, each row summing to 1 (uniform if every error is 0).

    >>> belief([1.0, 3.0]).tolist()
    [0.75, 0.25]
    """
    t = np.asarray(theta, dtype=np.float64)
    total = t.sum(axis=-1, keepdims=True)
    num = total - t
    den = num.sum(axis=-1, keepdims=True)
    uniform = np.full_like(t, 1.0 / t.shape[-1])
    return np.divide(num, den, out=uniform, where=den > 0)


def balanced_vision_weight(blocks: Mapping[str, slice]) -> float:
    """The vision weight at which neither modality dominates by length.

    Each modality is scaled to unit spread, so a portion's share of the squared distance grows
    with its number of dimensions; weighting vision by ``n_laser / n_vision`` (722 / 36 = 20.06)
    gives both portions the same total spread (the thesis' "20 times", Sect. 8.2.3).

    >>> balanced_vision_weight({"laser": slice(0, 722), "vision": slice(722, 758)})
    20.055555555555557
    """
    n = {k: sl.stop - sl.start for k, sl in blocks.items()}
    return n["laser"] / n["vision"]


def cue_weights(
    blocks: Mapping[str, slice],
    n_features: int,
    cue: Cue,
    vision_weight: float,
    *,
    spread: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Per-dimension weights of a (partial) cue.

    The laser portion has weight 1 per dimension, the vision portion ``vision_weight``; a
    unimodal cue zeroes the other portion. With ``spread`` (per-dimension variance of the
    scaled training vectors) a partial cue is rescaled so that its expected squared distance
    equals the crossmodal cue's: one activation radius then means the same for every cue.

    Args:
        blocks: ``{"laser": slice, "vision": slice}`` (:func:`~telesdm.mobile.visits.modality_blocks`).
        n_features: Length of the crossmodal vector.
        cue: ``"laser"``, ``"vision"`` or ``"crossmodal"``.
        vision_weight: Weight of the vision portion (the thesis: 60).
        spread: Optional per-dimension variance, shape (n_features,).

    Returns:
        Array of shape (n_features,).
    """
    if cue not in CUES:
        raise ConfigError("cue", cue, f"expected one of {list(CUES)}")
    full = np.zeros(n_features)
    full[blocks["laser"]] = 1.0
    full[blocks["vision"]] = vision_weight
    w = full.copy()
    if cue == "laser":
        w[blocks["vision"]] = 0.0
    elif cue == "vision":
        w[blocks["laser"]] = 0.0
    if spread is not None and cue != "crossmodal" and np.any(w > 0):
        w *= float(np.dot(full, spread) / np.dot(w, spread))
    return w


class _RoomModel:
    """What both localisers share: the classes, the per-modality scale, the cue weights and
    the crossmodal rule: ``"vector"`` reads the weighted crossmodal vector (Sect. 8.2.3),
    ``"beliefs"`` averages the Eq. 8.5 beliefs of the two unimodal cues (each modality's
    errors normalised by their own sum, so neither dominates by length or unit)."""

    def __init__(
        self, blocks: Mapping[str, slice], vision_weight: float, combine: Combine = "vector"
    ) -> None:
        if not vision_weight >= 0:
            raise ConfigError("vision_weight", vision_weight, "must be >= 0")
        if combine not in ("vector", "beliefs"):
            raise ConfigError("combine", combine, "expected vector or beliefs")
        self.blocks = dict(blocks)
        self.vision_weight = float(vision_weight)
        self.combine = combine

    def _fit_scale(self, X: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray]:
        X = np.asarray(X, dtype=np.float64)
        y = np.asarray(y)
        if X.ndim != 2 or len(X) != len(y) or len(X) == 0:
            raise ConfigError(
                "X", np.shape(X), f"expected (n_visits, n_features) with {len(y)} rows"
            )
        self.classes_ = np.unique(y)
        self.n_features_in_ = X.shape[1]
        scale = np.ones(X.shape[1])
        for sl in self.blocks.values():  # one scalar per modality: metres and pixel counts
            scale[sl] = max(float(X[:, sl].std()), 1e-12)
        self.scale_ = scale
        Z = X / scale
        centred = np.concatenate([Z[y == c] - Z[y == c].mean(axis=0) for c in self.classes_])
        self.spread_ = np.maximum(centred.var(axis=0), 1e-12)  # within-room variance
        return Z, y

    def _check(self, X: ArrayLike) -> NDArray[np.float64]:
        if not hasattr(self, "classes_"):
            raise NotFittedError(f"{type(self).__name__} is not fitted: call fit(X, y) first")
        Z = np.asarray(X, dtype=np.float64)
        if Z.ndim == 1:
            Z = Z[None, :]
        if Z.shape[1] != self.n_features_in_:
            raise ConfigError("X", Z.shape, f"expected {self.n_features_in_} features")
        return Z / self.scale_

    def weights(self, cue: Cue) -> NDArray[np.float64]:
        """Per-dimension weights of ``cue`` over the scaled vector."""
        return cue_weights(
            self.blocks, self.n_features_in_, cue, self.vision_weight, spread=self.spread_
        )

    def theta(self, X: ArrayLike, cue: Cue = "crossmodal") -> NDArray[np.float64]:
        raise NotImplementedError

    def predict_proba(self, X: ArrayLike, cue: Cue = "crossmodal") -> NDArray[np.float64]:
        """Beliefs (Eq. 8.5), shape (n_visits, n_rooms), columns in ``classes_`` order.

        With ``combine="beliefs"`` the crossmodal cue's beliefs are the mean of the laser
        cue's and the vision cue's.
        """
        if cue == "crossmodal" and self.combine == "beliefs":
            return (belief(self.theta(X, "laser")) + belief(self.theta(X, "vision"))) / 2
        return belief(self.theta(X, cue))

    def predict(self, X: ArrayLike, cue: Cue = "crossmodal") -> NDArray:
        """The room of the smallest error, shape (n_visits,)."""
        proba = self.predict_proba(X, cue)  # checks that the model is fitted
        return self.classes_[np.argmax(proba, axis=1)]

    def score(self, X: ArrayLike, y: ArrayLike, cue: Cue = "crossmodal") -> float:
        """Share of visits put into the right room."""
        return float(np.mean(self.predict(X, cue) == np.asarray(y)))


class MultiSDMLocaliser(_RoomModel):
    """One SDM per room (see the module docstring).

    Args:
        blocks: Where the modalities lie in the vector (``laser``, ``vision``).
        vision_weight: Weight of the vision portion per dimension (laser: 1); the vectors are
            first scaled to unit spread per modality (:func:`balanced_vision_weight`: 20).
        combine: The crossmodal rule, ``"vector"`` or ``"beliefs"`` (see ``_RoomModel``).
        mode: ``"sum"``: every dimension in sum code (Sect. 5.2.1.3) with
            ``levels_per_std`` levels per unit of spread, Hamming distance (the L1 distance of
            the levels), Kanerva counters (a recall is the per-dimension median of the active
            visits); ``"arithmetic"``: real vectors, Euclidean distance, running means.
        radius: Activation and allocation radius in units of the noise level ``noise_``: the
            mean distance between two training visits of one room (the vectors of one place,
            Sect. 6.2, which sets the radius 20 % above it: the default 1.2). 0: every visit
            its own location and a recall is the nearest visit -- an L1 nearest neighbour.
        min_active: F of the dynamic allocation (Eq. 3.11).
        theta: ``"recall"`` (distance to the recalled vector) or ``"location"`` (to the
            closest hard location, Sect. 8.2.4 read literally).
        levels_per_std: Sum-code resolution.
        seed: Seed of the memories.
    """

    def __init__(
        self,
        blocks: Mapping[str, slice],
        *,
        vision_weight: float = 20.0,
        combine: Combine = "vector",
        mode: Literal["sum", "arithmetic"] = "sum",
        radius: float = 1.2,
        min_active: int = 1,
        theta: Literal["recall", "location"] = "recall",
        levels_per_std: int = 10,
        seed: int = 0,
    ) -> None:
        super().__init__(blocks, vision_weight, combine)
        if mode not in ("sum", "arithmetic"):
            raise ConfigError("mode", mode, "expected sum or arithmetic")
        if not radius >= 0:
            raise ConfigError("radius", radius, "must be >= 0")
        if theta not in ("recall", "location"):
            raise ConfigError("theta", theta, "expected recall or location")
        if levels_per_std < 1:
            raise ConfigError("levels_per_std", levels_per_std, "must be >= 1")
        self.mode = mode
        self.radius = float(radius)
        self.min_active = int(min_active)
        self.theta_mode = theta
        self.levels_per_std = int(levels_per_std)
        self.seed = int(seed)

    # -- the address space of the mode ------------------------------------------------------
    def _fit_code(self, Z: NDArray[np.float64]) -> None:
        if self.mode == "arithmetic":
            self.encoder_ = None
            return
        fields = []
        for sl in self.blocks.values():
            high = max(float(Z[:, sl].max()) * 1.1, 1e-6)
            levels = max(2, int(np.ceil(high * self.levels_per_std)) + 1)
            fields += [Field(f"x{i}", 0.0, high, levels) for i in range(sl.start, sl.stop)]
        self.encoder_ = Encoder(fields, code="sum")
        self._high = np.array([f.high for f in fields])

    def _codes(self, Z: NDArray[np.float64]) -> NDArray:
        """Addresses of shape (n, width): sum-code bits or the scaled reals."""
        if self.encoder_ is None:
            return Z
        return self.encoder_.encode_many(np.clip(Z, 0.0, self._high))

    def _address_weights(self, cue: Cue) -> NDArray[np.float64]:
        w = self.weights(cue)
        return w if self.encoder_ is None else self.encoder_.bit_weights(w)

    # -- fit / theta -------------------------------------------------------------------------
    def fit(self, X: ArrayLike, y: ArrayLike) -> MultiSDMLocaliser:
        """Learn every room's visits into its own SDM (resets the memories)."""
        Z, y = self._fit_scale(X, y)
        self._fit_code(Z)
        codes = self._codes(Z)
        w = self._address_weights("crossmodal")
        width = codes.shape[1]
        space = RealSpace(width) if self.encoder_ is None else BinarySpace(width)
        self.noise_ = noise_level(space, codes, y, w)
        self.radius_ = self.radius * self.noise_
        self.memories_: list[SDM] = []
        for k, c in enumerate(self.classes_):
            mem = SDM(
                space,
                storage="real" if self.encoder_ is None else "counter",
                radius=self.radius_,
                min_active=self.min_active,
                weights=w,
                seed=self.seed + k,
            )
            for code in codes[y == c]:
                mem.write(code, code)
            self.memories_.append(mem)
        return self

    def theta(self, X: ArrayLike, cue: Cue = "crossmodal") -> NDArray[np.float64]:
        """Each SDM's error for each trigger, shape (n_visits, n_rooms)."""
        codes = self._codes(self._check(X))
        w = self._address_weights(cue)
        space = self.memories_[0].space
        masks = space.weight_masks(w)  # once per cue, not per trigger
        rows = [space.to_row(code) for code in codes]
        out = np.empty((len(codes), len(self.memories_)))
        for j, mem in enumerate(self.memories_):
            if self.theta_mode == "location":
                out[:, j] = [float(space.distances(mem.rows, row, masks).min()) for row in rows]  # type: ignore[arg-type]
                continue
            for i, (row, recalled) in enumerate(
                zip(rows, mem.read_many(codes, weights=w), strict=True)
            ):
                if recalled is None:
                    out[i, j] = np.inf
                    continue
                back = space.to_row(recalled)[None, ...]
                out[i, j] = float(space.distances(back, row, masks)[0])  # type: ignore[arg-type]
        return out


class NearestNeighbourRooms(_RoomModel):
    """The baseline: the room of the nearest training visit, on the same features and weights.

    Its ``theta`` is the distance to each room's nearest visit, so its beliefs follow Eq. 8.5
    too, and ``combine`` is the SDM's crossmodal rule. ``metric="manhattan"`` is the distance the sum-code SDM measures (its Hamming
    distance is the L1 distance of the levels); ``"euclidean"`` the usual one.
    """

    def __init__(
        self,
        blocks: Mapping[str, slice],
        *,
        vision_weight: float = 20.0,
        combine: Combine = "vector",
        metric: Literal["euclidean", "manhattan"] = "euclidean",
    ) -> None:
        super().__init__(blocks, vision_weight, combine)
        if metric not in ("euclidean", "manhattan"):
            raise ConfigError("metric", metric, "expected euclidean or manhattan")
        self.metric = metric

    def fit(self, X: ArrayLike, y: ArrayLike) -> NearestNeighbourRooms:
        """Keep the scaled training visits."""
        self.Z_, self.y_ = self._fit_scale(X, y)
        return self

    def theta(self, X: ArrayLike, cue: Cue = "crossmodal") -> NDArray[np.float64]:
        """Distance to each room's nearest training visit, shape (n_visits, n_rooms)."""
        Z = self._check(X)
        w = self.weights(cue)
        d = np.empty((len(Z), len(self.Z_)))  # (n, n_train)
        for i, z in enumerate(Z):
            diff = np.abs(self.Z_ - z)
            d[i] = diff @ w if self.metric == "manhattan" else np.sqrt(diff**2 @ w)
        return np.stack([d[:, self.y_ == c].min(axis=1) for c in self.classes_], axis=1)


def noise_level(
    space: BinarySpace | RealSpace, codes: NDArray, y: NDArray, w: NDArray[np.float64]
) -> float:
    """Mean weighted distance between two visits of the same room (the radius' unit).

    Sect. 6.2 sets the access radius from the mean distance between vectors taken at one
    place; here a place is a room's capture point, seen on different days.
    """
    masks = space.weight_masks(w)
    d: list[float] = []
    for c in np.unique(y):
        rows = np.stack([space.to_row(code) for code in codes[y == c]])
        for i in range(len(rows) - 1):
            d.extend(space.distances(rows[i + 1 :], rows[i], masks))  # type: ignore[arg-type]
    return float(np.mean(d)) if d else 1.0
