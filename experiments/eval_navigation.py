"""``telesdm eval navigation``: view-sequence navigation of thesis Ch. 6 (LIZARD, Fig. 6.2).

Usage::

    telesdm eval navigation                       # 30 autonomous runs, Tables 6.1 and 6.2
    telesdm eval navigation --out-dir /tmp/nav    # and the Fig. 6.2 PNG; --quick: 4 runs

The route (55 images) is taught once; autonomous runs address the memory with their current
image alone. Prints the route following, Tables 6.1 (one copy of each datum) and 6.2 (five
copies) for both domains beside the thesis' values, and a JSON line (docs/mobile.md).
"""

from __future__ import annotations

import importlib.util
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from telesdm.errors import ConfigError
from telesdm.experiments.memory_tables import THESIS_6_MANIPULATION, manipulation_table
from telesdm.experiments.motions import (
    STATE_NAMES,
    manipulation_sequence,
    pa10_model,
    state_fields,
    state_vectors,
)
from telesdm.experiments.sdm_modes import LABELS, Modes
from telesdm.mobile.arena import Arena, panorama_texture
from telesdm.mobile.navigation import ROUTE, Run, TaughtRoute, follow, path_deviation, teach
from telesdm.mobile.view_memory import MODES, ViewSequenceMemory
from telesdm.mobile.world import Pose

__all__ = ["EvalNavigationConfig", "main"]

log = logging.getLogger(__name__)

# Navigation domain of Tables 6.1 / 6.2: closest, 2nd closest, average distance, errors, bits.
THESIS = {
    1: {
        "arithmetic": (35240, 56511, 172236.53, 29.0, 41064),
        "bitwise": (7575, 8195, 9738.01, 31.4, 41064),
        "sum": (1980, 3155, 9460.60, 29.0, 82024),
    },
    5: {
        "arithmetic": (35528, 36467, 172249.43, 23.2, 41064),
        "bitwise": (7547, 7831, 9740.06, 26.0, 41064),
        "sum": (1913, 1968, 9446.52, 24.4, 82024),
    },
}


@dataclass(frozen=True, kw_only=True)
class EvalNavigationConfig:
    """Settings of ``telesdm eval navigation``."""

    out_dir: Path | None = field(
        default=None, metadata={"help": "folder for PNG figures (needs matplotlib)"}
    )
    seed: int = field(default=0, metadata={"help": "seed of the runs (starts, slip, noise)"})
    runs: int = field(
        default=30, metadata={"help": "autonomous runs of the route (Sect. 6.4.1: 30)"}
    )
    mode: Literal["arithmetic", "bitwise", "sum"] = field(
        default="arithmetic", metadata={"help": "operation mode of the route runs"}
    )
    copies: int = field(default=1, metadata={"help": "hard locations per datum in the route runs"})
    table_runs: int = field(
        default=5, metadata={"help": "autonomous runs per table row (the errors column: five)"}
    )
    table_ops: int = field(
        default=30, metadata={"help": "reads averaged in the distance columns (30)"}
    )
    start_noise_m: float = field(default=0.03, metadata={"help": "spread of the start position"})
    start_noise_deg: float = field(default=5.0, metadata={"help": "spread of the start heading"})
    success_radius_m: float = field(
        default=0.15, metadata={"help": "a run succeeds if it stops this close to the taught end"}
    )
    arm_noise_rad: float = field(
        default=1e-4, metadata={"help": "joint sensor noise of the manipulation runs, rad"}
    )
    quick: bool = field(default=False, metadata={"help": "4 runs, 2 per table row (a smoke test)"})

    def __post_init__(self) -> None:
        for name in ("runs", "table_runs", "table_ops", "copies"):
            if getattr(self, name) < 1:
                raise ConfigError(name, getattr(self, name), "must be >= 1")
        if self.success_radius_m <= 0:
            raise ConfigError("success_radius_m", self.success_radius_m, "must be > 0")
        if not self.arm_noise_rad >= 0:
            raise ConfigError("arm_noise_rad", self.arm_noise_rad, "must be >= 0")


def _start(
    cfg: EvalNavigationConfig, route: TaughtRoute, k: int, salt: int
) -> tuple[Pose, np.random.Generator]:
    rng = np.random.default_rng([cfg.seed, salt, k])
    s = route.poses[0]
    start = Pose(
        s.x_m + rng.normal(0.0, cfg.start_noise_m),
        s.y_m + rng.normal(0.0, cfg.start_noise_m),
        s.heading_deg + rng.normal(0.0, cfg.start_noise_deg),
    )
    return start, rng


def _runs(
    cfg: EvalNavigationConfig,
    arena: Arena,
    route: TaughtRoute,
    memory: ViewSequenceMemory,
    n: int,
    salt: int,
) -> list[Run]:
    out = []
    for k in range(n):
        start, rng = _start(cfg, route, k, salt)
        out.append(follow(arena, memory, start, rng=rng, max_steps=3 * len(route.records)))
    return out


