"""Settings of the intention service ``telesdm intent`` (:class:`IntentConfig`).

Every field is a ``telesdm intent`` flag (``--publish-hz``, ``--lease-ms``, ...) and a key of
the ``[intent]`` table of a ``--config`` TOML file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig
from telesdm.protocol.dataset import default_cache_dir

__all__ = ["IntentConfig", "default_memory_path"]


def default_memory_path() -> Path:
    """``<cache>/intent/memory.tsdm``: where the memory lives unless ``--memory`` says."""

    return default_cache_dir() / "intent" / "memory.tsdm"


@dataclass(frozen=True, kw_only=True)
class IntentConfig:
    """Settings of the intention service.

    There is no takeover threshold here: the one threshold is the operator's teleop loop's
    :attr:`~telesdm.client.teleop.TeleopConfig.takeover_m` (metres of stylus motion), which
    cancels the completion and takes the lease back.
    """

    bus: BusConfig = field(default_factory=BusConfig)
    memory: Path | None = field(
        default=None,
        metadata={
            "help": "memory file (default: <cache>/intent/memory.tsdm); a corrupt one is renamed"
            " to <file>.corrupt and the last good copy is used"
        },
    )
    data: tuple[Path, ...] = field(
        default=(),
        metadata={
            "metavar": "PATH",
            "help": "data sets to train from, together, when there is no memory yet (default:"
            " the one in the cache, recorded first if missing; a --data that is not a data set"
            " is an error)",
        },
    )
    demos: Path | None = field(
        default=None, metadata={"help": "folder of taught demonstrations to learn (default: cache)"}
    )
    publish_hz: float = field(default=20.0, metadata={"help": "estimate publication rate"})
    history: int = field(default=600, metadata={"help": "estimates kept for history queries"})
    speed_scale: float = field(
        default=0.3,
        metadata={
            "help": "completion speed as a share of the joint speed limits, in (0, 1]",
            "metavar": "FRACTION",
        },
    )
    accel_rad_s2: float = field(
        default=2.0,
        metadata={"help": "joint acceleration limit of the completion, rad/s^2 (every joint)"},
    )
    home_rad: float = field(
        default=0.05,
        metadata={
            "help": "a new trajectory starts when the arm, after leaving home by more than"
            " twice this, is back within it on every joint (largest per-joint deviation from"
            " the home pose) and at rest; until then no new offer follows a completion"
        },
    )
    lease_ms: int = field(
        default=2000,
        metadata={
            "help": "control lease asked for while completing, ms (renewed every quarter of it;"
            " the server may shorten it): how long the arm stays claimed if the service dies"
        },
    )
    lease_wait_s: float = field(
        default=3.0, metadata={"help": "how long an accepted completion waits for the lease"}
    )
    shipped_memory: bool = field(
        default=True,
        metadata={
            "help": "without a memory file and without --data, start from the memory shipped"
            " for the default scene (joints); what it learns is saved to --memory"
        },
    )
    record_if_missing: bool = field(
        default=True,
        metadata={
            "help": "record the data set into the cache (telesdm record, a few minutes) if"
            " there is no memory to start from, no cached data set and no --data"
        },
    )
    train_only: bool = field(
        default=False,
        metadata={
            "help": "train a memory on --data, write it to --memory and exit (how the"
            " shipped memory is built)"
        },
    )
    modalities: tuple[str, ...] = field(
        default=("joints",),
        metadata={
            "help": "state features a new memory stores: joints (the thesis'; completion"
            " replays them), tool_pose (a stored memory keeps its own)"
        },
    )
    read: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "state fields a new memory reads to recognise the task (q, tool_pos,"
            " tool_quat); the others are stored for completion only (default: all of them)."
            " --modalities joints tool_pose --read tool_pos reads where the tool goes,"
            " whatever the arm's posture and the tool's orientation",
        },
    )
    keyframes: int = field(
        default=40,
        metadata={
            "help": "keyframes per demonstration of a new memory (MultiSDMClassifier"
            " n_keyframes): more keep a completion closer to the demonstrated path when the"
            " demonstrations are long (the shipped memory: 80)"
        },
    )
    learn_confirmed: bool = field(
        default=True, metadata={"help": "learn trajectories whose completion succeeded"}
    )

    def __post_init__(self) -> None:
        if self.train_only and (not self.data or self.memory is None):
            raise ConfigError(
                "train_only", self.train_only, "needs --data (a data set) and --memory (the file)"
            )
        if self.keyframes < 2:
            raise ConfigError("keyframes", self.keyframes, "must be >= 2")
        if not self.publish_hz > 0:
            raise ConfigError("publish_hz", self.publish_hz, "must be > 0")
        if not self.lease_ms > 0:
            raise ConfigError("lease_ms", self.lease_ms, "must be > 0")
        if not (self.accel_rad_s2 > 0 and np.isfinite(self.accel_rad_s2)):
            raise ConfigError("accel_rad_s2", self.accel_rad_s2, "must be > 0 and finite")
        if not 0 < self.speed_scale <= 1:
            raise ConfigError("speed_scale", self.speed_scale, "must be in (0, 1]")
        if (
            not self.modalities
            or self.modalities[0] != "joints"
            or not set(self.modalities) <= {"joints", "tool_pose"}
        ):
            raise ConfigError("modalities", self.modalities, "joints first, optionally tool_pose")
        fields = {"q"} | ({"tool_pos", "tool_quat"} if "tool_pose" in self.modalities else set())
        if not set(self.read) <= fields:
            raise ConfigError("read", self.read, f"a subset of {sorted(fields)}")

    def reading(self) -> tuple[str, ...] | None:
        """The fields a new memory reads: ``read``; ``None``: every modality."""
        return self.read or None
