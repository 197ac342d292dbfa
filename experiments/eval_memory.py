"""``telesdm eval memory``: the thesis' SDM experiments (Ch. 5) on PA10 arm trajectories.

Usage::

    telesdm eval memory                          # synthetic PA10 motions -> reports/memory/
    telesdm eval memory --data-dir ~/.cache/telesdm/dataset --out-dir /tmp/report
    telesdm eval memory --quick                  # small sizes, a few seconds

Prints Tables 5.2, 5.3 and the cross-sequences beside the thesis' figures, writes them to
report.md (plots: telesdm[eval]) and ends with one JSON line (docs/memory.md).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telesdm.errors import ConfigError
from telesdm.experiments.cross_sequences import cross_sequences, stuck_neighbours
from telesdm.experiments.memory_plots import write_plots
from telesdm.experiments.memory_tables import (
    THESIS_5_2,
    THESIS_5_3,
    damage_table,
    mode_table,
)
from telesdm.experiments.motions import (
    pa10_model,
    state_fields,
    state_vectors,
    task_motions,
)
from telesdm.experiments.sdm_modes import LABELS, MODES, THESIS_MAX_LOCATIONS, Modes
from telesdm.protocol.dataset import load_dataset

__all__ = ["EvalMemoryConfig", "main"]

log = logging.getLogger(__name__)

DAMAGE_LEVELS = tuple(THESIS_5_2)


@dataclass(frozen=True, kw_only=True)
class EvalMemoryConfig:
    """Settings of ``telesdm eval memory``."""

    out_dir: Path = field(
        default=Path("reports/memory"), metadata={"help": "folder for report.md and plots"}
    )
    data_dir: Path | None = field(
        default=None, metadata={"help": "recorded data set (default: synthetic PA10 motions)"}
    )
    runs: int = field(default=10, metadata={"help": "damage seeds per level (Table 5.2: ten)"})
    predictions: int = field(default=30, metadata={"help": "predictions per run (Table 5.3: 30)"})
    sensor_noise_rad: float = field(
        default=1e-4, metadata={"help": "joint encoder noise of the arm in the loop, rad"}
    )
    cross_noise_rad: float = field(
        default=1e-3, metadata={"help": "sensor noise of the folded-memory runs, rad"}
    )
    seed: int = field(default=0, metadata={"help": "seed of motions and memories"})
    quick: bool = field(default=False, metadata={"help": "fewer levels and runs (a smoke test)"})
    plots: bool = field(default=True, metadata={"help": "write PNG plots (needs matplotlib)"})

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ConfigError("runs", self.runs, "must be >= 1")
        if self.predictions < 2:
            raise ConfigError("predictions", self.predictions, "must be >= 2")
        for name in ("sensor_noise_rad", "cross_noise_rad"):
            if not getattr(self, name) >= 0:
                raise ConfigError(name, getattr(self, name), "must be >= 0")


def _tasks(cfg: EvalMemoryConfig) -> tuple[dict[str, NDArray[np.float64]], str]:
    if cfg.data_dir is None:
        return task_motions(cfg.seed), "synthetic PA10-6C motions (telesdm.experiments.motions)"
    trajs = load_dataset(cfg.data_dir)
    tasks: dict[str, NDArray[np.float64]] = {}
    for t in trajs:
        if t.task not in tasks and len(tasks) < 3:
            step = max(1, round(t.rate_hz / 8))  # resample to ~8 Hz as in Sect. 5.1.2
            tasks[t.task] = np.asarray(t.q)[::step]
    if not tasks:
        raise ConfigError("data_dir", str(cfg.data_dir), "no trajectories found")
    return tasks, f"recordings in {cfg.data_dir}"


def _inc(a: float, b: float) -> str:
    return "inf" if a == 0 else f"{100 * (b - a) / a:.1f}"


def _damage_lines(damage: dict[str, Any], name: str, n: int, runs: int) -> list[str]:
    loc = damage["locations"]
    lines = [
        "## Memory damage (Table 5.2)",
        "",
        f"Sum code; trajectory `{name}` ({n} states); mean of {runs} damage seeds; the run starts at "
        "the first state. Stage: where on the trajectory the first prediction error occurs (a jump "
        "ahead counts as progress); predictions: correct predictions before it. p_error: share of "
        "learnt states from which a read of SDM r = 0 errs (all / those whose location was erased).",
        "",
        f"Hard locations: SDM r = 0: {loc['sdm_r0']}, SDM r = 2: {loc['sdm_r2']}, RAM: {loc['ram']} "
        "(thesis: 162, ~250, 162).",
        "",
        "| erased | stage r = 0 | r = 2 | RAM | predictions r = 0 | r = 2 | RAM "
        "| thesis r = 0 | r = 2 | RAM | p_error | p_error erased |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in damage["rows"]:
        t = THESIS_5_2.get(r["erased_pct"], (float("nan"),) * 3)
        erased = "-" if r.get("p_error_erased") is None else f"{r['p_error_erased']:.2f}"
        lines.append(
            f"| {r['erased_pct']}% | {r['sdm_r0']:.2f}% | {r['sdm_r2']:.2f}% | {r['ram']:.2f}% "
            f"| {r['sdm_r0_predictions']:.2f}% | {r['sdm_r2_predictions']:.2f}% | {r['ram_predictions']:.2f}% "
            f"| {t[0]:.2f}% | {t[1]:.2f}% | {t[2]:.2f}% | {r.get('p_error', 0):.3f} | {erased} |"
        )
    return lines


def _mode_lines(rows: list[dict[str, Any]], runs: int, preds: int, noise: float) -> list[str]:
    lines = [
        "## Operation modes (Table 5.3)",
        "",
        f"All tasks in one memory per mode and radius (N' capped at {THESIS_MAX_LOCATIONS}); {runs} runs "
        f"of {preds} predictions from random states of each task, the arm in the loop (sensor noise "
        f"{noise:g} rad); distances of each address read (the sensed state) to the hard locations. "
        "Bitwise (IEEE-754) is the thesis' mode (the doubles' raw bits); bitwise (levels) the "
        "natural binary of quantised levels. Thesis: its legible rows (r = 10), N' closest 2nd mean errors.",
        "",
        "| task | mode | r | N' | closest | 2nd closest | inc. % | mean to all | inc. % | active "
        "| errors | ms/prediction | bits | thesis |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        t = THESIS_5_3.get((r["task"][:1], r["mode"])) if r["radius"] == 10 else None
        ref = " ".join(f"{v:g}" for v in t) if t else ""
        lines.append(
            f"| {r['task']} | {r['label']} | {r['radius']:g} | {r['locations']} | {r['closest']:.2f} "
            f"| {r['second']:.2f} | {_inc(r['closest'], r['second'])} | {r['mean']:.1f} "
            f"| {_inc(r['closest'], r['mean'])} | {r['active']:.2f} | {r['errors']:.1f} | {r['ms']:.3f} "
            f"| {r['vector_bits']} | {ref} |"
        )
    lines += [
        "",
        "Errors per run over all tasks (the ranking; thesis: bitwise worst, sum code best):",
        "",
    ]
    for radius in sorted({r["radius"] for r in rows}):
        parts = [
            f"{LABELS[m]} {sum(r['errors'] for r in rows if r['mode'] == m and r['radius'] == radius):.1f}"
            for m in MODES
        ]
        lines.append(f"- r = {radius:g}: " + ", ".join(parts))
    return lines


def _cross_lines(
    cross: dict[str, Any], entry: dict[str, list[float]], noise: float, seeds: int
) -> list[str]:
    lines = [
        "## Cross-sequences (Sect. 5.2.3)",
        "",
        "Arithmetic, 3 nearest locations (0.5 deg units), the predictions replayed exactly; and "
        f"Kanerva's folded memory (sum code at 0.1 deg, counters, r = 0, the folds' counters "
        f"summed), the arm in the loop with {noise:g} rad of sensor noise, {seeds} seeds. "
        "Reversals: turns of the most moving joint short of 80 % of its excursion (the learnt "
        "motions have none).",
        "",
        "| motion | folds | arithmetic: stopped | errors | reversals | Kanerva: reversals per run "
        "| runs stuck | runs neither stuck nor reversed | runs that took the learnt end |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, res in cross.items():
        for k in (1, 3, 5):
            a, kv = res["arithmetic"][k], res["kanerva"][k]
            lines.append(
                f"| {name} | {k} | {a['stopped']} | {a['errors']} | {a['reversals']} "
                f"| {kv['reversals']:.2f} | {kv['stuck']}/{seeds} | {kv['clean']}/{seeds} "
                f"| {kv['ends']}/{seeds} |"
            )
    lines += [
        "",
        "Beckoning, arithmetic: where the 1-fold run stops, the four nearest learnt states lie "
        + ", ".join(f"{d:g}" for d in entry["distances"])
        + " steps away, moving "
        + ", ".join("+" if v > 0 else "-" for v in entry["directions"])
        + ": the swing repeats three times and the way back stays within 0.46 deg of the way "
        "there, so three active locations hold successors of both directions and average to a "
        "standstill; every fold's read mixes them alike.",
    ]
    return lines


def _summary(
    damage: dict[str, Any], mode_rows: list[dict[str, Any]], cross: dict[str, Any]
) -> dict[str, Any]:
    t53 = [
        {k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()} for r in mode_rows
    ]
    crossing = {
        name: {
            str(k): {
                "arithmetic_stopped": res["arithmetic"][k]["stopped"],
                "arithmetic_reversals": res["arithmetic"][k]["reversals"],
                "kanerva_reversals": round(res["kanerva"][k]["reversals"], 3),
                "kanerva_stuck_runs": res["kanerva"][k]["stuck"],
                "kanerva_clean_runs": res["kanerva"][k]["clean"],
                "kanerva_ends": res["kanerva"][k]["ends"],
            }
            for k in (1, 3, 5)
        }
        for name, res in cross.items()
    }
    return {
        "table_5_2": damage["rows"],
        "table_5_2_locations": damage["locations"],
        "table_5_3": t53,
        "cross_sequences": crossing,
        "max_locations": THESIS_MAX_LOCATIONS,
    }


def main(cfg: EvalMemoryConfig) -> int:
    """Run the experiments, print and write ``report.md`` (and plots) into ``cfg.out_dir``."""
    t_start = time.perf_counter()
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    joints, source = _tasks(cfg)
    model = pa10_model()
    states = {
        name: state_vectors(q, seq_id=k, model=model) for k, (name, q) in enumerate(joints.items())
    }
    modes = Modes(state_fields(max_index=max(len(s) for s in states.values()) + 1))
    states = {name: modes.distinct(s) for name, s in states.items()}
    levels = (0, 1, 5, 20, 50, 99) if cfg.quick else DAMAGE_LEVELS
    runs = 2 if cfg.quick else cfg.runs
    u_name = list(states)[-1]
    log.info("Table 5.2 on %d states", len(states[u_name]))
    arm = (model, cfg.sensor_noise_rad)
    damage = damage_table(modes, states[u_name], levels, runs, cfg.seed, arm)
    log.info("Table 5.3")
    preds, mode_runs = (5, 3) if cfg.quick else (cfg.predictions, 10)
    mode_rows = mode_table(modes, states, (10.0, 30.0), preds, mode_runs, cfg.seed, arm)
    log.info("cross-sequences")
    seeds = 1 if cfg.quick else 5
    cross = cross_sequences(model, cfg.cross_noise_rad, seeds, cfg.seed)
    beck = cross["beckoning"]
    entry = stuck_neighbours(beck["learnt"], beck["arithmetic"][1]["states"][-1])
    files = write_plots(out, damage, mode_rows, cross) if cfg.plots else []

    lines = [
        "# SDM experiments (thesis Ch. 5)",
        "",
        f"Data: {source}; seed {cfg.seed}; state vector Eq. 5.2 (J, P, O compared; seq_id, i stored).",
        "Distances in quantisation steps (0.5 deg, 2 mm, 1 deg; the arithmetic mode's Euclidean "
        "units and the sum code's bits), and in bits for the two bitwise modes.",
        "",
        *_damage_lines(damage, u_name, len(states[u_name]), runs),
        "",
        *_mode_lines(mode_rows, mode_runs, preds, cfg.sensor_noise_rad),
        "",
        *_cross_lines(cross, entry, cfg.cross_noise_rad, seeds),
        "",
    ]
    lines += [f"![{f[:-4]}]({f})" for f in files]
    text = "\n".join(lines)
    print(text)
    (out / "report.md").write_text(text + "\n")
    log.info("wrote %s", out / "report.md")
    summary = _summary(damage, mode_rows, cross)
    summary["seconds"] = round(time.perf_counter() - t_start, 1)
    print(json.dumps(summary))
    return 0
