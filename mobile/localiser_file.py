"""A trained room localiser as a file: the training visits and settings, refitted on load.

:func:`train_rooms` visits every room on its training days (Table 8.1) and returns
:class:`TrainedRooms`; :func:`save_localiser` writes it as a ``.tsdm`` archive
(:mod:`telesdm.memory.persistence`: checksummed, written beside the target and renamed over it)
and :func:`load_localiser` reads it back, refusing a corrupt, foreign or inconsistent file with
:class:`~telesdm.memory.errors.CorruptMemoryFile` naming it. The fit is deterministic, so a
loaded localiser gives the saved one's beliefs exactly.

The crossmodal rule is the evidence rule of ``telesdm eval localisation`` (each partial cue's
error weighted by its leave-one-day-out reliability, :func:`~telesdm.mobile.localisation.
evidence_weights`), so the file keeps each visit's training day (version 2: the array ``days``
and ``meta["combine"]``). A version-1 file has no days: it still loads, with the vector rule it
was made for, and says so in a log line.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from telesdm.errors import ConfigError
from telesdm.memory.errors import CorruptMemoryFile
from telesdm.memory.persistence import load_archive, save_archive
from telesdm.mobile.layout import Room
from telesdm.mobile.localisation import MultiSDMLocaliser
from telesdm.mobile.visits import Sensing, collect, modality_blocks
from telesdm.mobile.world import OfficeWorld

__all__ = [
    "KIND",
    "LIVE_RULES",
    "LiveRule",
    "TrainedRooms",
    "load_localiser",
    "save_localiser",
    "train_rooms",
]

log = logging.getLogger(__name__)

KIND = "telesdm.mobile.room_localiser"
VERSION = 2
"""Written; version 1 (no ``days``, no ``combine``: the vector rule) is still read."""
READS = (1, 2)

LiveRule = Literal["evidence", "vector"]
LIVE_RULES: tuple[LiveRule, ...] = get_args(LiveRule)
"""The crossmodal rules a localiser file can hold (the first is the default)."""


def _rule_problem(combine: object, days: NDArray[np.int64] | None, n: int) -> tuple[str, str]:
    """``(field, problem)`` of an inconsistent rule and days, or ``("", "")``."""
    if combine not in LIVE_RULES:
        return "combine", f"{combine!r}, expected one of {list(LIVE_RULES)}"
    if days is None:
        if combine == "evidence":
            return "days", "missing: the evidence rule needs each visit's training day"
        return "", ""
    if days.shape != (n,):
        return "days", f"shape {days.shape}, expected ({n},): one day per visit"
    if combine == "evidence" and len(np.unique(days)) < 2:
        return "days", "one training day: the evidence rule needs two to leave one out"
    return "", ""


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
        days: The training day of each visit, shape (n_visits,), or None.
        combine: The crossmodal rule: ``"evidence"`` (needs ``days``; the partial cues' errors
            weighted by :func:`~telesdm.mobile.cues.evidence_weights` of their
            leave-one-day-out margins) or ``"vector"`` (the weighted crossmodal vector, Sect.
            8.2.3); None: evidence with ``days``, else vector.

    Raises:
        ConfigError: ``combine`` is not a rule, or ``days`` does not fit it (one per visit;
            the evidence rule needs them, from two days at least).
    """

    X: NDArray[np.float64]
    y: NDArray[np.str_]
    office_seed: int
    vision_weight: float = 60.0
    radius: float = 0.0
    days: NDArray[np.int64] | None = None
    combine: LiveRule | None = None

    def __post_init__(self) -> None:
        if self.days is not None:
            object.__setattr__(self, "days", np.asarray(self.days, dtype=np.int64))
        if self.combine is None:
            object.__setattr__(self, "combine", "vector" if self.days is None else "evidence")
        field, problem = _rule_problem(self.combine, self.days, len(self.y))
        if field:
            value = self.combine if field == "combine" else getattr(self.days, "shape", None)
            raise ConfigError(field, value, problem)

    @property
    def rooms(self) -> list[str]:
        """The rooms, sorted (the localiser's ``classes_``)."""
        return sorted(set(self.y.tolist()))

    def localiser(self, sensing: Sensing | None = None) -> MultiSDMLocaliser:
        """The multi-SDM fitted on these visits (sum code, one SDM per room), reading
        crossmodal with ``combine`` (the evidence rule's weights by leave-one-day-out over
        ``days``: one fit per training day more)."""
        blocks = modality_blocks(sensing or Sensing())
        evidence = self.combine == "evidence"
        return MultiSDMLocaliser(
            blocks,
            vision_weight=self.vision_weight,
            radius=self.radius,
            seed=self.office_seed,
            combine="evidence" if evidence else "vector",
        ).fit(self.X, self.y, days=self.days if evidence else None)


def train_rooms(
    world: OfficeWorld,
    sensing: Sensing,
    rooms: Sequence[Room],
    *,
    days: int | None = None,
    vision_weight: float = 60.0,
    radius: float = 0.0,
    combine: LiveRule = "evidence",
) -> TrainedRooms:
    """Visit each room on days ``0..n-1`` (``n``: Table 8.1's count, or ``days``); the
    visits keep their days, whichever ``combine`` reads them."""
    plan = {r.name: range(r.n_train if days is None else days) for r in rooms}
    X, y, visits = collect(world, sensing, plan)
    day = np.array([v.day for v in visits], dtype=np.int64)
    return TrainedRooms(X, y, world.seed, vision_weight, radius, days=day, combine=combine)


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
        "combine": trained.combine,
    }
    arrays: dict[str, NDArray[Any]] = {"X": np.asarray(trained.X, np.float64), "y": labels}
    if trained.days is not None:
        arrays["days"] = trained.days
    save_archive(path, arrays, meta)


def load_localiser(path: str | os.PathLike[str], sensing: Sensing | None = None) -> TrainedRooms:
    """Read a file of :func:`save_localiser` (version 2, or a version-1 file: no days, the
    vector rule, logged).

    Raises:
        CorruptMemoryFile: The file is missing, truncated or corrupted, is another kind of
            archive, its vectors do not fit ``sensing``, or its rule or days are missing or
            inconsistent (``path``, the field and the problem named).
    """
    name = str(path)
    arrays, meta = load_archive(path)
    if meta.get("kind") != KIND:
        raise CorruptMemoryFile(name, f"not a room localiser (kind {meta.get('kind')!r})")
    version = meta.get("version")
    if version not in READS:
        raise CorruptMemoryFile(
            name, f"room localiser version {version!r}, this telesdm reads {list(READS)}"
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
    days: NDArray[np.int64] | None = None
    if version == 1:
        combine: object = "vector"
        log.warning(
            "%s: a version-1 room localiser (no training days): crossmodal read with the "
            "vector rule at vision weight %g; retrain (telesdm localise --retrain) for the "
            "evidence rule",
            name,
            weight,
        )
    else:
        combine = meta.get("combine")
        if "days" in arrays:
            raw = arrays["days"]
            if raw.dtype.kind not in "iu":
                raise CorruptMemoryFile(name, f"days: dtype {raw.dtype}, expected integers")
            days = np.array(raw, dtype=np.int64)
        field, problem = _rule_problem(combine, days, len(X))
        if field:
            raise CorruptMemoryFile(name, f"{field}: {problem}")
    return TrainedRooms(
        np.array(X, np.float64),
        y,
        seed,
        weight,
        radius,
        days=days,
        combine=combine,  # type: ignore[arg-type]  # checked by _rule_problem
    )
