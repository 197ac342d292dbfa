"""The recorded benchmark data sets of ``telesdm eval intention``, recorded on demand in the cache.

Each set is a data set folder under ``$TELESDM_CACHE/benchmarks/`` recorded through the whole
pipeline (:func:`telesdm.recording.generate_dataset`) the first time it is asked for, then read
back: one per operator population (:data:`POPULATION_SETS`), the scripted operators' own, and
the 23-task scene (:data:`MANY_TASKS`). ``quick`` sets are smaller, for ``--quick``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from importlib.resources import as_file, files
from pathlib import Path

from telesdm.client.devices.populations import POPULATIONS
from telesdm.intent.arm import Demo, load_demos
from telesdm.protocol.dataset import default_cache_dir, read_index
from telesdm.recording import generate_dataset, population_table

__all__ = [
    "MANY_TASKS",
    "POPULATION_SETS",
    "benchmark_dir",
    "many_task_demos",
    "many_task_scene",
    "recorded_demos",
    "set_table",
    "success_rate",
]

log = logging.getLogger(__name__)

POPULATION_SETS = ("scripted", *POPULATIONS)
"""The operator kinds of experiment F: the scripted operators of Table 7.1 and each population."""

MANY_TASKS = "many_tasks"
"""The recorded 23-task set (``protocol/data/scene_many.toml``)."""

Table = tuple[tuple[str, str, int], ...]


def set_table(name: str, quick: bool) -> Table:
    """Who records the set ``name`` (a population, ``"scripted"`` or :data:`MANY_TASKS`):
    ``(subject, skill or population, runs per task)``.

    Full sets: 5 subjects x 4 runs per task (100 runs for 5 tasks); the 23-task set has one
    subject of each kind (skilled, unskilled, sub-movements, hesitant) x 3 runs per task (276).
    Quick sets: 2 subjects x 1 run per task; the 23-task set is not recorded quick.
    """
    if name == MANY_TASKS:
        kinds = (("A", "skilled"), ("B", "unskilled"), ("S1", "submovements"), ("H1", "hesitant"))
        return tuple((who, kind, 3) for who, kind in kinds)
    if name == "scripted":
        if quick:
            return (("A", "skilled", 1), ("B", "unskilled", 1))
        return (("A", "skilled", 4), *((who, "unskilled", 4) for who in "BCDE"))
    return population_table(name, subjects=2 if quick else 5, runs=1 if quick else 4)


def benchmark_dir(name: str, quick: bool) -> Path:
    """Where the set ``name`` lives: ``$TELESDM_CACHE/benchmarks/<name>[-quick]``."""
    return default_cache_dir() / "benchmarks" / (f"{name}-quick" if quick else name)


def many_task_scene() -> Path:
    """The path of the 23-task scene file shipped with the package."""
    with as_file(files("telesdm.protocol") / "data" / "scene_many.toml") as p:
        return Path(p)


def recorded_demos(name: str, quick: bool, modalities: Sequence[str]) -> list[Demo]:
    """The demonstrations of the set ``name`` (see :func:`set_table`), recorded first if the
    cache does not hold it yet (a killed recording resumes; the time taken is logged).

    Args:
        name: ``"scripted"``, a key of :data:`~telesdm.client.devices.populations.POPULATIONS`,
            or :data:`MANY_TASKS`.
        quick: The small set of ``--quick``.
        modalities: Feature blocks, as :func:`telesdm.intent.arm.load_demos`.
    """
    out = benchmark_dir(name, quick)
    if not (out / "index.json").exists():
        scene = many_task_scene() if name == MANY_TASKS else None
        table = set_table(name, quick)
        n_runs = sum(r for _, _, r in table)
        log.info("recording the benchmark set %s into %s (%d runs per task)", name, out, n_runs)
        t0 = time.perf_counter()
        trajs = generate_dataset(out, table=table, scene=scene, progress=False)
        log.info(
            "recorded %s: %d runs (%d touched their object from the required side) in %.0f s",
            name,
            len(trajs),
            sum(t.success for t in trajs),
            time.perf_counter() - t0,
        )
    return load_demos(out, modalities)


def many_task_demos(modalities: Sequence[str]) -> list[Demo]:
    """The 23-task set (recorded on demand, about 276 runs)."""
    return recorded_demos(MANY_TASKS, False, modalities)


def success_rate(name: str, quick: bool) -> float:
    """Share of the recorded set's runs that touched their object from the required side."""
    entries = read_index(benchmark_dir(name, quick))["trajectories"]
    return sum(bool(e.get("success")) for e in entries) / max(1, len(entries))
