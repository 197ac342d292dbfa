"""Kanerva's sparse distributed memory, in every variant of the thesis (Ch. 3, 5).

An address space (:mod:`.spaces`), hard locations (:mod:`.allocation`) and content stores
(:mod:`.storage`); a read averages the contents of the locations near the address (Algorithm 1).

>>> ram = SDM(BinarySpace(3), storage="bit", radius=0, fallback="none", seed=0)
>>> ram.write([1, 0, 1], [0, 1, 1])
>>> ram.read([1, 0, 1]).tolist(), ram.read([0, 0, 0])
([0, 1, 1], None)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telesdm.memory.allocation import CapacityPolicy, DynamicAllocation
from telesdm.memory.errors import MemoryInputError
from telesdm.memory.kernels import euclidean_radius_batch, knn_indices
from telesdm.memory.spaces import BinarySpace, RealSpace
from telesdm.memory.storage import Storage, make_storage

__all__ = ["SDM", "IterativeRead"]

Space = BinarySpace | RealSpace
Fallback = Literal["nearest", "none"]


@dataclass(frozen=True)
class IterativeRead:
    """Result of :meth:`SDM.read_iterative` (Sect. 3.2.3).

    Attributes:
        value: The last read, shape (n_out,).
        iterations: Number of reads performed.
        converged: True if the output was fed back unchanged (a fixed point).
    """

    value: NDArray[Any]
    iterations: int
    converged: bool


class SDM:
    """A sparse distributed memory: an address space, hard locations and content stores.

    Activation (Sect. 5.1.3): with ``radius`` r, ``X'_A = {x' in N' : d(x', x) <= r}``; with
    ``k_active`` k, the k nearest locations (among those within r when both are given); with
    neither, the ``min_active`` nearest. When a radius activates nothing, a read falls back to
    the nearest location (``fallback="nearest"``, the SDM with r = 0 of Sect. 5.2.2) or returns
    None (``fallback="none"``, an exact-match RAM, Sect. 3.3.1). A read (Algorithm 1) averages
    the contents of the active locations, thresholded for binary data; a write updates every
    active location, after dynamic allocation has added locations near the address.

    Args:
        space: The address space.
        storage: ``"counter"`` (Kanerva), ``"bit"`` (Furber) or ``"real"`` (Eq. 5.3).
        n_out: Content width (bits or reals); default: the address width (autoassociative).
        n_stores: Number of content stores sharing the addresses (folds).
        radius: Activation radius r (bits for binary, Euclidean units for real), or None.
        k_active: Activate the k nearest locations, or None.
        fallback: ``"nearest"`` or ``"none"``: a radius read that activates nothing.
        locations: Fixed hard-location addresses, array of shape (n, address width) in user
            form; with it the memory never allocates.
        n_locations: Number of fixed random hard locations (Kanerva); 0 = dynamic allocation.
        max_locations: Size cap of dynamic allocation.
        min_active: F of the dynamic allocation (Eq. 3.11).
        at_capacity: ``"remove"`` or ``"merge"`` at the cap.
        alpha: Learning rate of Eq. 5.3 (None: running mean).
        counter_bits: 8 or 16 bits per Kanerva counter.
        weights: Default per-dimension distance weights (0 masks), shape (address width,).
        seed: Seed of the memory's own random generator.
    """

    def __init__(
        self,
        space: Space,
        *,
        storage: str = "counter",
        n_out: int | None = None,
        n_stores: int = 1,
        radius: float | None = None,
        k_active: int | None = None,
        fallback: Fallback = "nearest",
        locations: ArrayLike | None = None,
        n_locations: int = 0,
        max_locations: int = 10_000,
        min_active: int = 1,
        at_capacity: CapacityPolicy = "remove",
        alpha: float | None = None,
        counter_bits: int = 8,
        weights: ArrayLike | None = None,
        seed: int = 0,
    ) -> None:
        if radius is not None and (not np.isfinite(radius) or radius < 0):
            raise MemoryInputError("radius", f"must be finite and >= 0, got {radius}")
        if k_active is not None and k_active < 1:
            raise MemoryInputError("k_active", f"must be >= 1, got {k_active}")
        if fallback not in ("nearest", "none"):
            raise MemoryInputError("fallback", f"must be nearest or none, got {fallback!r}")
        if n_stores < 1:
            raise MemoryInputError("n_stores", f"must be >= 1, got {n_stores}")
        self.space = space
        self.storage_kind = storage
        width = space.n_bits if isinstance(space, BinarySpace) else space.n_dims
        self.n_out = width if n_out is None else int(n_out)
        self.radius = radius
        self._radius_key = None if radius is None else space.key_of(float(radius))
        self.k_active = k_active if (k_active or radius is not None) else max(1, min_active)
        self.fallback = fallback
        self.alpha = alpha
        self.counter_bits = counter_bits
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.stores: list[Storage] = [
            make_storage(storage, self.n_out, alpha=alpha, counter_bits=counter_bits)
            for _ in range(n_stores)
        ]
        self._rows = np.zeros((16, *space.row_shape), dtype=space.row_dtype)
        self.n_locations = 0
        self.default_weights = None if weights is None else np.asarray(weights, dtype=np.float64)
        self._default_masks = space.weight_masks(self.default_weights)
        self.allocation: DynamicAllocation | None = None
        if locations is not None:
            self.add_locations(
                np.stack([space.to_row(x, "locations") for x in np.asarray(locations)])
            )
        elif n_locations > 0:
            self.add_locations(space.random_rows(n_locations, self.rng))
        else:
            self.allocation = DynamicAllocation(
                min_active=min_active,
                radius=0.0 if radius is None else float(radius),
                max_locations=max_locations,
                at_capacity=at_capacity,
            )

    # -- hard locations ---------------------------------------------------------------------
    @property
    def rows(self) -> NDArray[Any]:
        """Live hard-location addresses in storage form, shape (n_locations, *row_shape)."""
        return self._rows[: self.n_locations]

    @property
    def addresses(self) -> NDArray[Any]:
        """Hard-location addresses in user form (bits or reals), shape (n_locations, width)."""
        return self.space.from_rows(self.rows)

    def add_locations(self, rows: NDArray[Any]) -> None:
        """Append hard locations (storage-form rows of shape (m, *row_shape)), empty content."""
        need = self.n_locations + len(rows)
        if need > len(self._rows):
            grown = np.zeros(
                (max(need, 2 * len(self._rows)), *self._rows.shape[1:]), self._rows.dtype
            )
            grown[: self.n_locations] = self.rows
            self._rows = grown
        self._rows[self.n_locations : need] = rows
        self.n_locations = need
        for store in self.stores:
            store.append(len(rows))

    def remove_location(self, i: int) -> None:
        """Remove hard location ``i`` and its contents (the last location takes its index)."""
        last = self.n_locations - 1
        self._rows[i] = self._rows[last]
        self.n_locations = last
        for store in self.stores:
            store.swap_remove(i)

    def merge_locations(self, i: int, j: int, rng: np.random.Generator) -> None:
        """Replace locations ``i`` and ``j`` by their midpoint with averaged contents."""
        self._rows[i] = self.space.midpoint(self._rows[i], self._rows[j], rng)
        for store in self.stores:
            store.merge(i, j)
        self.remove_location(j)

    def damage(self, fraction: float, seed: int | None = None) -> int:
        """Erase a random ``fraction`` in [0, 1] of the hard locations (Sect. 5.2.2).

        Returns:
            The number of locations removed.
        """
        if not 0.0 <= fraction <= 1.0:
            raise MemoryInputError("fraction", f"must be in [0, 1], got {fraction}")
        rng = self.rng if seed is None else np.random.default_rng(seed)
        n_kill = round(fraction * self.n_locations)
        keep = np.sort(rng.permutation(self.n_locations)[n_kill:])
        self._rows[: len(keep)] = self.rows[keep]
        for store in self.stores:
            store.data[: len(keep)] = store.data[keep]
            store.writes[: len(keep)] = store.writes[keep]
            store.n = len(keep)
        self.n_locations = len(keep)
        return n_kill

    # -- activation ---------------------------------------------------------------------------
    def _masks(self, weights: ArrayLike | None) -> Any:
        return (
            self._default_masks if weights is None else self.space.weight_masks(np.asarray(weights))
        )

    def _select(self, dist: NDArray[Any], *, reading: bool) -> NDArray[np.int64]:
        if self.radius is None:
            return knn_indices(dist, self.k_active or 1) if len(dist) else np.empty(0, np.int64)
        idx = np.flatnonzero(dist <= self._radius_key)
        if self.k_active is not None and len(idx) > self.k_active:
            idx = idx[knn_indices(dist[idx], self.k_active)]
        if len(idx) == 0 and reading and self.fallback == "nearest" and len(dist):
            idx = knn_indices(dist, 1)
        return idx

    def _activate_row(
        self, row: NDArray[Any], masks: Any, *, reading: bool
    ) -> tuple[NDArray[np.int64], NDArray[Any]]:
        keys = self.space.keys(self.rows, row, masks) if self.n_locations else np.empty(0)
        return self._select(keys, reading=reading), keys

    def activate(
        self, address: ArrayLike, weights: ArrayLike | None = None
    ) -> tuple[NDArray[np.int64], NDArray[Any]]:
        """Active hard locations for a read at ``address``.

        Returns:
            ``(indices, distances)``: indices of the active locations, shape (m,), and the
            distances to all locations, shape (n_locations,).
        """
        idx, keys = self._activate_row(
            self.space.to_row(address), self._masks(weights), reading=True
        )
        return idx, self.space.distance_of(keys)

    def nearest_distance(self, address: ArrayLike, weights: ArrayLike | None = None) -> float:
        """Distance to the closest hard location (inf for an empty memory)."""
        _, dist = self.activate(address, weights)
        return float(dist.min()) if len(dist) else float("inf")

    def distance_profile(
        self, address: ArrayLike, weights: ArrayLike | None = None
    ) -> tuple[float, float, float]:
        """Distances to the closest and second-closest location and the mean distance (Eq. 5.5)."""
        _, dist = self.activate(address, weights)
        if len(dist) == 0:
            return (float("inf"),) * 3
        part = np.partition(dist, min(1, len(dist) - 1))
        second = float(part[1]) if len(dist) > 1 else float("inf")
        return float(part[0]), second, float(np.mean(dist))

    # -- write / read ------------------------------------------------------------------------
    def _check_data(self, data: ArrayLike) -> NDArray[Any]:
        arr = np.asarray(data)
        if arr.shape != (self.n_out,):
            raise MemoryInputError("data", f"expected shape ({self.n_out},), got {arr.shape}")
        if self.storage_kind == "real":
            arr = arr.astype(np.float64)
            if not np.all(np.isfinite(arr)):
                raise MemoryInputError("data", "contains NaN or inf")
            return arr
        if not np.all((arr == 0) | (arr == 1)):
            raise MemoryInputError("data", "expected 0/1 bits")
        return arr.astype(np.uint8)

    def _prepare_write(self, row: NDArray[Any]) -> NDArray[np.int64]:
        """Allocate (dynamic mode) and return the locations a write at ``row`` updates."""
        keys = (
            self.space.keys(self.rows, row, self._default_masks)
            if self.n_locations
            else np.empty(0)
        )
        if self.allocation is not None:
            keys = self.allocation.allocate(self, row, keys, self.rng)
        return self._select(keys, reading=False)

    def write(self, address: ArrayLike, data: ArrayLike, store: int = 0) -> None:
        """Store ``data`` (n_out,) at ``address`` into content store ``store``."""
        row, value = self.space.to_row(address), self._check_data(data)  # check before changing
        self.stores[store].write(self._prepare_write(row), value)

    def read(
        self, address: ArrayLike, store: int = 0, weights: ArrayLike | None = None
    ) -> NDArray[Any] | None:
        """Algorithm 1 at ``address``: shape (n_out,), or None if no written location is active."""
        idx, _ = self._activate_row(self.space.to_row(address), self._masks(weights), reading=True)
        return self.stores[store].read(idx)

    def read_many(
        self, addresses: ArrayLike, store: int = 0, weights: ArrayLike | None = None
    ) -> list[NDArray[Any] | None]:
        """:meth:`read` at each row of ``addresses`` (n_queries, width).

        Real spaces with a radius (and no ``k_active``) use the batched exact scan
        :func:`~telesdm.memory.kernels.euclidean_radius_batch`; other modes read one by one.
        """
        rows: list[NDArray[Any]] = [
            self.space.to_row(a, "addresses") for a in np.asarray(addresses)
        ]
        masks = self._masks(weights)
        if isinstance(self.space, RealSpace) and self.radius is not None and self.k_active is None:
            active = euclidean_radius_batch(self.rows, np.stack(rows), self.radius, masks)
            out: list[NDArray[Any] | None] = []
            for row, idx in zip(rows, active, strict=True):
                if len(idx) == 0 and self.fallback == "nearest" and self.n_locations:
                    idx = self._select(self.space.keys(self.rows, row, masks), reading=True)
                out.append(self.stores[store].read(idx))
            return out
        return [
            self.stores[store].read(self._activate_row(r, masks, reading=True)[0]) for r in rows
        ]

    def read_iterative(
        self,
        address: ArrayLike,
        max_iter: int = 20,
        tol: float = 0.0,
        weights: ArrayLike | None = None,
    ) -> IterativeRead:
        """Feed reads back as addresses until a fixed point (Sect. 3.2.3; autoassociative).

        Args:
            address: Start cue, shape (width,).
            max_iter: Most reads.
            tol: Largest change (max-abs, or bits) that still counts as unchanged.
            weights: Distance weights of the reads.
        """
        width = self.space.n_bits if isinstance(self.space, BinarySpace) else self.space.n_dims
        if self.n_out != width:
            raise MemoryInputError("n_out", "iterative reading needs an autoassociative memory")
        x = np.asarray(address)
        for it in range(1, max_iter + 1):
            y = self.read(x, weights=weights)
            if y is None:
                return IterativeRead(np.asarray(x), it, False)
            if np.max(np.abs(y.astype(np.float64) - x), initial=0.0) <= tol:
                return IterativeRead(y, it, True)
            x = y
        return IterativeRead(np.asarray(x), max_iter, False)

    # -- persistence ---------------------------------------------------------------------------
    def config(self) -> dict[str, Any]:
        """Hyper-parameters as plain JSON-able values (see :meth:`state_dict`)."""
        space = self.space
        alloc = self.allocation
        return {
            "space": "binary" if isinstance(space, BinarySpace) else "real",
            "width": space.n_bits if isinstance(space, BinarySpace) else space.n_dims,
            "dtype": getattr(space, "dtype", "uint64"),
            "storage": self.storage_kind,
            "n_out": self.n_out,
            "n_stores": len(self.stores),
            "radius": self.radius,
            "k_active": self.k_active,
            "fallback": self.fallback,
            "dynamic": alloc is not None,
            "max_locations": alloc.max_locations if alloc else self.n_locations,
            "min_active": alloc.min_active if alloc else 1,
            "at_capacity": alloc.at_capacity if alloc else "remove",
            "alpha": self.alpha,
            "counter_bits": self.counter_bits,
            "seed": self.seed,
        }

    def state_dict(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """``(arrays, meta)`` that :meth:`from_state_dict` turns back into an equal memory."""
        arrays: dict[str, NDArray[Any]] = {"rows": self.rows.copy()}
        for j, store in enumerate(self.stores):
            arrays.update(store.state(f"store{j}_"))
        if self.default_weights is not None:
            arrays["weights"] = self.default_weights.copy()
        rng_state = self.rng.bit_generator.state
        meta = {"kind": "SDM", "config": self.config(), "rng": rng_state}
        return arrays, meta

    @classmethod
    def from_state_dict(cls, arrays: dict[str, NDArray[Any]], meta: dict[str, Any]) -> SDM:
        """Rebuild a memory saved by :meth:`state_dict`."""
        try:
            c = meta["config"]
            space: Space = (
                BinarySpace(int(c["width"]))
                if c["space"] == "binary"
                else RealSpace(int(c["width"]), dtype=c["dtype"])
            )
            mem = cls(
                space,
                storage=c["storage"],
                n_out=c["n_out"],
                n_stores=c["n_stores"],
                radius=c["radius"],
                k_active=c["k_active"],
                fallback=c["fallback"],
                max_locations=c["max_locations"],
                min_active=c["min_active"],
                at_capacity=c["at_capacity"],
                alpha=c["alpha"],
                counter_bits=c["counter_bits"],
                weights=arrays.get("weights"),
                seed=c["seed"],
            )
            if not c["dynamic"]:
                mem.allocation = None
            rows = arrays["rows"]
            if rows.shape[1:] != space.row_shape or rows.dtype != space.row_dtype:
                raise MemoryInputError("rows", f"shape/dtype {rows.shape}/{rows.dtype} do not fit")
            mem.add_locations(rows)
            for j, store in enumerate(mem.stores):
                store.load_state(arrays, f"store{j}_")
            mem.rng.bit_generator.state = meta["rng"]
        except KeyError as exc:
            raise MemoryInputError("state_dict", f"missing entry {exc}") from exc
        return mem
