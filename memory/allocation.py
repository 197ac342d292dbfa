"""Where hard locations come from: fixed at random (Kanerva) or allocated on demand.

:class:`DynamicAllocation` is Ratitch and Precup's randomised reallocation (2004), the thesis'
default (Sect. 3.5.3, 5.1.1): an input that activates fewer than F locations gets new ones near
it, kept apart by the similarity condition (Eq. 3.11), and a size cap forgets by removing or
merging locations. See ``docs/memory.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from telesdm.memory.errors import MemoryInputError

if TYPE_CHECKING:
    from telesdm.memory.sdm import SDM

__all__ = ["CapacityPolicy", "DynamicAllocation", "min_separation"]

CapacityPolicy = Literal["remove", "merge"]


def min_separation(min_active: int, radius: float) -> float:
    """Smallest distance two hard locations may have under Eq. 3.11.

    With the similarity ``mu(a, b) = max(0, 1 - d(a, b) / r)``, the condition
    ``mu <= 1 - 1/(F-1)`` (F >= 3) or ``mu <= 0.5`` (F = 2) reads ``d(a, b) >= r / (F - 1)``
    (``r / 2`` for F = 2); for F = 1 it is 0 (never on top of an existing location).
    """
    if min_active >= 3:
        return radius / (min_active - 1)
    if min_active == 2:
        return radius / 2
    return 0.0


@dataclass
class DynamicAllocation:
    """Ratitch and Precup's randomised reallocation (Sect. 3.5.3, 5.1.1).

    The memory starts empty. When an input ``x`` activates ``F' < F = min_active`` locations
    within ``radius`` r, up to ``F - F'`` are added: one centred at ``x``, then random points of
    the ball of radius r around ``x``, each only if it keeps :func:`min_separation` from every
    location. At ``max_locations`` room is first made for each one: ``"remove"`` drops a random
    location outside the ball of ``x`` with its contents; ``"merge"`` replaces a random location
    and its nearest neighbour by their midpoint, contents combined
    (:meth:`~telesdm.memory.storage.Storage.merge`). Both forget gradually.

    Attributes:
        min_active: F, the least number of locations each input should activate (>= 1).
        radius: Allocation radius r, in the distance units of the address space (>= 0).
        max_locations: Size cap (>= 1).
        at_capacity: ``"remove"`` or ``"merge"``.
        tries: Random candidates drawn per missing location before giving up.
    """

    min_active: int = 1
    radius: float = 0.0
    max_locations: int = 10_000
    at_capacity: CapacityPolicy = "remove"
    tries: int = 8

    def __post_init__(self) -> None:
        if self.min_active < 1:
            raise MemoryInputError("min_active", f"must be >= 1, got {self.min_active}")
        if self.radius < 0 or not np.isfinite(self.radius):
            raise MemoryInputError("radius", f"must be finite and >= 0, got {self.radius}")
        if self.max_locations < 1:
            raise MemoryInputError("max_locations", f"must be >= 1, got {self.max_locations}")
        if self.at_capacity not in ("remove", "merge"):
            raise MemoryInputError(
                "at_capacity", f"must be remove or merge, got {self.at_capacity!r}"
            )

    def allocate(
        self, sdm: SDM, row: NDArray[Any], keys: NDArray[Any], rng: np.random.Generator
    ) -> NDArray[Any]:
        """Add locations for input ``row`` if it activates fewer than F.

        Distances are compared as the space's monotone keys (squared for Euclidean) under the
        memory's default weights.

        Args:
            sdm: The memory to grow.
            row: The input address in storage form, shape ``space.row_shape``.
            keys: Distance keys from ``row`` to the current locations, shape (n_locations,).
            rng: The memory's random generator.

        Returns:
            Distance keys from ``row`` to the locations after allocation.
        """
        space, masks = sdm.space, sdm._default_masks
        r_key = space.key_of(self.radius)
        have = int(np.count_nonzero(keys <= r_key))
        need = self.min_active - have
        if need <= 0:
            return keys
        sep_key = space.key_of(min_separation(self.min_active, self.radius))
        candidates = [row[None, ...]]
        if self.radius > 0 and self.min_active > 1:
            candidates.append(space.near_rows(row, self.radius, need * self.tries, rng))
        accepted: list[NDArray[Any]] = []
        for cand in np.concatenate(candidates):
            if len(accepted) == need:
                break
            k_old = space.keys(sdm.rows, cand, masks) if sdm.n_locations else np.empty(0)
            if self.min_active == 1:
                ok = k_old.size == 0 or k_old.min() > r_key
            else:
                ok = k_old.size == 0 or k_old.min() >= sep_key
            if ok and accepted:
                k_new = space.keys(np.stack(accepted), cand, masks)
                ok = bool(k_new.min() >= sep_key and k_new.min() > 0)
            if ok:
                accepted.append(cand)
        if not accepted:
            return keys
        # At the cap: make room for all of them ("the corresponding number", Sect. 3.5.3).
        for _ in range(sdm.n_locations + len(accepted) - self.max_locations):
            if not self._make_room(sdm, row, rng):
                break
        room = self.max_locations - sdm.n_locations
        if room > 0:
            sdm.add_locations(np.stack(accepted[:room]))
        return space.keys(sdm.rows, row, masks)

    def _make_room(self, sdm: SDM, row: NDArray[Any], rng: np.random.Generator) -> bool:
        space, masks = sdm.space, sdm._default_masks
        if self.at_capacity == "remove":
            keys = space.keys(sdm.rows, row, masks)
            inactive = np.flatnonzero(keys > space.key_of(self.radius))
            if inactive.size == 0:
                return False
            sdm.remove_location(int(rng.choice(inactive)))
            return True
        if sdm.n_locations < 2:
            return False
        i = int(rng.integers(sdm.n_locations))
        k_i = space.keys(sdm.rows, sdm.rows[i], masks).astype(np.float64)  # binary keys: int
        k_i[i] = np.inf
        sdm.merge_locations(i, int(np.argmin(k_i)), rng)
        return True
