"""A trained room localiser as a file: the training visits, settings and evidence weights.

:func:`train_rooms` visits every room on its training days (Table 8.1) and returns
:class:`TrainedRooms`; :func:`save_localiser` writes it as a ``.tsdm`` archive
(:mod:`telesdm.memory.persistence`: checksummed, written beside the target and renamed over it)
and :func:`load_localiser` reads it back, refusing a corrupt, foreign or inconsistent file with
:class:`~telesdm.memory.errors.CorruptMemoryFile` naming it. The fit is deterministic, so a
loaded localiser gives the saved one's beliefs exactly.

The crossmodal rule is the evidence rule of ``telesdm eval localisation`` (each partial cue's
error weighted by its leave-one-day-out reliability, :func:`~telesdm.mobile.localisation.
evidence_weights`), so the file keeps each visit's training day (since version 2: the array
``days`` and ``meta["combine"]``) and, since version 3, the weights that leave-one-day-out
fitted (``meta["evidence"]``, ``{"laser": w, "vision": w}``, under the checksum like the rest):
a load then fits the memories once instead of once more per training day (0.8 s instead of
2.6 s for the 91 visits of the 18 rooms). A version-2 file has no weights: it still loads and
its localiser refits them, as it always did. A version-1 file has no days: it still loads, with
the vector rule it was made for, and says so in a log line.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from telesdm.errors import ConfigError
from telesdm.memory.errors import CorruptMemoryFile
from telesdm.memory.persistence import load_archive, save_archive
from telesdm.mobile.cues import MODALITIES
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
VERSION = 3
"""Written; version 2 (no ``evidence``: refitted) and 1 (no ``days``, no ``combine``: the
vector rule) are still read."""
READS = (1, 2, 3)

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


def _evidence_problem(combine: object, evidence: object) -> str:
    """The problem of stored evidence weights (``evidence``: None or a mapping), or ``""``."""
    if evidence is None:
        return ""
    if combine != "evidence":
        return f"{evidence!r} with the {combine} rule: only the evidence rule has weights"
    if not isinstance(evidence, Mapping) or sorted(evidence) != sorted(MODALITIES):
        return f"{evidence!r}, expected {{'laser': w, 'vision': w}}"
    for k in MODALITIES:
        w = evidence[k]
        if isinstance(w, bool) or not isinstance(w, (int, float)):
            return f"{k} weight {w!r}: not a number"
        if not (math.isfinite(w) and w >= 0):
            return f"{k} weight {w!r}: expected a finite weight >= 0"
    return ""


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
        evidence: The evidence rule's weights as leave-one-day-out fitted them on ``days``
            (``{"laser": w, "vision": w}``, :meth:`with_evidence`), or None: :meth:`localiser`
            fits them (one fit per training day more).

    Raises:
        ConfigError: ``combine`` is not a rule, ``days`` does not fit it (one per visit;
            the evidence rule needs them, from two days at least), or ``evidence`` is not
            two finite weights >= 0 of the evidence rule.
    """

    X: NDArray[np.float64]
    y: NDArray[np.str_]
    office_seed: int
    vision_weight: float = 60.0
    radius: float = 0.0
    days: NDArray[np.int64] | None = None
    combine: LiveRule | None = None
    evidence: Mapping[str, float] | None = None

    def __post_init__(self) -> None:
        if self.days is not None:
            object.__setattr__(self, "days", np.asarray(self.days, dtype=np.int64))
        if self.combine is None:
            object.__setattr__(self, "combine", "vector" if self.days is None else "evidence")
        field, problem = _rule_problem(self.combine, self.days, len(self.y))
        if field:
            value = self.combine if field == "combine" else getattr(self.days, "shape", None)
            raise ConfigError(field, value, problem)
        problem = _evidence_problem(self.combine, self.evidence)
        if problem:
            raise ConfigError("evidence", self.evidence, problem)
        if self.evidence is not None:
            object.__setattr__(self, "evidence", {k: float(self.evidence[k]) for k in MODALITIES})

    @property
    def rooms(self) -> list[str]:
        """The rooms, sorted (the localiser's ``classes_``)."""
        return sorted(set(self.y.tolist()))

    def _model(self, sensing: Sensing | None) -> MultiSDMLocaliser:
        return MultiSDMLocaliser(
            modality_blocks(sensing or Sensing()),
            vision_weight=self.vision_weight,
            radius=self.radius,
            seed=self.office_seed,
            combine="evidence" if self.combine == "evidence" else "vector",
            evidence=self.evidence,
        )

    def localiser(self, sensing: Sensing | None = None) -> MultiSDMLocaliser:
        """The multi-SDM fitted on these visits (sum code, one SDM per room), reading
        crossmodal with ``combine``: the evidence rule with the stored ``evidence`` weights,
        or without them the weights of leave-one-day-out over ``days`` (one fit per training
        day more; :meth:`with_evidence` keeps them)."""
        evidence = self.combine == "evidence" and self.evidence is None
        return self._model(sensing).fit(self.X, self.y, days=self.days if evidence else None)

    def with_evidence(self, sensing: Sensing | None = None) -> TrainedRooms:
        """These visits with the evidence rule's weights fitted (leave-one-day-out over
        ``days``, without learning the memories); itself if it has them or reads with the
        vector rule. Its :meth:`localiser` is this one's, without the days-out fits."""
        if self.combine != "evidence" or self.evidence is not None:
            return self
        weights = self._model(sensing).fit_evidence(self.X, self.y, self.days)
        return replace(self, evidence=weights)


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
    visits keep their days, whichever ``combine`` reads them, and the evidence rule its
    fitted weights (:meth:`TrainedRooms.with_evidence`)."""
    plan = {r.name: range(r.n_train if days is None else days) for r in rooms}
    X, y, visits = collect(world, sensing, plan)
    day = np.array([v.day for v in visits], dtype=np.int64)
    trained = TrainedRooms(X, y, world.seed, vision_weight, radius, days=day, combine=combine)
    return trained.with_evidence(sensing)


def save_localiser(
    path: str | os.PathLike[str], trained: TrainedRooms, sensing: Sensing | None = None
) -> None:
    """Write ``trained`` to ``path`` atomically (its folder must exist), with the evidence
    rule's weights (fitted here on ``sensing``'s modalities if ``trained`` has none)."""
    trained = trained.with_evidence(sensing)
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
    if trained.evidence is not None:
        meta["evidence"] = dict(trained.evidence)
    arrays: dict[str, NDArray[Any]] = {"X": np.asarray(trained.X, np.float64), "y": labels}
    if trained.days is not None:
        arrays["days"] = trained.days
    save_archive(path, arrays, meta)


def load_localiser(path: str | os.PathLike[str], sensing: Sensing | None = None) -> TrainedRooms:
    """Read a file of :func:`save_localiser` (version 3; a version-2 file: no evidence
    weights, the localiser refits them; a version-1 file: no days, the vector rule, logged).

    Raises:
        CorruptMemoryFile: The file is missing, truncated or corrupted, is another kind of
            archive, its vectors do not fit ``sensing``, or its rule, days or evidence
            weights are missing or inconsistent (``path``, the field and the problem named).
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
    evidence: object = None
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
        if version >= 3:
            evidence = meta.get("evidence")
            if evidence is None and combine == "evidence":
                problem = "missing: a version-3 file of the evidence rule keeps its weights"
            else:
                problem = _evidence_problem(combine, evidence)
            if problem:
                raise CorruptMemoryFile(name, f"evidence: {problem}")
        elif combine == "evidence":
            log.info(
                "%s: a version-2 room localiser (no evidence weights): they are refitted by "
                "leave-one-day-out on each load; save it again to keep them",
                name,
            )
    return TrainedRooms(
        np.array(X, np.float64),
        y,
        seed,
        weight,
        radius,
        days=days,
        combine=combine,  # type: ignore[arg-type]  # checked by _rule_problem
        evidence=evidence,  # type: ignore[arg-type]  # checked by _evidence_problem
    )
