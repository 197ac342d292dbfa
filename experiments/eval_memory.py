"""``telesdm eval memory``: the thesis' SDM experiments (Ch. 5) on PA10 arm trajectories.

Usage::

    telesdm eval memory                          # synthetic PA10 motions -> reports/memory/
    telesdm eval memory --data-dir ~/.cache/telesdm/dataset --out-dir /tmp/report
    telesdm eval memory --quick                  # small sizes, a few seconds

Writes a report of Tables 5.2, 5.3 and the cross-sequences (docs/memory.md); plots: telesdm[eval].
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telesdm.errors import ConfigError
from telesdm.experiments.motions import (
    beckoning,
    figure_eight,
    pa10_model,
    state_fields,
    state_vectors,
    task_motions,
)
from telesdm.memory.encoders import Encoder, Field
from telesdm.memory.sequence import SequenceMemory, locate
from telesdm.protocol.dataset import load_dataset

__all__ = ["EvalMemoryConfig", "main"]

log = logging.getLogger(__name__)

DAMAGE_LEVELS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 15, 20, 25, 30, 40, 50, 60, 70, 80, 90, 99)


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
    seed: int = field(default=0, metadata={"help": "seed of motions and memories"})
    quick: bool = field(default=False, metadata={"help": "fewer levels and runs (a smoke test)"})
    plots: bool = field(default=True, metadata={"help": "write PNG plots (needs matplotlib)"})

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ConfigError("runs", self.runs, "must be >= 1")
        if self.predictions < 2:
            raise ConfigError("predictions", self.predictions, "must be >= 2")


# -- memories -------------------------------------------------------------------------------------
class Modes:
    """The three operation modes over the same fields (Sect. 5.2.1)."""

    def __init__(self, fields: list[Field]) -> None:
        self.fields = fields
        self.cue = np.array([0.0 if f.name in ("seq_id", "i") else 1.0 for f in fields])
        self.low = np.array([f.low for f in fields])
        self.step = np.array([(f.high - f.low) / (f.levels - 1) for f in fields])
        self.binary = Encoder(fields, code="binary")
        self.sum = Encoder(fields, code="sum")

    def levels(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """States in quantisation steps, on the grid (the arithmetic mode's space)."""
        return np.rint((states - self.low) / self.step)

    def memory(
        self,
        mode: str,
        radius: float,
        *,
        min_active: int = 1,
        folds: int = 1,
        seed: int = 0,
        fallback: str = "nearest",
    ) -> SequenceMemory:
        common: dict[str, Any] = dict(
            folds=folds,
            radius=radius,
            min_active=min_active,
            seed=seed,
            fallback=fallback,
            max_locations=50_000,
            weights=self.cue,
        )
        n = len(self.fields)
        if mode == "arithmetic":
            return SequenceMemory(n, mode="arithmetic", **common)
        enc = self.binary if mode == "bitwise" else self.sum
        return SequenceMemory(n, mode="binary", encoder=enc, storage="bit", **common)

    def distinct(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """Drop states equal to their predecessor on the compared grid (standstill samples).

        A standing arm repeats its state, and predicting an identical state is an error by
        the thesis' definition; ``i`` is renumbered afterwards.
        """
        lv = self.levels(states)[:, self.cue > 0]
        keep = np.concatenate([[True], np.any(lv[1:] != lv[:-1], axis=1)])
        out = states[keep].copy()
        out[:, -1] = np.arange(len(out))
        return out

    def prepare(self, mode: str, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """What a memory of ``mode`` learns: level units (arithmetic) or grid values (binary)."""
        lv = self.levels(states)
        return lv if mode == "arithmetic" else self.low + lv * self.step


def _copy(mem: SequenceMemory) -> SequenceMemory:
    return SequenceMemory.from_state_dict(*mem.state_dict())


def _share_until_error(mem: SequenceMemory, traj: NDArray[np.float64]) -> float:
    run = mem.complete(traj[:1], 2 * len(traj), reference=traj, start_index=0, window=5)
    reached = len(run.states) if run.first_error is None else run.first_error
    if run.first_error is None and run.stopped != "end":
        reached = min(reached, len(traj) - 1)
    return 100.0 * min(reached, len(traj) - 1) / (len(traj) - 1)


# -- experiments -------------------------------------------------------------------------------------
def damage_table(
    modes: Modes, traj: NDArray[np.float64], levels: tuple[int, ...], runs: int, seed: int
) -> dict[str, list[float]]:
    """Table 5.2: mean share (%) until the first prediction error per damage level."""
    x = modes.prepare("sum", traj)
    kinds = {
        "SDM r = 0": modes.memory("sum", 0, seed=seed),
        "SDM r = 2": modes.memory("sum", 2, min_active=2, seed=seed),
        "RAM": modes.memory("sum", 0, seed=seed, fallback="none"),
    }
    for mem in kinds.values():
        mem.learn(x)
    table: dict[str, list[float]] = {"locations": [float(m.n_locations) for m in kinds.values()]}
    for name, mem in kinds.items():
        row = []
        for pct in levels:
            shares = []
            for run in range(runs if pct else 1):
                hurt = _copy(mem)
                hurt.damage(pct / 100, seed=seed * 1000 + run)
                shares.append(_share_until_error(hurt, x))
            row.append(float(np.mean(shares)))
        table[name] = row
    return table


def mode_table(
    modes: Modes,
    tasks: dict[str, NDArray[np.float64]],
    radii: tuple[float, float],
    predictions: int,
    runs: int,
    seed: int,
) -> list[dict[str, Any]]:
    """Table 5.3: distances, errors and time per prediction for each mode, radius and task."""
    rows = []
    for radius in radii:
        for mode in ("arithmetic", "bitwise", "sum"):
            mem = modes.memory(mode, radius, min_active=2 if radius else 1, seed=seed)
            data = {name: modes.prepare(mode, t) for name, t in tasks.items()}
            for t in data.values():  # all tasks in one memory: confusion between them counts
                mem.learn(t)
            rng = np.random.default_rng(seed)
            for name, x in data.items():
                d1, d2, dm, errors, times = [], [], [], 0, []
                for _ in range(runs):
                    start = int(rng.integers(0, max(1, len(x) - predictions)))
                    hist, pos = x[start : start + 1], start
                    for _ in range(predictions):
                        t0 = time.perf_counter()
                        pred = mem.predict(hist)
                        times.append(time.perf_counter() - t0)
                        new_pos = locate(x, pred, around=pos, window=5)
                        errors += int(new_pos <= pos and pos < len(x) - 1)
                        a, b, c = mem.distance_profile(pred)
                        d1.append(a)
                        d2.append(b)
                        dm.append(c)
                        hist, pos = pred[None, :], new_pos
                rows.append(
                    {
                        "task": name,
                        "mode": {"sum": "sum code"}.get(mode, mode),
                        "radius": radius,
                        "locations": mem.n_locations,
                        "closest": float(np.mean(d1)),
                        "second": float(np.mean(d2)),
                        "mean": float(np.mean(dm)),
                        "errors": errors / runs,
                        "ms": 1e3 * float(np.median(times)),
                    }
                )
    return rows


def cross_sequences(seed: int) -> dict[str, dict[int, dict[str, Any]]]:
    """Sect. 5.2.3: 1-, 3-, 5-fold arithmetic memories on self-crossing motions (joint space)."""
    motions = {"figure eight": figure_eight(), "beckoning": beckoning()}
    scale = np.degrees(1.0) / 0.5  # rad -> 0.5 deg steps, as the other experiments
    out: dict[str, dict[int, dict[str, Any]]] = {}
    for name, q in motions.items():
        x = q * scale
        out[name] = {}
        for folds in (1, 3, 5):
            mem = SequenceMemory(6, folds=folds, k_active=3, seed=seed)
            mem.learn(x)
            cue = 5  # the same first states for every memory; a k-fold one uses the last k
            run = mem.complete(x[:cue], 2 * len(x), reference=x, start_index=cue - 1, window=8)
            reached = len(run.states) if run.first_error is None else run.first_error
            out[name][folds] = {
                "stopped": run.stopped,
                "errors": len(run.errors),
                "first_error_share": 100.0 * min(reached + cue - 1, len(x) - 1) / (len(x) - 1),
                "states": run.states / scale,
                "learnt": q,
            }
    return out


# -- report ----------------------------------------------------------------------------------------------
def _inc(a: float, b: float) -> str:
    return "inf" if a == 0 else f"{100 * (b - a) / a:.1f}"


def _plots(
    out: Path,
    levels: tuple[int, ...],
    damage: dict[str, list[float]],
    modes_rows: list[dict[str, Any]],
    cross: dict[str, Any],
) -> list[str]:
    try:
        import matplotlib  # optional: telesdm[eval]

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # optional: telesdm[eval]
    except ImportError:
        log.warning("matplotlib is not installed (pip install telesdm[eval]): no plots")
        return []
    files = []
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in ("SDM r = 0", "SDM r = 2", "RAM"):
        ax.plot(levels, damage[name], marker="o", label=name)
    ax.set_xlabel("randomly erased hard locations (%)")
    ax.set_ylabel("trajectory until first error (%)")
    ax.set_title("Memory damage (Table 5.2 / Fig. 5.5 analogue)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "damage.png", dpi=110)
    plt.close(fig)
    files.append("damage.png")

    fig, axes = plt.subplots(1, 4, figsize=(14, 3.8))
    labels = [f"{r['task'][:1]} {r['mode'][:5]} r{r['radius']:g}" for r in modes_rows]
    for ax, key, title in zip(
        axes,
        ("closest", "mean", "errors", "ms"),
        (
            "distance to closest HL",
            "mean distance to all HLs",
            "prediction errors",
            "ms per prediction",
        ),
        strict=True,
    ):
        ax.bar(
            range(len(modes_rows)),
            [r[key] for r in modes_rows],
            color=[
                {"arithmetic": "C0", "bitwise": "C1", "sum code": "C2"}[r["mode"]]
                for r in modes_rows
            ],
        )
        ax.set_xticks(range(len(modes_rows)), labels, rotation=90, fontsize=6)
        ax.set_title(title, fontsize=9)
    fig.suptitle(
        "Operation modes (Table 5.3 / Fig. 5.8 analogue): C0 arithmetic, C1 bitwise, C2 sum code",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out / "modes.png", dpi=110)
    plt.close(fig)
    files.append("modes.png")

    fig, axes = plt.subplots(len(cross), 3, figsize=(12, 3.6 * len(cross)), squeeze=False)
    for r, (name, by_fold) in enumerate(cross.items()):
        for c, (folds, res) in enumerate(by_fold.items()):
            ax = axes[r][c]
            learnt, got = res["learnt"], res["states"]
            a, b = np.argsort(-learnt.var(axis=0))[:2]  # the two joints that move most
            ax.plot(learnt[:, a], learnt[:, b], color="0.7", lw=3, label="learnt")
            if len(got):
                ax.plot(got[:, a], got[:, b], color="C3", lw=1, label="completed")
            ax.set_title(
                f"{name}, {folds}-fold: {res['stopped']}, {res['errors']} errors", fontsize=9
            )
            ax.set_xlabel(f"j{a + 1} (rad)")
            ax.set_ylabel(f"j{b + 1} (rad)")
        axes[r][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "cross_sequences.png", dpi=110)
    plt.close(fig)
    files.append("cross_sequences.png")
    return files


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


def main(cfg: EvalMemoryConfig) -> int:
    """Run the three experiments and write ``report.md`` (and plots) into ``cfg.out_dir``."""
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
    levels = (0, 1, 5, 20, 50) if cfg.quick else DAMAGE_LEVELS
    runs = 2 if cfg.quick else cfg.runs
    u_shape = states[list(states)[-1]]
    log.info("Table 5.2 analogue on %d states", len(u_shape))
    damage = damage_table(modes, u_shape, levels, runs, cfg.seed)
    log.info("Table 5.3 analogue")
    preds = 5 if cfg.quick else cfg.predictions
    mode_rows = mode_table(
        modes,
        states,
        (0.0, 10.0) if cfg.quick else (10.0, 30.0),
        preds,
        3 if cfg.quick else 10,
        cfg.seed,
    )
    log.info("cross-sequences")
    cross = cross_sequences(cfg.seed)
    files = _plots(out, levels, damage, mode_rows, cross) if cfg.plots else []

    lines = [
        "# SDM experiments (thesis Ch. 5)",
        "",
        f"Data: {source}; seed {cfg.seed}; state vector Eq. 5.2 (J, P, O compared; seq_id, i stored).",
        f"Distances in quantisation steps (0.5 deg, 2 mm, 1 deg). Run time {time.perf_counter() - t_start:.0f} s.",
        "",
        "## Memory damage (Table 5.2 analogue)",
        "",
        f"Sum-code mode; trajectory `{list(states)[-1]}` ({len(u_shape)} states); mean of {runs} damage seeds. "
        "Share of the trajectory reproduced from its first state until the first prediction error "
        "(a prediction of a previous or identical state).",
        "",
        f"Hard locations: SDM r = 0: {damage['locations'][0]:.0f}, SDM r = 2: {damage['locations'][1]:.0f}, RAM: {damage['locations'][2]:.0f}.",
        "",
        "| erased | SDM r = 0 | SDM r = 2 | RAM |",
        "|---:|---:|---:|---:|",
    ]
    for k, pct in enumerate(levels):
        lines.append(
            f"| {pct}% | {damage['SDM r = 0'][k]:.2f}% | {damage['SDM r = 2'][k]:.2f}% | {damage['RAM'][k]:.2f}% |"
        )
    lines += ["", "![damage](damage.png)" if "damage.png" in files else "", ""]
    lines += [
        "## Operation modes (Table 5.3 analogue)",
        "",
        f"All tasks in one memory per mode and radius; {3 if cfg.quick else 10} runs of {preds} predictions from random states of each task; "
        "distances of each predicted state to the hard locations (Eq. 5.5 for the mean).",
        "",
        "| task | mode | r | N' | closest | 2nd closest | inc. % | mean to all | inc. % | errors | ms/prediction |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in mode_rows:
        lines.append(
            f"| {r['task']} | {r['mode']} | {r['radius']:g} | {r['locations']} | {r['closest']:.2f} | {r['second']:.2f} | "
            f"{_inc(r['closest'], r['second'])} | {r['mean']:.1f} | {_inc(r['closest'], r['mean'])} | {r['errors']:.1f} | {r['ms']:.3f} |"
        )
    lines += ["", "![modes](modes.png)" if "modes.png" in files else "", ""]
    lines += [
        "## Cross-sequences (Sect. 5.2.3)",
        "",
        "Arithmetic mode, joint space (0.5 deg units), 3 nearest locations active; completion from "
        "the first 5 states (a k-fold memory uses the last k of them).",
        "",
        "| motion | folds | stopped | prediction errors | share until first error |",
        "|---|---:|---|---:|---:|",
    ]
    for name, by_fold in cross.items():
        for folds, res in by_fold.items():
            lines.append(
                f"| {name} | {folds} | {res['stopped']} | {res['errors']} | {res['first_error_share']:.1f}% |"
            )
    lines += [
        "",
        "![cross sequences](cross_sequences.png)" if "cross_sequences.png" in files else "",
        "",
    ]
    (out / "report.md").write_text("\n".join(lines))
    log.info("wrote %s", out / "report.md")
    return 0