def _succeeded(cfg: EvalNavigationConfig, run: Run, route: TaughtRoute) -> bool:
    end = float(np.hypot(*(run.path[-1] - route.path[-1])))
    return run.stopped and not run.left_arena and end <= cfg.success_radius_m


def _table(
    cfg: EvalNavigationConfig,
    arena: Arena,
    route: TaughtRoute,
    copies: int,
    n_runs: int,
    n_ops: int,
) -> dict[str, dict[str, float]]:
    """One of Tables 6.1 / 6.2 for the navigation domain, printed beside the thesis' rows."""
    number = "6.1" if copies == 1 else "6.2"
    print(
        f"\n## Table {number}: navigation domain, {copies} cop{'y' if copies == 1 else 'ies'} of each datum (access radius: dyn.)"
    )
    print(
        f"{'mode':<11} {'closest':>9} {'2nd':>9} {'inc %':>7} {'average':>10} {'inc %':>8} {'errors':>7} {'bits':>6}   thesis: closest 2nd average errors"
    )
    rows: dict[str, dict[str, float]] = {}
    for mode in MODES:
        mem = ViewSequenceMemory(arena.image_px[::-1], mode=mode, copies=copies, seed=cfg.seed).fit(
            route.records, route.noise_images
        )
        runs = _runs(cfg, arena, route, mem, n_runs, salt=100 + copies)
        ops = np.array([r for run in runs for r in run.recalls][:n_ops])  # (n_ops, 3)
        closest, second, mean = ops.mean(axis=0)
        errors = float(np.mean([run.errors for run in runs]))
        t = THESIS.get(copies, {}).get(mode)
        ref = f"{t[0]:>9} {t[1]:>7} {t[2]:>10.2f} {t[3]:>5.1f}" if t else ""
        print(
            f"{mode:<11} {closest:>9.1f} {second:>9.1f} {100 * (second - closest) / closest:>7.2f} {mean:>10.1f}"
            f" {100 * (mean - closest) / closest:>8.2f} {errors:>7.1f} {mem.n_bits:>6}   {ref}"
        )
        rows[mode] = {
            "closest": round(float(closest), 1),
            "second": round(float(second), 1),
            "average": round(float(mean), 1),
            "errors": round(errors, 2),
            "vector_bits": mem.n_bits,
            "radius": round(float(mem.radius_), 1),
            "success": round(float(np.mean([_succeeded(cfg, r, route) for r in runs])), 3),
        }
    return rows


def _manipulation(
    cfg: EvalNavigationConfig, copies: int, n_runs: int
) -> dict[str, dict[str, float]]:
    """The manipulation domain of Tables 6.1 / 6.2: the Sect. 6.3 arm sequence (docs/memory.md)."""
    radius = 10.0 if copies == 1 else 15.0
    model = pa10_model()
    modes = Modes(state_fields(max_index=511), cue=STATE_NAMES[:6])  # addressed by the joints
    states = modes.distinct(state_vectors(manipulation_sequence(cfg.seed), model=model))
    rows = manipulation_table(
        modes, states, radius, copies, n_runs, cfg.table_ops, cfg.seed, (model, cfg.arm_noise_rad)
    )
    print(
        f"manipulation domain (access radius: {radius:g}; {len(states)} arm configurations,"
        f" joint cue, sensor noise {cfg.arm_noise_rad:g} rad)"
    )
    out: dict[str, dict[str, float]] = {}
    for mode, r in rows.items():
        t = THESIS_6_MANIPULATION[copies].get(mode)
        ref = f"{t[0]:>9} {t[1]:>7} {t[2]:>10.2f} {t[3]:>5}" if t else ""
        inc2 = 100 * (r["second"] - r["closest"]) / r["closest"] if r["closest"] else np.inf
        inc_m = 100 * (r["mean"] - r["closest"]) / r["closest"] if r["closest"] else np.inf
        print(
            f"{LABELS[mode]:<19} {r['closest']:>9.2f} {r['second']:>9.2f} {inc2:>7.2f} "
            f"{r['mean']:>10.2f} {inc_m:>8.2f} {r['errors']:>7.1f} {r['vector_bits']:>6}   {ref}"
        )
        out[mode] = {k: round(float(v), 3) for k, v in r.items()}
    return out


