"""Content stores of the hard locations: Kanerva counters, Furber bits, or real vectors.

One store holds one content row per hard location, in a capacity-doubling buffer whose first
``n`` rows are live. A read averages the rows of the active locations (Algorithm 1); binary
stores threshold the average. Locations never written in a store do not vote in its reads.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from telesdm.memory.errors import MemoryInputError
from telesdm.memory.kernels import bit_counts
from telesdm.memory.spaces import pack_bits

__all__ = ["BitStorage", "CounterStorage", "RealStorage", "Storage", "make_storage"]


class Storage:
    """Base class: a growable (capacity, width) buffer plus per-location write counts."""

    kind: ClassVar[str] = ""

    def __init__(self, width: int, capacity: int = 16) -> None:
        if width < 1:
            raise MemoryInputError("width", f"must be >= 1, got {width}")
        self.width = width
        self.n = 0
        self.data = np.zeros((capacity, self._row_width()), dtype=self._dtype())
        self.writes = np.zeros(capacity, dtype=np.int64)  # (capacity,) writes per location

    def _row_width(self) -> int:
        return self.width

    def _dtype(self) -> np.dtype:
        raise NotImplementedError

    # -- structure, kept in step with the address array by the SDM --------------------------
    def append(self, count: int) -> None:
        """Add ``count`` empty locations at the end."""
        need = self.n + count
        if need > len(self.data):
            cap = max(need, 2 * len(self.data))
            data = np.zeros((cap, self.data.shape[1]), dtype=self.data.dtype)
            data[: self.n] = self.data[: self.n]
            writes = np.zeros(cap, dtype=np.int64)
            writes[: self.n] = self.writes[: self.n]
            self.data, self.writes = data, writes
        self.data[self.n : need] = 0
        self.writes[self.n : need] = 0
        self.n = need

    def swap_remove(self, i: int) -> None:
        """Remove location ``i`` by moving the last location into its slot."""
        last = self.n - 1
        self.data[i] = self.data[last]
        self.writes[i] = self.writes[last]
        self.n = last

    def merge(self, i: int, j: int) -> None:
        """Put into slot ``i`` the combination of locations ``i`` and ``j``: the write-weighted
        average of real contents, the (saturating) sum of counters, the bits of the more
        written one; the write counts add."""
        wi, wj = self.writes[i], self.writes[j]
        if wi + wj > 0:
            self.data[i] = self._merged(i, j, wi, wj)
        self.writes[i] = wi + wj

    def _merged(self, i: int, j: int, wi: int, wj: int) -> NDArray[Any]:
        raise NotImplementedError

    def erase(self, idx: NDArray[np.int64]) -> None:
        """Clear the contents of locations ``idx`` (they stay, empty)."""
        self.data[idx] = 0
        self.writes[idx] = 0

    # -- access -------------------------------------------------------------------------------
    def write(self, idx: NDArray[np.int64], value: NDArray[Any]) -> None:
        """Store ``value`` (width,) into locations ``idx`` (m,)."""
        raise NotImplementedError

    def sums(self, idx: NDArray[np.int64]) -> tuple[NDArray[np.float64], int]:
        """Sum over the written locations among ``idx`` of their content, and their count."""
        raise NotImplementedError

    def finish(self, total: NDArray[np.float64], count: float) -> NDArray[Any] | None:
        """Turn summed contents into the read value (None when no location voted)."""
        raise NotImplementedError

    def read(self, idx: NDArray[np.int64]) -> NDArray[Any] | None:
        """Algorithm 1: the average of the active locations' content (thresholded if binary)."""
        total, count = self.sums(idx)
        return self.finish(total, count)

    # -- persistence ----------------------------------------------------------------------------
    def state(self, prefix: str) -> dict[str, NDArray[Any]]:
        return {
            f"{prefix}data": self.data[: self.n].copy(),
            f"{prefix}writes": self.writes[: self.n].copy(),
        }

    def load_state(self, arrays: dict[str, NDArray[Any]], prefix: str) -> None:
        data, writes = arrays[f"{prefix}data"], arrays[f"{prefix}writes"]
        if data.shape != (len(writes), self.data.shape[1]) or data.dtype != self.data.dtype:
            raise MemoryInputError(
                f"{prefix}data", f"shape/dtype {data.shape}/{data.dtype} do not fit"
            )
        self.n = 0
        self.append(len(writes))
        self.data[: self.n] = data
        self.writes[: self.n] = writes


