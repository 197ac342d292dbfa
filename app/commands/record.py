"""``telesdm record``: record the thesis' demonstration data set (Table 7.1) in lockstep.

Usage::

    telesdm record                          # 200 runs into ~/.cache/telesdm/dataset
    telesdm record --runs-skilled 2 --runs-unskilled 1 --tasks top_object bottom_object
    telesdm record --population hesitant --scene protocol/data/scene_many.toml --out data/h

Scripted operators (A skilled, B-E unskilled), or the subjects of one operator population,
perform the scene's tasks through the full pipeline against an embedded lockstep server.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from telesdm.client.devices.populations import POPULATIONS, profile_of
from telesdm.errors import ConfigError
from telesdm.protocol.dataset import default_dataset_dir
from telesdm.protocol.dataset_writer import DatasetExistsError
from telesdm.protocol.scene import Scene
from telesdm.recording import generate_dataset, population_table

__all__ = ["RecordConfig", "main"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class RecordConfig:
    """Settings of ``telesdm record``."""

    out: Path | None = field(
        default=None, metadata={"help": "data set directory (default: $TELESDM_CACHE/dataset)"}
    )
    rate_hz: float = field(default=10.0, metadata={"help": "sampling rate of the recording"})
    control_hz: float = field(default=100.0, metadata={"help": "teleop control rate"})
    runs_skilled: int = field(default=20, metadata={"help": "runs per task of subject A"})
    runs_unskilled: int = field(default=5, metadata={"help": "runs per task of subjects B-E"})
    tasks: tuple[str, ...] = field(default=(), metadata={"help": "tasks (default: all five)"})
    population: str = field(
        default="",
        metadata={
            "help": f"record subjects of this operator population ({', '.join(POPULATIONS)})"
            " instead of Table 7.1: --subjects of them, --runs-unskilled runs per task each"
        },
    )
    subjects: int = field(default=5, metadata={"help": "subjects of --population"})
    scene: Path | None = field(
        default=None, metadata={"help": "scene TOML for the server and operators (default: thesis)"}
    )
    seed: int = field(default=0, metadata={"help": "base seed"})
    progress: bool = field(default=True, metadata={"help": "show a progress bar"})
    replace: bool = field(
        default=False,
        metadata={
            "help": "record a new set over a complete one in --out (the old one stays in use"
            " until the new one is complete); a partial recording of the same runs is resumed"
            " without it"
        },
    )

    def __post_init__(self) -> None:
        if not 0 < self.rate_hz <= self.control_hz:
            raise ConfigError(
                "rate_hz", self.rate_hz, f"must be in (0, control_hz={self.control_hz}]"
            )
        if self.runs_skilled < 0 or self.runs_unskilled < 0:
            raise ConfigError("runs", (self.runs_skilled, self.runs_unskilled), "must be >= 0")
        if self.runs_skilled + self.runs_unskilled == 0:
            raise ConfigError(
                "runs", (self.runs_skilled, self.runs_unskilled), "nothing to record: all zero"
            )
        if self.population:
            profile_of(self.population)  # refuses an unknown one, naming the known ones
        if self.population and (self.subjects < 1 or self.runs_unskilled < 1):
            raise ConfigError(
                "subjects", (self.subjects, self.runs_unskilled), "--population needs >= 1 each"
            )
        known = Scene.load(self.scene).task_names
        unknown = [t for t in self.tasks if t not in known]
        if unknown:
            raise ConfigError("tasks", unknown[0], f"unknown task; choose from {known}")


def main(cfg: RecordConfig) -> int:
    """Record the data set; exit 0 if every run succeeded, 1 otherwise (it is saved anyway)."""

    unskilled = tuple((name, "unskilled", cfg.runs_unskilled) for name in "BCDE")
    table = (("A", "skilled", cfg.runs_skilled), *unskilled)
    if cfg.population:
        table = population_table(cfg.population, cfg.subjects, cfg.runs_unskilled)
    out = cfg.out or default_dataset_dir()
    try:
        trajs = generate_dataset(
            out,
            rate_hz=cfg.rate_hz,
            control_hz=cfg.control_hz,
            table=table,
            tasks=cfg.tasks or None,
            seed=cfg.seed,
            progress=cfg.progress,
            replace=cfg.replace,
            scene=cfg.scene,
        )
    except DatasetExistsError as exc:
        raise ConfigError(
            "out", str(out), "holds a complete data set; --replace records anew"
        ) from exc
    runs: Counter[tuple[str, str]] = Counter()
    ok: Counter[tuple[str, str]] = Counter()
    for t in trajs:
        runs[(t.task, t.skill)] += 1
        ok[(t.task, t.skill)] += int(t.success)
    for key in sorted(runs):
        print(f"{key[0]:<18} {key[1]:<10} {ok[key]:>3}/{runs[key]:<3} successful")
    print(f"{len(trajs)} trajectories written to {out}")
    return 0 if all(t.success for t in trajs) else 1
