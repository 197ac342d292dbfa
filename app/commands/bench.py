"""Run one of the benchmark scripts in ``benchmarks/`` (they are not installed with the package).

Usage::

    telesdm bench --name ik -- --n 1000     # flags after -- go to the script

The benchmarks' baselines need the ``bench`` extra (``pip install 'telesdm[bench]'``: pin-pink
and daqp for ``ik``, dtaidistance for ``intent``); a missing module is one line, not a traceback.
"""

from __future__ import annotations

import importlib.util
import runpy
import sys
from dataclasses import dataclass, field
from pathlib import Path

from telesdm.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    """Which benchmark to run, and where the ``benchmarks/`` folder is."""

    name: str = field(
        default="ik",
        metadata={
            "help": "benchmark: ik, memory, loop, intent or gil (benchmarks/bench_<name>.py)"
        },
    )
    dir: Path = field(
        default=Path("benchmarks"), metadata={"help": "folder of bench_<name>.py scripts"}
    )
    args: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "arguments passed to the script; ones that start with - go after a bare --"
            " instead (telesdm bench --name ik -- --n 1000)"
        },
    )


NEEDS: dict[str, tuple[str, ...]] = {"ik": ("pink", "daqp"), "intent": ("dtaidistance",)}
"""The optional modules (all in ``telesdm[bench]``) each benchmark imports."""

_EXTRA = "pip install 'telesdm[bench]'"
_BENCH_MODULES = frozenset({"pink", "daqp", "dtaidistance"})


def main(cfg: BenchConfig) -> int:
    """Run ``<dir>/bench_<name>.py`` with ``cfg.args`` as its command line.

    Raises:
        ConfigError: No such script, or it needs a module that is not installed.
    """
    script = cfg.dir / f"bench_{cfg.name}.py"
    if not script.is_file():
        known = sorted(p.stem.removeprefix("bench_") for p in cfg.dir.glob("bench_*.py"))
        hint = "none (run from the repository root, or pass --dir)"
        raise ConfigError("name", cfg.name, f"no {script}; known: {known or hint}")
    missing = [m for m in NEEDS.get(cfg.name, ()) if importlib.util.find_spec(m) is None]
    if missing:
        raise ConfigError("name", cfg.name, f"needs {', '.join(missing)}: {_EXTRA}")
    sys.argv = [str(script), *cfg.args]
    sys.path.insert(0, str(script.parent.resolve()))  # as ``python <script>``: its siblings
    try:
        runpy.run_path(str(script), run_name="__main__")
    except ModuleNotFoundError as exc:
        root = (exc.name or "").split(".")[0]
        hint = _EXTRA if root in _BENCH_MODULES else "it is not installed"
        raise ConfigError("name", cfg.name, f"needs {exc.name}: {hint}") from exc
    finally:
        sys.path.remove(str(script.parent.resolve()))
    return 0
