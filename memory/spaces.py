"""Address spaces: binary with Hamming distance (bit-packed) and real with Euclidean distance.

A space turns user vectors into stored rows, measures distances from a query to many rows and
draws random rows or rows near a given one. Per-dimension ``weights`` (0 masks a dimension) are
the partial cues and the modality weighting of Sect. 8.2.3 (Eq. 8.4). :class:`BinarySpace` packs
``{0,1}^n`` into ``ceil(n / 64)`` uint64 words; :class:`RealSpace` is the arithmetic mode's ``R^n``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telesdm.memory.errors import MemoryInputError
from telesdm.memory.kernels import (
    Backend,
    hamming_distances,
    pack_bits,
    sq_euclidean_distances,
    unpack_bits,
)

__all__ = ["BinarySpace", "RealSpace", "hamming", "pack_bits", "unpack_bits"]


def hamming(x: ArrayLike, y: ArrayLike) -> int:
    """Hamming distance between two 0/1 vectors of equal length."""
    a, b = np.asarray(x), np.asarray(y)
    if a.shape != b.shape:
        raise MemoryInputError("address", f"shapes {a.shape} and {b.shape} differ")
    return int(np.count_nonzero(a != b))


def _as_float_vector(x: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    arr = np.asarray(x)
    if arr.dtype.kind not in "fiub":
        raise MemoryInputError(name, f"expected numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if arr.shape != (n,):
        raise MemoryInputError(name, f"expected shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise MemoryInputError(f"{name}[{bad}]", f"not finite: {arr[bad]}")
    return arr


@dataclass(frozen=True)
class BinarySpace:
    """The binary address space ``{0,1}^n_bits`` with (weighted) Hamming distance.

    Attributes:
        n_bits: Address length in bits.
        backend: Scan kernel backend (see :mod:`telesdm.memory.kernels`).
    """

    n_bits: int
    backend: Backend = "auto"

    def __post_init__(self) -> None:
        if self.n_bits < 1:
            raise MemoryInputError("n_bits", f"must be >= 1, got {self.n_bits}")

    @property
    def n_words(self) -> int:
        """Number of uint64 words per packed row."""
        return -(-self.n_bits // 64)

    row_dtype = np.dtype(np.uint64)

    @property
    def row_shape(self) -> tuple[int]:
        return (self.n_words,)

    def to_row(self, x: ArrayLike, name: str = "address") -> NDArray[np.uint64]:
        """Validate a 0/1 vector of shape (n_bits,) and pack it to shape (n_words,)."""
        arr = np.asarray(x)
        if arr.shape != (self.n_bits,):
            raise MemoryInputError(name, f"expected shape ({self.n_bits},), got {arr.shape}")
        if arr.dtype.kind not in "biuf" or not np.all((arr == 0) | (arr == 1)):
            raise MemoryInputError(name, "expected 0/1 bits")
        return pack_bits(arr)

    def from_rows(self, rows: NDArray[np.uint64]) -> NDArray[np.uint8]:
        """Unpack rows of shape (..., n_words) to bits of shape (..., n_bits)."""
        return unpack_bits(rows, self.n_bits)

    def weight_masks(
        self, weights: NDArray[np.float64] | None
    ) -> tuple[NDArray[np.uint64], NDArray[np.float64]] | None:
        """Group per-bit ``weights`` (n_bits,) into (masks (n_classes, n_words), values)."""
        if weights is None:
            return None
        w = _as_float_vector(weights, self.n_bits, "weights")
        values = np.unique(w[w != 0])
        masks = np.stack([pack_bits(w == v) for v in values]) if len(values) else None
        if masks is None:
            return np.zeros((1, self.n_words), np.uint64), np.zeros(1)
        return masks, values

    def distances(
        self,
        rows: NDArray[np.uint64],
        query: NDArray[np.uint64],
        masks: Any = None,
    ) -> NDArray[np.float64] | NDArray[np.int32]:
        """Distances from ``query`` (n_words,) to ``rows`` (n, n_words): shape (n,)."""
        if masks is None:
            return hamming_distances(rows, query, backend=self.backend)
        return hamming_distances(
            rows, query, masks=masks[0], weights=masks[1], backend=self.backend
        )

    def keys(
        self,
        rows: NDArray[np.uint64],
        query: NDArray[np.uint64],
        masks: Any = None,
    ) -> NDArray[np.float64] | NDArray[np.int32]:
        """Monotone distance keys used for selection: for Hamming, the distances themselves."""
        return self.distances(rows, query, masks)

    @staticmethod
    def key_of(distance: float) -> float:
        """The key of a distance (identity for Hamming)."""
        return distance

    @staticmethod
    def distance_of(keys: NDArray[np.floating]) -> NDArray[np.float64]:
        """Distances from keys (identity for Hamming)."""
        return np.asarray(keys, dtype=np.float64)

    def random_rows(self, n: int, rng: np.random.Generator) -> NDArray[np.uint64]:
        """``n`` uniformly random addresses, shape (n, n_words)."""
        words = rng.integers(
            0, np.iinfo(np.uint64).max, size=(n, self.n_words), dtype=np.uint64, endpoint=True
        )
        tail = self.n_bits % 64
        if tail:  # bits past n_bits stay zero
            words[:, -1] &= np.uint64((1 << tail) - 1)
        return words

    def near_rows(
        self, center: NDArray[np.uint64], radius: float, n: int, rng: np.random.Generator
    ) -> NDArray[np.uint64]:
        """``n`` addresses at a uniformly drawn Hamming distance in [0, radius] of ``center``."""
        bits = np.repeat(self.from_rows(center)[None, :], n, axis=0)
        r_max = int(min(self.n_bits, max(0, np.floor(radius))))
        for row in bits:
            flips = rng.choice(self.n_bits, size=int(rng.integers(0, r_max + 1)), replace=False)
            row[flips] ^= 1
        return pack_bits(bits)

    def midpoint(
        self, a: NDArray[np.uint64], b: NDArray[np.uint64], rng: np.random.Generator
    ) -> NDArray[np.uint64]:
        """A row half-way between ``a`` and ``b``: each differing bit taken from either."""
        take_b = pack_bits(rng.integers(0, 2, size=self.n_bits, dtype=np.uint8))
        return (a & ~take_b) | (b & take_b)


@dataclass(frozen=True)
class RealSpace:
    """The real address space ``R^n_dims`` with (weighted) Euclidean distance.

    Attributes:
        n_dims: Number of real dimensions.
        dtype: Storage dtype of addresses (``"float64"`` or ``"float32"``).
        backend: Scan kernel backend.
    """

    n_dims: int
    dtype: str = "float64"
    backend: Backend = "auto"

    def __post_init__(self) -> None:
        if self.n_dims < 1:
            raise MemoryInputError("n_features", f"must be >= 1, got {self.n_dims}")
        if self.dtype not in ("float32", "float64"):
            raise MemoryInputError("dtype", f"must be float32 or float64, got {self.dtype}")

    @property
    def row_dtype(self) -> np.dtype:
        return np.dtype(self.dtype)

    @property
    def row_shape(self) -> tuple[int]:
        return (self.n_dims,)

    def to_row(self, x: ArrayLike, name: str = "address") -> NDArray[np.floating]:
        """Validate a finite vector of shape (n_dims,) and convert it to the storage dtype."""
        return _as_float_vector(x, self.n_dims, name).astype(self.dtype, copy=False)

    def from_rows(self, rows: NDArray[np.floating]) -> NDArray[np.float64]:
        return np.asarray(rows, dtype=np.float64)

    def weight_masks(self, weights: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
        """Validated per-dimension weights (n_dims,), or None for all ones."""
        if weights is None:
            return None
        w = _as_float_vector(weights, self.n_dims, "weights")
        if np.any(w < 0):
            raise MemoryInputError("weights", "must be >= 0")
        return w

    def distances(
        self,
        rows: NDArray[np.floating],
        query: NDArray[np.floating],
        masks: Any = None,
    ) -> NDArray[np.float64]:
        """Euclidean distances from ``query`` (n_dims,) to ``rows`` (n, n_dims): shape (n,)."""
        return np.sqrt(sq_euclidean_distances(rows, query, masks, backend=self.backend))

    def keys(
        self,
        rows: NDArray[np.floating],
        query: NDArray[np.floating],
        masks: Any = None,
    ) -> NDArray[np.float64]:
        """Squared distances: monotone in the distance, without the square root."""
        return sq_euclidean_distances(rows, query, masks, backend=self.backend)

    @staticmethod
    def key_of(distance: float) -> float:
        """The key (square) of a distance."""
        return distance * distance

    @staticmethod
    def distance_of(keys: NDArray[np.floating]) -> NDArray[np.float64]:
        """Distances from squared distances."""
        return np.sqrt(np.asarray(keys, dtype=np.float64))

    def random_rows(self, n: int, rng: np.random.Generator) -> NDArray[np.floating]:
        """``n`` standard-normal addresses, shape (n, n_dims)."""
        return rng.standard_normal((n, self.n_dims)).astype(self.dtype)

    def near_rows(
        self, center: NDArray[np.floating], radius: float, n: int, rng: np.random.Generator
    ) -> NDArray[np.floating]:
        """``n`` points drawn uniformly from the ball of ``radius`` around ``center``."""
        direction = rng.standard_normal((n, self.n_dims))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True) + 1e-300
        r = radius * rng.random(n) ** (1.0 / self.n_dims)
        return (center + direction * r[:, None]).astype(self.dtype)

    def midpoint(
        self, a: NDArray[np.floating], b: NDArray[np.floating], rng: np.random.Generator
    ) -> NDArray[np.floating]:
        return ((a.astype(np.float64) + b) / 2).astype(self.dtype)