class RealStorage(Storage):
    """Real vectors updated by Eq. 5.3, ``x' <- x' + alpha (x - x')``; a read is the mean.

    ``alpha=None`` uses ``1 / n_writes`` (the running mean of everything written to a location);
    an empty location takes the first value as written.
    """

    kind = "real"

    def __init__(self, width: int, capacity: int = 16, alpha: float | None = None) -> None:
        if alpha is not None and not 0.0 < alpha <= 1.0:
            raise MemoryInputError("alpha", f"must be in (0, 1], got {alpha}")
        self.alpha = alpha
        super().__init__(width, capacity)

    def _dtype(self) -> np.dtype:
        return np.dtype(np.float64)

    def write(self, idx: NDArray[np.int64], value: NDArray[Any]) -> None:
        self.writes[idx] += 1
        w = self.writes[idx]
        rate = 1.0 / w if self.alpha is None else np.where(w == 1, 1.0, self.alpha)
        self.data[idx] += np.asarray(rate, dtype=np.float64).reshape(-1, 1) * (
            value - self.data[idx]
        )

    def _merged(self, i: int, j: int, wi: int, wj: int) -> NDArray[Any]:
        return (wi * self.data[i] + wj * self.data[j]) / (wi + wj)

    def sums(self, idx: NDArray[np.int64]) -> tuple[NDArray[np.float64], int]:
        live = idx[self.writes[idx] > 0]
        return self.data[live].sum(axis=0), len(live)

    def finish(self, total: NDArray[np.float64], count: float) -> NDArray[Any] | None:
        return None if count == 0 else total / count


class CounterStorage(Storage):
    """Kanerva's counters (Sect. 3.2.1): +1 for a 1, -1 for a 0, saturating, never wrapping.

    Counters saturate at ``+-(2**(counter_bits-1) - 1)``. A read's bit ``i`` is 1 iff the sum of
    the active locations' counters is > 0 (Eq. 3.10; a tie reads 0).
    """

    kind = "counter"

    def __init__(self, width: int, capacity: int = 16, counter_bits: int = 8) -> None:
        if counter_bits not in (8, 16):
            raise MemoryInputError("counter_bits", f"must be 8 or 16, got {counter_bits}")
        self.counter_bits = counter_bits
        self.limit = 2 ** (counter_bits - 1) - 1
        super().__init__(width, capacity)

    def _dtype(self) -> np.dtype:
        return np.dtype(np.int8 if self.counter_bits == 8 else np.int16)

    def write(self, idx: NDArray[np.int64], value: NDArray[Any]) -> None:
        step = 2 * np.asarray(value, dtype=np.int32) - 1  # (width,) +1 for a 1, -1 for a 0
        updated = self.data[idx].astype(np.int32) + step
        self.data[idx] = np.clip(updated, -self.limit, self.limit)
        self.writes[idx] += 1

    def _merged(self, i: int, j: int, wi: int, wj: int) -> NDArray[Any]:
        total = self.data[i].astype(np.int32) + self.data[j]
        return np.clip(total, -self.limit, self.limit)

    def sums(self, idx: NDArray[np.int64]) -> tuple[NDArray[np.float64], int]:
        live = idx[self.writes[idx] > 0]
        return self.data[live].sum(axis=0, dtype=np.int64).astype(np.float64), len(live)

    def finish(self, total: NDArray[np.float64], count: float) -> NDArray[Any] | None:
        return None if count == 0 else (total > 0).astype(np.uint8)


class BitStorage(Storage):
    """Furber's single-bit storage, bit-packed (Sect. 5.2.1.1): a write overwrites the row.

    A read averages the active rows and thresholds at 0.5 (a mean > 0.5 reads 1).
    """

    kind = "bit"

    def _row_width(self) -> int:
        return -(-self.width // 64)

    def _dtype(self) -> np.dtype:
        return np.dtype(np.uint64)

    def write(self, idx: NDArray[np.int64], value: NDArray[Any]) -> None:
        self.data[idx] = pack_bits(value)
        self.writes[idx] += 1

    def _merged(self, i: int, j: int, wi: int, wj: int) -> NDArray[Any]:
        return self.data[i] if wi >= wj else self.data[j]

    def sums(self, idx: NDArray[np.int64]) -> tuple[NDArray[np.float64], int]:
        live = idx[self.writes[idx] > 0]
        return bit_counts(self.data, live, self.width).astype(np.float64), len(live)

    def finish(self, total: NDArray[np.float64], count: float) -> NDArray[Any] | None:
        return None if count == 0 else (total / count > 0.5).astype(np.uint8)


def make_storage(
    kind: str, width: int, *, alpha: float | None = None, counter_bits: int = 8
) -> Storage:
    """Build a store by name: ``"real"``, ``"counter"`` or ``"bit"``."""
    if kind == "real":
        return RealStorage(width, alpha=alpha)
    if kind == "counter":
        return CounterStorage(width, counter_bits=counter_bits)
    if kind == "bit":
        return BitStorage(width)
    raise MemoryInputError("storage", f"unknown storage {kind!r}; choose real, counter or bit")
