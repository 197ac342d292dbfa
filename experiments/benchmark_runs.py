"""Running the benchmark groups of ``telesdm eval intention`` and collecting their JSON figures.

:func:`run_benchmarks` builds the chosen groups (:mod:`telesdm.experiments.suite`), evaluates
each benchmark on its folds with its baselines, prints the tables
(:mod:`telesdm.experiments.benchmark_tables`), draws the belief plots and returns
``benchmarks`` (name -> figures), ``experiment_F`` (train->test -> figures) and
``success_rate`` (recorded set -> share of runs that touched their object from the required side).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from telesdm.experiments import suite
from telesdm.experiments.benchmark_data import POPULATION_SETS, success_rate
from telesdm.experiments.benchmark_tables import (
    belief_plots,
    print_benchmarks,
    print_cross,
    rounded,
)
from telesdm.experiments.benchmarks import Benchmark, Run, evaluate, summary

__all__ = ["run_benchmarks"]

log = logging.getLogger(__name__)


def run_benchmarks(
    groups: Sequence[str],
    *,
    seed: int,
    quick: bool,
    modalities: tuple[str, ...],
    baselines: bool = True,
    plots: Path | None = None,
    first: dict[str, dict[str, float]] | None = None,
    read: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Evaluate the benchmark ``groups`` (of :data:`~telesdm.experiments.suite.GROUPS`).

    Args:
        groups: Which groups to run.
        seed: Seed of every classifier.
        quick: The small sets of ``--quick`` (no ``many_tasks``, scale 5 only).
        modalities: Feature blocks of the recorded arm sets.
        baselines: Run 1-NN DTW and 1-NN Euclid beside every benchmark.
        plots: Folder for ``belief_populations.png`` (``None``: no plots).
        first: Figures of benchmarks evaluated elsewhere, listed first (Table 7.1's).
        read: The state fields the recorded sets' memories read (``None``: every modality).

    Returns:
        ``{"benchmarks": {name: figures}, "experiment_F": {"a->b": figures},
        "success_rate": {set: share}}``, figures rounded (:func:`rounded`).
    """
    figures: dict[str, dict[str, float]] = dict(first or {})
    within: dict[str, list[Run]] = {}
    cross: dict[str, list[Run]] = {}
    cells: dict[tuple[str, str], dict[str, float]] = {}
    success: dict[str, float] = {}
    fit = suite.arm_fit(modalities, seed, read)
    sets = {}
    if "populations" in groups or "cross_population" in groups:
        sets = suite.population_sets(quick, modalities)
        success = {name: round(success_rate(name, quick), 4) for name in POPULATION_SETS}
    todo: list[Benchmark] = []
    if "populations" in groups:
        todo += suite.populations(sets, fit)
    if "public" in groups:
        todo += suite.public(seed, quick)
    if "many_tasks" in groups and not quick:
        todo += suite.many_tasks(modalities, fit)
        success["many_tasks"] = round(success_rate("many_tasks", False), 4)
    if "scale" in groups:
        todo += suite.scale(seed, (5,) if quick else (5, 30, 100))
    for bench in todo:
        log.info("benchmark %s: %d folds", bench.name, len(bench.folds))
        runs, cost = evaluate(bench, baselines)
        figures[bench.name] = {**summary(runs), **cost}
        if bench.name.startswith("population:"):
            within[bench.name.split(":", 1)[1]] = runs
    if "cross_population" in groups:
        kinds = suite.kind_of(sets)
        for bench in suite.cross_population(sets, fit):
            runs, cost = evaluate(bench, baselines)
            a = bench.name.split(":", 1)[1]
            for b, part in suite.split_by_kind(runs, kinds).items():
                cells[(a, b)] = {**summary(part), **cost}
                figures[f"F:{a}->{b}"] = cells[(a, b)]
                cross.setdefault(b, []).extend(part)
        for kind in sets:  # one pooled row per test kind: what every other kind taught
            figures[f"F:others->{kind}"] = summary(cross.get(kind, []))
        for bench in suite.leave_one_kind_out(sets, fit):  # every other kind at once
            runs, cost = evaluate(bench, baselines)
            figures[bench.name] = {**summary(runs), **cost}
    if figures:
        print_benchmarks(figures)
    if cells:
        print_cross(cells)
    if success:
        print(
            "\nruns that touched their object from the required side: "
            + ", ".join(f"{k} {100 * v:.1f}%" for k, v in success.items())
        )
    if plots is not None and (within or cross):
        belief_plots(plots, within, cross)
    return {
        "benchmarks": {name: rounded(f) for name, f in figures.items()},
        "experiment_F": {f"{a}->{b}": rounded(f) for (a, b), f in cells.items()},
        "success_rate": success,
    }
