"""Settings of the mobile base's processes: the office tour and the room localiser.

:class:`OfficeConfig` is ``telesdm server --scene office``'s ``--office-*`` flags;
:class:`LocaliseConfig` is ``telesdm localise``'s. Importing this module loads neither pybullet
nor the office (only the floor plan's data), so the CLI can build ``--help`` from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from telesdm.errors import ConfigError
from telesdm.mobile.layout import room_names
from telesdm.protocol.bus import BusConfig

__all__ = ["OFFICE_SCENE", "LocaliseConfig", "OfficeConfig"]

OFFICE_SCENE = "office"
"""The ``--scene`` value that runs the mobile base on the office floor instead of the arm."""


def _check_rooms(field_name: str, rooms: tuple[str, ...]) -> None:
    if len(set(rooms)) != len(rooms):
        raise ConfigError(field_name, rooms, "a room is named twice")
    for name in rooms:
        if name not in room_names():
            raise ConfigError(field_name, name, f"not a room of the office; have {room_names()}")


@dataclass(frozen=True, kw_only=True)
class OfficeConfig:
    """The office scene (``--scene office``): which office, which day, and the scripted tour."""

    seed: int = field(default=0, metadata={"help": "seed of the office (furniture, days)"})
    day: int = field(default=1000, metadata={"help": "the simulated day (training days are 0..6)"})
    rooms: tuple[str, ...] = field(
        default=(),
        metadata={"help": "the tour's rooms in order (default: all 18, west to east)"},
    )
    rate_hz: float = field(
        default=4.0, metadata={"help": "captures (scan + edge slices) per second"}
    )
    speed_m_s: float = field(default=0.5, metadata={"help": "driving speed on the tour"})
    turn_deg_s: float = field(default=45.0, metadata={"help": "turning rate on the spot"})
    spin_deg: float = field(default=360.0, metadata={"help": "turn at each capture point"})
    time_scale: float = field(
        default=1.0,
        metadata={"help": "tour seconds per wall-clock second (tests: faster)", "metavar": "VALUE"},
    )

    def __post_init__(self) -> None:
        _check_rooms("office.rooms", self.rooms)
        for name in ("rate_hz", "speed_m_s", "turn_deg_s", "time_scale"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"office.{name}", getattr(self, name), "must be > 0")
        if not self.spin_deg >= 0:
            raise ConfigError("office.spin_deg", self.spin_deg, "must be >= 0")


@dataclass(frozen=True, kw_only=True)
class LocaliseConfig:
    """Settings of ``telesdm localise``."""

    bus: BusConfig = field(default_factory=BusConfig)
    localiser: Path | None = field(
        default=None,
        metadata={
            "help": "localiser file (.tsdm): loaded if it exists, else trained and written "
            "there; none: trained in memory"
        },
    )
    retrain: bool = field(default=False, metadata={"help": "train even if the file exists"})
    office_seed: int = field(
        default=0, metadata={"help": "the office to train in (the base's --office-seed)"}
    )
    rooms: tuple[str, ...] = field(
        default=(), metadata={"help": "rooms to learn (default: all 18)"}
    )
    train_days: int = field(
        default=0, metadata={"help": "training visits per room (0: Table 8.1's, 3 to 7)"}
    )
    vision_weight: float = field(
        default=60.0, metadata={"help": "weight of the vision portion (Sect. 8.2.3)"}
    )
    radius: float = field(
        default=0.0,
        metadata={"help": "SDM radius, units of the median within-room distance"},
    )
    combine: Literal["evidence", "vector"] = field(
        default="evidence",
        metadata={
            "help": "crossmodal rule when training: evidence (each cue's error weighted by its"
            " leave-one-day-out reliability, as telesdm eval localisation) or vector (the"
            " weighted vector, Sect. 8.2.3); a loaded file keeps its own"
        },
    )
    cue: Literal["crossmodal", "laser", "vision"] = field(
        default="crossmodal", metadata={"help": "the partial cue read (Sect. 8.2.3)"}
    )
    train_only: bool = field(default=False, metadata={"help": "train, write --localiser and exit"})

    def __post_init__(self) -> None:
        _check_rooms("rooms", self.rooms)
        if self.train_days < 0:
            raise ConfigError("train_days", self.train_days, "must be >= 0")
        if not self.vision_weight >= 0:
            raise ConfigError("vision_weight", self.vision_weight, "must be >= 0")
        if not self.radius >= 0:
            raise ConfigError("radius", self.radius, "must be >= 0")
        if self.train_only and self.localiser is None:
            raise ConfigError("localiser", None, "--train-only needs a file to write")
