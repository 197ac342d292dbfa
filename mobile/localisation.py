"""Crossmodal room localisation by a multi-SDM (Sect. 8.2): one memory per room.

Every room's SDM learns the crossmodal vectors of Eq. 8.4 (laser ranges, then omni edge slices)
of its training visits. A trigger is read by every SDM with a partial cue (Sect. 8.2.3): the
laser portion, the vision portion, or both with modality weights; theta is the distance to what
an SDM recalls (Algorithm 1) and the beliefs are Eq. 8.5. Three crossmodal rules:
``combine="vector"`` reads the weighted crossmodal vector (Sect. 8.2.3), ``"beliefs"`` averages
the two unimodal Eq. 8.5 beliefs, ``"evidence"`` adds the two partial cues' errors, each weighted
by its reliability on the training visits (:func:`~telesdm.mobile.cues.evidence_weights`: the mean over the variance
of its leave-one-day-out margin). The radius comes from the data's noise (Sect. 6.2: the mean
distance between visits of one place). :class:`NearestNeighbourRooms` is the baseline on the
same features, weights and rule.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telesdm.errors import ConfigError, NotFittedError
from telesdm.memory.encoders import Encoder, Field
from telesdm.memory.sdm import SDM
from telesdm.memory.spaces import BinarySpace, RealSpace
from telesdm.mobile.cues import (
    MODALITIES,
    Cue,
    belief,
    cue_weights,
    evidence_weights,
    margins,
)

__all__ = ["COMBINE_RULES", "Combine", "MultiSDMLocaliser", "NearestNeighbourRooms", "noise_level"]

Combine = Literal["vector", "beliefs", "evidence"]
COMBINE_RULES: tuple[Combine, ...] = ("vector", "beliefs", "evidence")


class _RoomModel:
    """What both localisers share: the classes, the per-modality scale, the cue weights and
    the crossmodal rule: ``"vector"`` reads the weighted crossmodal vector (Sect. 8.2.3),
    ``"beliefs"`` averages the Eq. 8.5 beliefs of the two unimodal cues (each modality's
    errors normalised by their own sum, so neither dominates by length or unit),
    ``"evidence"`` reads the two partial cues and adds their errors with the weights of
    :func:`~telesdm.mobile.cues.evidence_weights`, estimated by leave-one-day-out on the training visits
    (``fit(X, y, days=...)``) or given as ``evidence``."""

    def __init__(
        self,
        blocks: Mapping[str, slice],
        vision_weight: float,
        combine: Combine = "vector",
        evidence: Mapping[str, float] | None = None,
    ) -> None:
        if not vision_weight >= 0:
            raise ConfigError("vision_weight", vision_weight, "must be >= 0")
        if combine not in COMBINE_RULES:
            raise ConfigError("combine", combine, f"expected one of {list(COMBINE_RULES)}")
        if evidence is not None and (
            set(evidence) != set(MODALITIES) or min(evidence.values()) < 0
        ):
            raise ConfigError("evidence", dict(evidence), "need laser and vision weights >= 0")
        self.blocks = dict(blocks)
        self.vision_weight = float(vision_weight)
        self.combine = combine
        self.evidence: dict[str, float] | None = (
            None if evidence is None else {str(k): float(evidence[k]) for k in MODALITIES}
        )

    def _clone(self) -> _RoomModel:
        raise NotImplementedError

    def fit(self, X: ArrayLike, y: ArrayLike, days: ArrayLike | None = None) -> _RoomModel:
        """Learn the training visits (see the subclasses)."""
        raise NotImplementedError

    def fit_evidence(
        self, X: ArrayLike, y: ArrayLike, days: ArrayLike | None
    ) -> dict[str, float] | None:
        """Set and return ``evidence_`` (the weights of the evidence rule) from the training
        visits, without learning them (:meth:`fit` calls it first).

        Each training day is read by a model of the other days (the same settings); the
        unimodal margins of its visits give :func:`evidence_weights` (kept in
        ``validation_margins_``). Days holding a room no other day has are skipped (their true
        room could not win). With fixed ``evidence`` weights these are taken as they are; with
        neither those nor ``days`` there are none (None; the evidence rule refuses).

        Raises:
            ConfigError: The evidence rule without ``days`` or ``evidence``, or ``days`` not
                one per visit.
        """
        if self.evidence is not None:
            self.evidence_ = dict(self.evidence)
            return self.evidence_
        if days is None:
            if self.combine == "evidence":
                raise ConfigError(
                    "days", None, "the evidence rule needs fit(X, y, days=...) or evidence="
                )
            return None
        X, y, days = np.asarray(X, dtype=np.float64), np.asarray(y), np.asarray(days)
        if len(days) != len(y):
            raise ConfigError("days", np.shape(days), f"expected {len(y)} days")
        classes = np.unique(y)
        found: dict[str, list[NDArray[np.float64]]] = {k: [] for k in MODALITIES}
        for d in np.unique(days):
            train, held = days != d, days == d
            if len(np.unique(y[train])) < len(classes):
                continue
            model = self._clone()
            model.evidence = {str(k): 1.0 for k in MODALITIES}  # no nested estimate
            model.fit(X[train], y[train])
            true = np.searchsorted(model.classes_, y[held])
            both = model.thetas(X[held], MODALITIES)
            for k in MODALITIES:
                found[k].append(margins(both[k], true))
        self.validation_margins_ = {
            k: np.concatenate(v) if v else np.zeros(0) for k, v in found.items()
        }
        self.evidence_ = evidence_weights(self.validation_margins_)
        return self.evidence_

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
        """Each room's error for each trigger under ``cue``, shape (n_visits, n_rooms)."""
        return self.thetas(X, (cue,))[cue]

    def thetas(self, X: ArrayLike, cues: Sequence[Cue]) -> dict[Cue, NDArray[np.float64]]:
        """:meth:`theta` of each of ``cues`` in one pass over the triggers (each trigger
        prepared once for all of them): ``{cue: (n_visits, n_rooms)}``, the same values."""
        raise NotImplementedError

    def crossmodal_theta(self, X: ArrayLike) -> NDArray[np.float64]:
        """The evidence rule's error: ``w_laser theta_laser + w_vision theta_vision`` (the two
        partial cues read in one pass, :meth:`thetas`)."""
        if not hasattr(self, "evidence_"):
            raise NotFittedError(
                f"{type(self).__name__} has no evidence weights: fit(X, y, days=...) first"
            )
        used = [k for k in MODALITIES if self.evidence_[k] > 0]
        theta = self.thetas(X, used)
        return sum(self.evidence_[k] * theta[k] for k in used)  # type: ignore[return-value]

    def predict_proba(self, X: ArrayLike, cue: Cue = "crossmodal") -> NDArray[np.float64]:
        """Beliefs (Eq. 8.5), shape (n_visits, n_rooms), columns in ``classes_`` order.

        With ``combine="beliefs"`` the crossmodal cue's beliefs are the mean of the laser
        cue's and the vision cue's; with ``"evidence"`` they are Eq. 8.5 of
        :meth:`crossmodal_theta`.
        """
        if cue == "crossmodal" and self.combine == "beliefs":
            theta = self.thetas(X, MODALITIES)
            return (belief(theta["laser"]) + belief(theta["vision"])) / 2
        if cue == "crossmodal" and self.combine == "evidence":
            self._check(X)  # NotFittedError before the evidence check
            return belief(self.crossmodal_theta(X))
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
            first scaled to unit spread per modality (:func:`~telesdm.mobile.cues.balanced_vision_weight`: 20).
        combine: The crossmodal rule, ``"vector"``, ``"beliefs"`` or ``"evidence"`` (see
            ``_RoomModel``).
        evidence: Fixed weights of the evidence rule, ``{"laser": w, "vision": w}``; None:
            estimated in ``fit`` by leave-one-day-out when ``days`` are given.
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
        evidence: Mapping[str, float] | None = None,
        mode: Literal["sum", "arithmetic"] = "sum",
        radius: float = 1.2,
        min_active: int = 1,
        theta: Literal["recall", "location"] = "recall",
        levels_per_std: int = 10,
        seed: int = 0,
    ) -> None:
        super().__init__(blocks, vision_weight, combine, evidence)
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

    def _clone(self) -> MultiSDMLocaliser:
        return MultiSDMLocaliser(
            self.blocks,
            vision_weight=self.vision_weight,
            combine=self.combine,
            evidence=self.evidence,
            mode=self.mode,
            radius=self.radius,
            min_active=self.min_active,
            theta=self.theta_mode,
            levels_per_std=self.levels_per_std,
            seed=self.seed,
        )

    # -- fit / theta -------------------------------------------------------------------------
    def fit(self, X: ArrayLike, y: ArrayLike, days: ArrayLike | None = None) -> MultiSDMLocaliser:
        """Learn every room's visits into its own SDM (resets the memories).

        ``days`` (the day of each visit) lets the evidence rule estimate its weights by
        leave-one-day-out (``evidence_``, ``validation_margins_``); the memories themselves
        learn every visit.
        """
        self.fit_evidence(X, y, days)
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

    def thetas(self, X: ArrayLike, cues: Sequence[Cue]) -> dict[Cue, NDArray[np.float64]]:
        """Each SDM's error for each trigger under each of ``cues``: ``{cue: (n_visits,
        n_rooms)}``. The triggers are encoded and packed once and each cue's weight masks
        made once for all of them; each SDM is then read once per cue (its activation depends
        on the cue's weights), so the values are :meth:`theta`'s, cue by cue."""
        codes = self._codes(self._check(X))
        space = self.memories_[0].space
        rows = [space.to_row(code) for code in codes]
        weights = {cue: self._address_weights(cue) for cue in cues}
        masks = {cue: space.weight_masks(w) for cue, w in weights.items()}
        out = {cue: np.empty((len(codes), len(self.memories_))) for cue in cues}
        for j, mem in enumerate(self.memories_):
            for cue in cues:
                m = masks[cue]
                if self.theta_mode == "location":
                    out[cue][:, j] = [float(space.distances(mem.rows, r, m).min()) for r in rows]  # type: ignore[arg-type]
                    continue
                recalls = mem.read_many(codes, weights=weights[cue])
                for i, (row, recalled) in enumerate(zip(rows, recalls, strict=True)):
                    if recalled is None:
                        out[cue][i, j] = np.inf
                        continue
                    back = space.to_row(recalled)[None, ...]
                    out[cue][i, j] = float(space.distances(back, row, m)[0])  # type: ignore[arg-type]
        return out


