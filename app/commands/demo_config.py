"""Settings of ``telesdm demo`` (:class:`DemoConfig`), apart from the demo itself.

Importing it loads neither the simulation nor the viewer nor the SDM kernels, so the CLI builds
``telesdm demo --help`` and checks the flags quickly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig
from telesdm.protocol.scene import Scene

__all__ = ["DemoConfig"]


@dataclass(frozen=True, kw_only=True)
class DemoConfig:
    """Settings of ``telesdm demo``."""

    bus: BusConfig = field(default_factory=BusConfig)
    headless: bool = field(default=False, metadata={"help": "a scripted operator, no browser"})
    task: str = field(default="", metadata={"help": "headless: the operator's task"})
    skill: Literal["skilled", "unskilled"] = field(
        default="skilled", metadata={"help": "headless: the operator's skill"}
    )
    seed: int = field(default=7, metadata={"help": "headless: the operator's seed"})
    list_tasks: bool = field(default=False, metadata={"help": "print the task names and exit"})
    host: str = field(default="127.0.0.1", metadata={"help": "viewer HTTP host"})
    port: int = field(default=8080, metadata={"help": "viewer HTTP port"})
    memory: Path | None = field(
        default=None,
        metadata={"help": "intention memory file (default: <cache>/intent/memory.tsdm)"},
    )
    scene: Path | None = field(default=None, metadata={"help": "scene TOML (default: thesis)"})
    timeout_s: float = field(default=90.0, metadata={"help": "headless: give up after this long"})
    duration_s: float = field(default=0.0, metadata={"help": "viewer: stop after (0: never)"})

    def __post_init__(self) -> None:
        if self.headless and not self.task:
            raise ConfigError("task", "", "--headless needs --task (see --list-tasks)")
        if not self.timeout_s > 0:
            raise ConfigError("timeout_s", self.timeout_s, "must be > 0")
        if self.task:
            Scene.load(self.scene).task(self.task)  # names the known tasks
