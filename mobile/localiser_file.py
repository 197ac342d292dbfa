"""A trained room localiser as a file: the training visits and settings, refitted on load.

:func:`train_rooms` visits every room on its training days (Table 8.1) and returns
:class:`TrainedRooms`; :func:`save_localiser` writes it as a ``.tsdm`` archive
(:mod:`telesdm.memory.persistence`: checksummed, written beside the target and renamed over it)
and :func:`load_localiser` reads it back, refusing a corrupt, foreign or inconsistent file with
:class:`~telesdm.memory.errors.CorruptMemoryFile` naming it. The fit is deterministic, so a
loaded localiser gives the saved one's beliefs exactly.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from telesdm.memory.errors import CorruptMemoryFile
from telesdm.memory.persistence import load_archive, save_archive
from telesdm.mobile.layout import Room
from telesdm.mobile.localisation import MultiSDMLocaliser
from telesdm.mobile.visits import Sensing, collect, modality_blocks
from telesdm.mobile.world import OfficeWorld

__all__ = ["KIND", "TrainedRooms", "load_localiser", "save_localiser", "train_rooms"]

KIND = "telesdm.mobile.room_localiser"
VERSION = 1


@dataclass(frozen=True)
class TrainedRooms:
    """What a localiser file holds: the training visits and the localiser's settings.

    Attributes:
        X: Crossmodal vectors of the training visits, shape (n_visits, 722 + 36).
        y: Their rooms, shape (n_visits,).
        office_seed: The office they were taken in (the live base must run the same seed).
        vision_weight: Weight of the vision portion (Sect. 8.2.3).
        radius: SDM radius in units of the noise level, the mean distance between two
            visits of one room (0: every visit its own hard location).
    """

    X: NDArray[np.float64]
    y: NDArray[np.str_]
    office_seed: int
    vision_weight: float = 60.0
    radius: float = 0.0

    @property
    def rooms(self) -> list[str]:
        """The rooms, sorted (the localiser's ``classes_``)."""
        return sorted(set(self.y.tolist()))

    def localiser(self, sensing: Sensing | None = None) -> MultiSDMLocaliser:
        """The multi-SDM fitted on these visits (sum code, one SDM per room)."""
        blocks = modality_blocks(sensing or Sensing())
        return MultiSDMLocaliser(
            blocks, vision_weight=self.vision_weight, radius=self.radius, seed=self.office_seed
        ).fit(self.X, self.y)


def train_rooms(
    world: OfficeWorld,
    sensing: Sensing,
    rooms: Sequence[Room],
    *,
    days: int | None = None,
    vision_weight: float = 60.0,
    radius: float = 0.0,
) -> TrainedRooms:
    """Visit each room on days ``0..n-1`` (``n``: Table 8.1's count, or ``days``)."""
    plan = {r.name: range(r.n_train if days is None else days) for r in rooms}
    X, y, _ = collect(world, sensing, plan)
    return TrainedRooms(X, y, world.seed, vision_weight, radius)


def save_localiser(path: str | os.PathLike[str], trained: TrainedRooms) -> None:
    """Write ``trained`` to ``path`` atomically (its folder must exist)."""
    rooms = trained.rooms
    labels = np.array([rooms.index(r) for r in trained.y.tolist()], dtype=np.int32)
    meta = {
        "kind": KIND,
        "version": VERSION,
        "rooms": rooms,
        "office_seed": trained.office_seed,
        "vision_weight": trained.vision_weight,
        "radius": trained.radius,
    }
    save_archive(path, {"X": np.asarray(trained.X, np.float64), "y": labels}, meta)


def load_localiser(path: str | os.PathLike[str], sensing: Sensing | None = None) -> TrainedRooms:
    """Read a file of :func:`save_localiser`.

    Raises:
        CorruptMemoryFile: The file is missing, truncated or corrupted, is another kind of
            archive, or its vectors do not fit ``sensing`` (``path`` and the problem named).
    """
    name = str(path)
    arrays, meta = load_archive(path)
    if meta.get("kind") != KIND:
        raise CorruptMemoryFile(name, f"not a room localiser (kind {meta.get('kind')!r})")
    if meta.get("version") != VERSION:
        raise CorruptMemoryFile(
            name, f"room localiser version {meta.get('version')!r}, this telesdm reads {VERSION}"
        )
    s = sensing or Sensing()
    try:
        X, labels, rooms = arrays["X"], arrays["y"], list(meta["rooms"])
        weight, radius, seed = (
            float(meta["vision_weight"]),
            float(meta["radius"]),
            int(meta["office_seed"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CorruptMemoryFile(name, f"malformed room localiser: {exc!r}") from exc
    n = s.n_laser + s.n_vision
    if X.ndim != 2 or X.shape[1] != n or labels.shape != (len(X),):
        raise CorruptMemoryFile(
            name, f"vectors of shape {X.shape} and labels {labels.shape}; expected (n, {n}), (n,)"
        )
    if len(X) == 0 or labels.min() < 0 or labels.max() >= len(rooms) or not np.isfinite(X).all():
        raise CorruptMemoryFile(name, "labels outside the room list, or non-finite vectors")
    y = np.array(rooms)[labels]
    return TrainedRooms(np.array(X, np.float64), y, seed, weight, radius)