class NearestNeighbourRooms(_RoomModel):
    """The baseline: the room of the nearest training visit, on the same features and weights.

    Its ``theta`` is the distance to each room's nearest visit, so its beliefs follow Eq. 8.5
    too, and ``combine`` is the SDM's crossmodal rule (the evidence rule's weights estimated
    on its own leave-one-day-out margins). ``metric="manhattan"`` is the distance the sum-code SDM measures (its Hamming
    distance is the L1 distance of the levels); ``"euclidean"`` the usual one.
    """

    def __init__(
        self,
        blocks: Mapping[str, slice],
        *,
        vision_weight: float = 20.0,
        combine: Combine = "vector",
        evidence: Mapping[str, float] | None = None,
        metric: Literal["euclidean", "manhattan"] = "euclidean",
    ) -> None:
        super().__init__(blocks, vision_weight, combine, evidence)
        if metric not in ("euclidean", "manhattan"):
            raise ConfigError("metric", metric, "expected euclidean or manhattan")
        self.metric = metric

    def _clone(self) -> NearestNeighbourRooms:
        return NearestNeighbourRooms(
            self.blocks,
            vision_weight=self.vision_weight,
            combine=self.combine,
            evidence=self.evidence,
            metric=self.metric,
        )

    def fit(
        self, X: ArrayLike, y: ArrayLike, days: ArrayLike | None = None
    ) -> NearestNeighbourRooms:
        """Keep the scaled training visits (``days``: as :meth:`MultiSDMLocaliser.fit`)."""
        self.fit_evidence(X, y, days)
        self.Z_, self.y_ = self._fit_scale(X, y)
        return self

    def thetas(self, X: ArrayLike, cues: Sequence[Cue]) -> dict[Cue, NDArray[np.float64]]:
        """Distance to each room's nearest training visit under each of ``cues``: ``{cue:
        (n_visits, n_rooms)}`` (each trigger's differences to the visits taken once)."""
        Z = self._check(X)
        weights = {cue: self.weights(cue) for cue in cues}
        d = {cue: np.empty((len(Z), len(self.Z_))) for cue in cues}  # (n, n_train)
        for i, z in enumerate(Z):
            diff = np.abs(self.Z_ - z)
            if self.metric == "euclidean":
                diff = diff**2
            for cue, w in weights.items():
                d[cue][i] = diff @ w if self.metric == "manhattan" else np.sqrt(diff @ w)
        return {
            cue: np.stack([dc[:, self.y_ == c].min(axis=1) for c in self.classes_], axis=1)
            for cue, dc in d.items()
        }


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
