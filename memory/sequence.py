"""Sequence memories: hetero-associative ``x_t -> x_{t+1}`` and k-folded (Sect. 5.2.3).

A :class:`SequenceMemory` learns trajectories of states as pointers from each state to the next
(fold ``j`` from the state ``j`` steps back), predicts the next state from a history and
:meth:`~SequenceMemory.complete` s a trajectory, reporting prediction errors as the thesis
defines them (Sect. 5.2.2). Arithmetic (real, Euclidean) or binary (encoded, Hamming) mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telesdm.errors import NotFittedError
from telesdm.memory.allocation import CapacityPolicy
from telesdm.memory.encoders import Encoder
from telesdm.memory.errors import MemoryInputError
from telesdm.memory.sdm import SDM
from telesdm.memory.spaces import BinarySpace, RealSpace

__all__ = ["Completion", "SequenceMemory", "locate"]

FORMAT_KIND = "SequenceMemory"


def locate(
    reference: NDArray[np.float64],
    state: NDArray[np.float64],
    around: int | None = None,
    window: int | None = None,
) -> int:
    """Index of the reference state nearest to ``state``.

    Args:
        reference: Array of shape (n_ref, n_features).
        state: Array of shape (n_features,).
        around: Search only ``[around - window, around + window]`` (tracking along a path that
            visits the same states more than once); None searches everything.
        window: Half-width of the search in samples.
    """
    lo, hi = 0, len(reference)
    if around is not None and window is not None:
        lo, hi = max(0, around - window), min(len(reference), around + window + 1)
    return lo + int(np.argmin(np.linalg.norm(reference[lo:hi] - state, axis=1)))


@dataclass(frozen=True)
class Completion:
    """Result of :meth:`SequenceMemory.complete`.

    Attributes:
        states: Predicted states, array of shape (n, n_features) (the cue not included).
        stopped: Why it stopped: ``"end"`` (a learnt end reached), ``"stuck"`` (the state
            stopped changing away from any learnt end), ``"max_steps"``.
        first_error: Index into ``states`` of the first prediction error, or None.
        errors: Indices of every prediction error.
    """

    states: NDArray[np.float64]
    stopped: str
    first_error: int | None
    errors: tuple[int, ...] = ()


class SequenceMemory:
    """A k-folded hetero-associative SDM of state trajectories (Kanerva's Fig. 5.6).

    One address set, ``folds`` content stores. Learning ``x_0 .. x_{T-1}`` presents each
    ``x_t`` once as an address and writes ``x_{t+1+j}`` into fold ``j`` (fold ``j`` stores
    ``x_{t-j} -> x_{t+1}``); the last state points to itself, so a learnt trajectory ends in a
    fixed point. A prediction from ``(.., x_{t-1}, x_t)`` reads fold ``j`` at ``x_{t-j}`` and
    adds the folds' sums: ``x_{t+1} = sum_j w_j sum_{i in A_j} c_j[i] / sum_j w_j |A_j|``,
    thresholded in the binary modes.

    Args:
        n_features: Width of a state vector.
        folds: k, the number of folds (1 = first-order memory).
        mode: ``"arithmetic"`` or ``"binary"`` (needs ``encoder``).
        k_active: Activate the k nearest locations (see :class:`SDM`).
        radius: Activation / allocation radius (Euclidean units in arithmetic mode, bits in
            binary mode), or None.
        max_locations: Size cap of the dynamic allocation.
        min_active: F, the least number of active locations per input (Eq. 3.11).
        alpha: Eq. 5.3 learning rate (None: running mean). Arithmetic mode only.
        seed: Seed of the memory's random generator.
        encoder: Field encoder (binary mode).
        storage: ``"bit"`` or ``"counter"`` in binary mode (ignored in arithmetic mode).
        weights: Per-feature distance weights, shape (n_features,) (0 masks a feature).
        fold_weights: Weight of each fold in the combination, shape (folds,); default ones.
        at_capacity: ``"remove"`` or ``"merge"`` at the size cap.
        fallback: ``"nearest"`` or ``"none"`` (a RAM that knows only exact addresses).
        dtype: Address dtype in arithmetic mode (``"float64"`` or ``"float32"``).
    """

    def __init__(
        self,
        n_features: int,
        folds: int = 1,
        mode: Literal["arithmetic", "binary"] = "arithmetic",
        k_active: int | None = None,
        radius: float | None = None,
        max_locations: int = 10_000,
        min_active: int = 1,
        alpha: float | None = None,
        seed: int = 0,
        *,
        encoder: Encoder | None = None,
        storage: Literal["bit", "counter"] = "bit",
        weights: ArrayLike | None = None,
        fold_weights: ArrayLike | None = None,
        at_capacity: CapacityPolicy = "remove",
        fallback: Literal["nearest", "none"] = "nearest",
        dtype: str = "float64",
    ) -> None:
        if n_features < 1:
            raise MemoryInputError("n_features", f"must be >= 1, got {n_features}")
        if folds < 1:
            raise MemoryInputError("folds", f"must be >= 1, got {folds}")
        self.n_features = int(n_features)
        self.folds = int(folds)
        self.mode = mode
        self.encoder = encoder
        fw = np.ones(folds) if fold_weights is None else np.asarray(fold_weights, dtype=np.float64)
        if fw.shape != (folds,) or np.any(fw < 0) or not np.all(np.isfinite(fw)):
            raise MemoryInputError("fold_weights", f"need {folds} finite weights >= 0, got {fw}")
        self.fold_weights = fw
        self.weights = None if weights is None else np.asarray(weights, dtype=np.float64)
        if self.weights is not None and self.weights.shape != (n_features,):
            raise MemoryInputError(
                "weights", f"expected shape ({n_features},), got {self.weights.shape}"
            )
        common: dict[str, Any] = dict(
            n_stores=folds,
            radius=radius,
            k_active=k_active,
            fallback=fallback,
            max_locations=max_locations,
            min_active=min_active,
            at_capacity=at_capacity,
            seed=seed,
        )
        if mode == "arithmetic":
            self.sdm = SDM(
                RealSpace(n_features, dtype=dtype),
                storage="real",
                alpha=alpha,
                weights=self.weights,
                **common,
            )
        elif mode == "binary":
            if encoder is None or encoder.n_fields != n_features:
                raise MemoryInputError(
                    "encoder", f"binary mode needs an Encoder with {n_features} fields"
                )
            bit_w = None if self.weights is None else encoder.bit_weights(self.weights)
            self.sdm = SDM(BinarySpace(encoder.n_bits), storage=storage, weights=bit_w, **common)
        else:
            raise MemoryInputError("mode", f"must be arithmetic or binary, got {mode!r}")
        self.ends_ = np.zeros((0, n_features))

    # -- conversions -----------------------------------------------------------------------------
    def _states(self, x: ArrayLike, name: str) -> NDArray[np.float64]:
        arr = np.asarray(x)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != self.n_features or len(arr) == 0:
            raise MemoryInputError(
                name, f"expected shape (n_steps, {self.n_features}), got {np.shape(x)}"
            )
        if arr.dtype.kind not in "fiu":
            raise MemoryInputError(name, f"expected numbers, got dtype {arr.dtype}")
        arr = arr.astype(np.float64, copy=False)
        if not np.all(np.isfinite(arr)):
            row, col = np.argwhere(~np.isfinite(arr))[0]
            raise MemoryInputError(f"{name}[{row}, {col}]", f"not finite: {arr[row, col]}")
        return arr

    def _row(self, state: NDArray[np.float64]) -> NDArray[Any]:
        if self.encoder is None:
            return state.astype(self.sdm.space.row_dtype)  # type: ignore[union-attr]
        return self.sdm.space.to_row(self.encoder.encode(state))

    def _content(self, state: NDArray[np.float64]) -> NDArray[Any]:
        return state if self.encoder is None else self.encoder.encode(state)

    def _value(self, content: NDArray[Any]) -> NDArray[np.float64]:
        return content if self.encoder is None else self.encoder.decode(content)

    # -- learning ----------------------------------------------------------------------------------
    def learn(self, traj: ArrayLike) -> None:
        """Store one trajectory.

        Args:
            traj: Array of shape (n_steps, n_features): states in time order.
        """
        x = self._states(traj, "traj")
        contents: NDArray[Any]
        if self.encoder is not None:
            contents = np.stack([self.encoder.encode(s) for s in x])
        else:
            contents = x
        n = len(x)
        for t in range(n):
            idx = self.sdm._prepare_write(self._row(x[t]))
            for j, store in enumerate(self.sdm.stores):
                store.write(idx, contents[min(t + 1 + j, n - 1)])
        self.ends_ = np.vstack([self.ends_, x[-1:]])

    # -- prediction ----------------------------------------------------------------------------------
    def _predict_checked(
        self, hist: NDArray[np.float64], weights: ArrayLike | None
    ) -> NDArray[np.float64]:
        sdm = self.sdm
        if sdm.n_locations == 0:
            raise NotFittedError("SequenceMemory: nothing learnt yet")
        masks = (
            sdm._default_masks
            if weights is None
            else sdm.space.weight_masks(self._bit_weights(weights))
        )
        total: NDArray[np.float64] | None = None
        count = 0.0
        for j in range(min(self.folds, len(hist))):
            w = self.fold_weights[j]
            if w == 0:
                continue
            idx, _ = sdm._activate_row(self._row(hist[-1 - j]), masks, reading=True)
            s, c = sdm.stores[j].sums(idx)
            total = w * s if total is None else total + w * s
            count += w * c
        if total is None or count == 0:
            return hist[-1].copy()
        value = sdm.stores[0].finish(total, count)  # Algorithm 1 over all folds
        return self._value(value)  # type: ignore[arg-type]

    def _bit_weights(self, weights: ArrayLike) -> NDArray[np.float64]:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (self.n_features,):
            raise MemoryInputError("weights", f"expected shape ({self.n_features},), got {w.shape}")
        return w if self.encoder is None else self.encoder.bit_weights(w)

    def predict(self, history: ArrayLike, weights: ArrayLike | None = None) -> NDArray[np.float64]:
        """Predict the next state from the last ``folds`` rows of ``history``.

        Args:
            history: Array of shape (m, n_features) (or (n_features,)), oldest first.
            weights: Per-feature distance weights for this read (partial cue), shape
                (n_features,); default: the memory's weights.

        Returns:
            Array of shape (n_features,). With no written location active, the last state.
        """
        return self._predict_checked(self._states(history, "history"), weights)

    def predict_many(
        self, history: ArrayLike, h: int, weights: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Iterate :meth:`predict` ``h`` steps ahead, each prediction appended to the history.

        Returns:
            Array of shape (h, n_features).
        """
        hist = list(self._states(history, "history")[-self.folds :])
        out = np.empty((max(0, h), self.n_features))
        for i in range(h):
            out[i] = self._predict_checked(np.asarray(hist), weights)
            hist = [*hist[1:], out[i]] if len(hist) == self.folds else [*hist, out[i]]
        return out

    def nearest_distance(self, x: ArrayLike, weights: ArrayLike | None = None) -> float:
        """Distance from state ``x`` (n_features,) to the closest hard location (inf if empty)."""
        state = self._states(x, "x")[-1]
        if self.sdm.n_locations == 0:
            return float("inf")
        masks = (
            self.sdm._default_masks
            if weights is None
            else self.sdm.space.weight_masks(self._bit_weights(weights))
        )
        keys = self.sdm.space.keys(self.sdm.rows, self._row(state), masks)
        return float(self.sdm.space.distance_of(keys.min()))

    def distance_profile(self, x: ArrayLike) -> tuple[float, float, float]:
        """Closest, second-closest and mean distance to the hard locations (Table 5.3, Eq. 5.5)."""
        state = self._states(x, "x")[-1]
        address = self.encoder.encode(state) if self.encoder is not None else state
        return self.sdm.distance_profile(address)

    def activation(self, x: ArrayLike) -> NDArray[np.int64]:
        """Indices of the hard locations a read at state ``x`` (n_features,) activates (fold 0),
        shape (m,): within the radius, or the nearest one by the fallback."""
        state = self._states(x, "x")[-1]
        if self.sdm.n_locations == 0:
            return np.empty(0, np.int64)
        idx, _ = self.sdm._activate_row(self._row(state), self.sdm._default_masks, reading=True)
        return idx

    @property
    def n_locations(self) -> int:
        """Number of hard locations."""
        return self.sdm.n_locations

    def damage(self, fraction: float, seed: int | None = None) -> int:
        """Erase a random ``fraction`` of the hard locations (Sect. 5.2.2); returns the count."""
        return self.sdm.damage(fraction, seed)

    # -- completion --------------------------------------------------------------------------------------
    def complete(
        self,
        history: ArrayLike,
        max_steps: int,
        *,
        reference: ArrayLike | None = None,
        start_index: int | None = None,
        window: int | None = None,
        tol: float = 1e-6,
        end_tol: float | None = None,
        max_stuck: int = 3,
    ) -> Completion:
        """Iterate predictions from ``history`` to the end of a learnt trajectory.

        A prediction error (Sect. 5.2.2) is a prediction of a previous or identical state with
        respect to the current one. With a ``reference`` trajectory (n_ref, n_features) each
        state is mapped to its nearest reference index within ``window`` samples of the current
        index (:func:`locate`; repeated loops stay apart), and a prediction whose index is not
        ahead of the current index is an error; the run ends at the reference's last state.
        Without one, a prediction within ``tol`` of the current state is a repetition, and one
        nearer to the previous state than to the current is a step back.

        Args:
            history: Cue, array of shape (m, n_features), oldest first.
            max_steps: Most predictions.
            reference: Optional ground-truth trajectory.
            start_index: Reference index of the cue's last state (default: its nearest).
            window: Tracking window in samples (default ``len(reference) // 10 + 2``).
            tol: Distance below which two states are identical (units of the features).
            end_tol: A repetition within this distance of a learnt trajectory's last state is
                its end (default ``tol``; memories that average several locations settle a
                fraction of a step before the end and need a larger value).
            max_stuck: Stop after this many consecutive repetitions.
        """
        hist = list(self._states(history, "history"))
        ref = None if reference is None else self._states(reference, "reference")
        pos = 0
        if ref is not None:
            pos = locate(ref, hist[-1]) if start_index is None else int(start_index)
            window = len(ref) // 10 + 2 if window is None else int(window)
        states: list[NDArray[np.float64]] = []
        errors: list[int] = []
        stopped, stuck = "max_steps", 0
        for _ in range(max_steps):
            pred = self._predict_checked(np.asarray(hist[-self.folds :]), None)
            cur = hist[-1]
            repeat = bool(np.linalg.norm(pred - cur) <= tol)
            if ref is None and repeat and self._near_end(pred, tol if end_tol is None else end_tol):
                stopped = "end"  # the fixed point at a learnt end: nothing new to add
                break
            if ref is not None:
                new_pos = locate(ref, pred, around=pos, window=window)
                error = new_pos <= pos  # a previous or identical state
                pos = new_pos
            else:
                back = len(hist) > 1 and np.linalg.norm(pred - hist[-2]) < np.linalg.norm(
                    pred - cur
                )
                error = repeat or bool(back)
            if error:
                errors.append(len(states))
            states.append(pred)
            hist.append(pred)
            if ref is not None and pos == len(ref) - 1:
                stopped = "end"
                break
            stuck = stuck + 1 if repeat else 0
            if stuck >= max_stuck:
                stopped = "stuck"
                break
        arr = np.asarray(states).reshape(len(states), self.n_features)
        return Completion(arr, stopped, errors[0] if errors else None, tuple(errors))

    def _near_end(self, state: NDArray[np.float64], end_tol: float) -> bool:
        """True if ``state`` lies within ``end_tol`` of the last state of a learnt trajectory."""
        if len(self.ends_) == 0:
            return False
        ends = self.ends_
        if self.encoder is not None:  # compare on the quantisation grid
            ends = np.stack([self.encoder.decode(self.encoder.encode(e)) for e in ends])
        return bool(np.min(np.linalg.norm(ends - state, axis=1)) <= end_tol)

    # -- persistence ------------------------------------------------------------------------------------
    def state_dict(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """``(arrays, meta)``: plain arrays and JSON-able metadata for :func:`save_archive`."""
        arrays, sdm_meta = self.sdm.state_dict()
        arrays = {f"sdm_{k}": v for k, v in arrays.items()}
        arrays["ends"] = self.ends_.copy()
        arrays["fold_weights"] = self.fold_weights.copy()
        if self.weights is not None:
            arrays["feature_weights"] = self.weights.copy()
        meta = {
            "kind": FORMAT_KIND,
            "n_features": self.n_features,
            "folds": self.folds,
            "mode": self.mode,
            "sdm": sdm_meta,
            "encoder": None if self.encoder is None else self.encoder.to_dict(),
        }
        return arrays, meta

    @classmethod
    def from_state_dict(
        cls, arrays: dict[str, NDArray[Any]], meta: dict[str, Any]
    ) -> SequenceMemory:
        """Rebuild a memory saved with :meth:`state_dict`."""
        if meta.get("kind") != FORMAT_KIND:
            raise MemoryInputError(
                "meta.kind", f"expected {FORMAT_KIND!r}, got {meta.get('kind')!r}"
            )
        c = meta["sdm"]["config"]
        encoder = None if meta.get("encoder") is None else Encoder.from_dict(meta["encoder"])
        mem = cls(
            int(meta["n_features"]),
            folds=int(meta["folds"]),
            mode=meta["mode"],
            encoder=encoder,
            weights=arrays.get("feature_weights"),
            fold_weights=arrays["fold_weights"],
        )
        sdm_arrays = {k.removeprefix("sdm_"): v for k, v in arrays.items() if k.startswith("sdm_")}
        mem.sdm = SDM.from_state_dict(sdm_arrays, meta["sdm"])
        if c["space"] == "real" and encoder is not None:
            raise MemoryInputError("meta.encoder", "an arithmetic memory has no encoder")
        mem.ends_ = np.asarray(arrays["ends"], dtype=np.float64)
        return mem