def main(cfg: EvalNavigationConfig) -> int:
    """Teach the route, run it autonomously, print the tables and the JSON line; returns 0."""
    t0 = time.perf_counter()
    if cfg.out_dir is not None and importlib.util.find_spec("matplotlib") is None:
        raise ConfigError(
            "out_dir",
            str(cfg.out_dir),
            "needs matplotlib: pip install 'telesdm[eval]' (or no --out-dir)",
        )
    n_runs = 4 if cfg.quick else cfg.runs
    n_table = 2 if cfg.quick else cfg.table_runs
    with Arena() as arena:
        route = teach(arena, ROUTE, seed=cfg.seed)
        mem = ViewSequenceMemory(
            arena.image_px[::-1], mode=cfg.mode, copies=cfg.copies, seed=cfg.seed
        ).fit(route.records, route.noise_images)
        print(
            f"# View-sequence navigation: a route of {len(route.records)} images taught once;"
            f" {cfg.mode} mode, {cfg.copies} cop{'y' if cfg.copies == 1 else 'ies'} of each datum;"
            f" noise level {mem.noise_level_:.1f}, access radius {mem.radius_:.1f} (20 % above it)"
        )
        runs = _runs(cfg, arena, route, mem, n_runs, salt=1)
        tables: dict[str, dict[str, dict[str, float]]] = {}
        for k, c in ((1, 1), (2, 5)):
            tables[f"table_6_{k}"] = _table(cfg, arena, route, c, n_table, cfg.table_ops)
            tables[f"table_6_{k}_manipulation"] = _manipulation(cfg, c, n_table)
    ok = [_succeeded(cfg, r, route) for r in runs]
    deviation = [float(path_deviation(r.path, route.path).mean()) for r in runs]
    ends = [float(np.hypot(*(r.path[-1] - route.path[-1]))) for r in runs]
    print(f"\n## Route following (Sect. 6.4.1, Fig. 6.2): {n_runs} autonomous runs")
    print(
        f"succeeded (stopped within {cfg.success_radius_m:g} m of the taught end): {sum(ok)} of {n_runs}"
    )
    print(
        f"lateral deviation from the taught path: mean {np.mean(deviation):.3f} m, worst run {np.max(deviation):.3f} m"
    )
    print(
        f"distance of the stop from the taught end: median {np.median(ends):.3f} m, worst {np.max(ends):.3f} m"
    )
    print(
        f"prediction errors (steps back) per run: mean {np.mean([r.errors for r in runs]):.1f}; decision points per run: mean {np.mean([len(r.poses) for r in runs]):.1f} (taught: {len(route.records)})"
    )
    print("baseline: dead reckoning (the taught motions replayed blind, same slip):", end=" ")
    blind = _blind(cfg, route, n_runs)
    print(
        f"{np.mean(blind):.3f} m mean deviation, {sum(d <= cfg.success_radius_m for d in blind)} of {n_runs} within the radius"
    )
    if cfg.out_dir is not None:
        _figure(cfg.out_dir, route, runs, ok)
    summary = {
        "route_success": round(float(np.mean(ok)), 3),
        "route_deviation_m": round(float(np.mean(deviation)), 4),
        "route_end_error_m": round(float(np.median(ends)), 4),
        "route_errors": round(float(np.mean([r.errors for r in runs])), 2),
        "dead_reckoning_end_error_m": round(float(np.median(blind)), 4),
        "n_runs": n_runs,
        "n_images": len(route.records),
        "mode": cfg.mode,
        "copies": cfg.copies,
        **tables,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary))
    return 0


def _blind(cfg: EvalNavigationConfig, route: TaughtRoute, n: int) -> list[float]:
    """End errors of the taught motions replayed without looking (odometry only)."""
    out = []
    for k in range(n):
        pose, rng = _start(cfg, route, k, salt=1)
        for motion in ROUTE:
            pose = Arena.move(pose, motion, rng)
        out.append(float(np.hypot(pose.x_m - route.path[-1][0], pose.y_m - route.path[-1][1])))
    return out


def _figure(out: Path, route: TaughtRoute, runs: list[Run], ok: list[bool]) -> None:
    try:
        import matplotlib  # optional: telesdm[eval]

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # optional: telesdm[eval]
    except ImportError:  # checked in main; only a broken install gets here
        log.warning("matplotlib is not installed (pip install telesdm[eval]): no figure")
        return
    out.mkdir(parents=True, exist_ok=True)
    fig, (top, ax) = plt.subplots(2, 1, figsize=(8, 7.5), gridspec_kw={"height_ratios": [1, 3.2]})
    top.imshow(panorama_texture(), aspect="auto")
    top.set_title("the panorama around the testbed (unrolled)")
    top.axis("off")
    hx, hy = 1.5, 1.1
    ax.plot([-hx, hx, hx, -hx, -hx], [-hy, -hy, hy, hy, -hy], color="black", lw=1.5)
    for run, good in zip(runs, ok, strict=True):
        ax.plot(*run.path.T, lw=0.8, alpha=0.7, color="tab:orange" if good else "tab:red")
    ax.plot(*route.path.T, color="tab:blue", lw=2.5, label="taught path")
    ax.plot([], [], color="tab:orange", label="autonomous runs")
    ax.plot([], [], color="tab:red", label="failed runs")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(
        f"Fig. 6.2 analogue: {sum(ok)} of {len(runs)} autonomous runs followed the taught path"
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(out / "fig_6_2_routes.png", dpi=110)
    plt.close(fig)
    print(f"figure: {out / 'fig_6_2_routes.png'}")
