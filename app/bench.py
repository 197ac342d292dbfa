"""Run one of the benchmark scripts in ``benchmarks/`` (they are not installed with the package).

Usage::

    telesdm bench --name ik -- --n 1000     # flags after -- go to the script
"""

from __future__ import annotations

import runpy
import sys
from dataclasses import dataclass, field
from pathlib import Path

from telesdm.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    """Which benchmark to run, and where the ``benchmarks/`` folder is."""

    name: str = field(default="ik", metadata={"help": "benchmark: ik, memory, loop or intent"})
    dir: Path = field(
        default=Path("benchmarks"), metadata={"help": "folder of bench_<name>.py scripts"}
    )
    args: tuple[str, ...] = field(default=(), metadata={"help": "arguments passed to the script"})


def main(cfg: BenchConfig) -> int:
    """Run ``<dir>/bench_<name>.py`` with ``cfg.args`` as its command line."""
    script = cfg.dir / f"bench_{cfg.name}.py"
    if not script.is_file():
        known = sorted(p.stem.removeprefix("bench_") for p in cfg.dir.glob("bench_*.py"))
        hint = "none (run from the repository root, or pass --dir)"
        raise ConfigError("name", cfg.name, f"no {script}; known: {known or hint}")
    sys.argv = [str(script), *cfg.args]
    runpy.run_path(str(script), run_name="__main__")
    return 0
