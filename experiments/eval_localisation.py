"""``telesdm eval localisation``: crossmodal room localisation of thesis Ch. 8, with baselines.

Usage::

    telesdm eval localisation                       # 18 rooms, 5 test days, ~2-4 min
    telesdm eval localisation --out-dir /tmp/loc    # and the PNGs; --quick: 8 rooms, seconds

Prints the rooms found per test day (laser, vision, crossmodal; NN on the same features), the
vision weight's effect, the rooms one by one and a JSON line (docs/mobile.md). Radius and weight
are chosen by leave-one-day-out on the training visits; test days are only ever predicted.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telesdm.errors import ConfigError
from telesdm.mobile.layout import ROOMS, SIMILAR_ROOMS, Room
from telesdm.mobile.localisation import CUES, MultiSDMLocaliser, NearestNeighbourRooms
from telesdm.mobile.visits import Sensing, collect, modality_blocks
from telesdm.mobile.world import OfficeWorld

__all__ = ["EvalLocalisationConfig", "main"]

log = logging.getLogger(__name__)

THESIS = {"laser": 12, "vision": 12, "crossmodal": 14}  # Fig. 8.6, of 18
TEST_DAY0 = 1000


@dataclass(frozen=True, kw_only=True)
class EvalLocalisationConfig:
    """Settings of ``telesdm eval localisation``."""

    out_dir: Path | None = field(
        default=None, metadata={"help": "folder for PNG figures (needs matplotlib)"}
    )
    seed: int = field(default=0, metadata={"help": "seed of the office (furniture, days, noise)"})
    test_seeds: int = field(default=5, metadata={"help": "test days, one visit of every room each"})
    radii: tuple[float, ...] = field(
        default=(0.0, 1.0, 1.5),
        metadata={"help": "SDM radii to choose from (units: median within-room distance)"},
    )
    vision_weights: tuple[float, ...] = field(
        default=(6.5, 20.0, 60.0), metadata={"help": "vision weights to choose from"}
    )
    sweep_weights: tuple[float, ...] = field(
        default=(1.0, 6.5, 20.0, 60.0, 200.0),
        metadata={"help": "vision weights of the weighting table"},
    )
    quick: bool = field(
        default=False, metadata={"help": "8 rooms, 3 training days, 2 test days, no tuning"}
    )

    def __post_init__(self) -> None:
        if self.test_seeds < 1:
            raise ConfigError("test_seeds", self.test_seeds, "must be >= 1")
        if not self.radii or min(self.radii) < 0:
            raise ConfigError("radii", self.radii, "need at least one radius >= 0")
        if not self.vision_weights or min(self.vision_weights) < 0:
            raise ConfigError(
                "vision_weights", self.vision_weights, "need at least one weight >= 0"
            )


def _sdm(blocks: dict[str, slice], radius: float, weight: float, seed: int) -> MultiSDMLocaliser:
    return MultiSDMLocaliser(blocks, vision_weight=weight, radius=radius, seed=seed)


def leave_one_day_out(
    make: Callable[[], Any], X: NDArray, y: NDArray, days: NDArray, cue: str = "crossmodal"
) -> float:
    """Rooms found per ``n_rooms`` visits when each training day is predicted by a model of
    the other days (a day holding a room seen on no other day is skipped)."""
    right = held_out = 0
    n_rooms = len(np.unique(y))
    for d in np.unique(days):
        train, held = days != d, days == d
        if len(np.unique(y[train])) < n_rooms:
            continue
        model = make().fit(X[train], y[train])
        right += int((model.predict(X[held], cue) == y[held]).sum())
        held_out += int(held.sum())
    return n_rooms * right / max(1, held_out)


def _per_day(model: Any, X: NDArray, y: NDArray, days: NDArray, cue: str) -> list[int]:
    pred = model.predict(X, cue)
    return [int((pred[days == d] == y[days == d]).sum()) for d in np.unique(days)]


def _tune(
    cfg: EvalLocalisationConfig, blocks: dict[str, slice], X: NDArray, y: NDArray, days: NDArray
) -> tuple[dict, dict]:
    """Validation scores of every (radius, weight) for the SDM and every weight for NN."""
    sdm_val = {
        (r, w): leave_one_day_out(functools.partial(_sdm, blocks, r, w, cfg.seed), X, y, days)
        for r in cfg.radii
        for w in cfg.vision_weights
    }
    nn_val = {
        w: leave_one_day_out(
            functools.partial(NearestNeighbourRooms, blocks, vision_weight=w), X, y, days
        )
        for w in cfg.vision_weights
    }
    return sdm_val, nn_val


def _best(scores: dict) -> Any:
    """The best key; ties go to the first in the grid order."""
    return max(scores, key=lambda k: (scores[k], -list(scores).index(k)))


def _row(label: str, counts: list[int], thesis: int | str = "") -> str:
    cells = " ".join(f"{c:5d}" for c in counts)
    return f"{label:<30} {cells}   {np.mean(counts):5.1f}   {thesis}"


def main(cfg: EvalLocalisationConfig) -> int:
    """Run the evaluation, print the tables and the JSON line; returns 0."""
    t0 = time.perf_counter()
    if cfg.out_dir is not None and importlib.util.find_spec("matplotlib") is None:
        raise ConfigError(
            "out_dir",
            str(cfg.out_dir),
            "needs matplotlib: pip install 'telesdm[eval]' (or no --out-dir)",
        )
    rooms = [r for r in ROOMS if not cfg.quick or r.name in SIMILAR_ROOMS]
    n_test = 2 if cfg.quick else cfg.test_seeds
    sensing = Sensing()
    blocks = modality_blocks(sensing)
    with OfficeWorld(seed=cfg.seed, rooms=ROOMS) as world:
        train_days = {r.name: range(min(r.n_train, 3) if cfg.quick else r.n_train) for r in rooms}
        X, y, train = collect(world, sensing, train_days)
        Xt, yt, test = collect(
            world, sensing, {r.name: range(TEST_DAY0, TEST_DAY0 + n_test) for r in rooms}
        )
    days = np.array([v.day for v in train])
    tdays = np.array([v.day for v in test])
    n_rooms = len(rooms)
    print(
        f"# Crossmodal localisation: {n_rooms} rooms, {len(y)} training visits (Table 8.1), {n_test} test days of {n_rooms} visits (seed {cfg.seed})"
    )

    if cfg.quick:
        radius, weight, nn_weight = 1.0, 20.0, 20.0
        sdm_val: dict = {}
    else:
        sdm_val, nn_val = _tune(cfg, blocks, X, y, days)
        radius, weight = _best(sdm_val)
        nn_weight = _best(nn_val)
        print(f"\n## Validation: leave-one-day-out on the training visits, rooms of {n_rooms}")
        print("SDM radius \\ vision weight " + " ".join(f"{w:>6g}" for w in cfg.vision_weights))
        for r in cfg.radii:
            print(f"{r:<27g} " + " ".join(f"{sdm_val[(r, w)]:>6.1f}" for w in cfg.vision_weights))
        print(
            f"{'NN (euclidean)':<27} " + " ".join(f"{nn_val[w]:>6.1f}" for w in cfg.vision_weights)
        )
        print(
            f"chosen: SDM radius {radius:g} and vision weight {weight:g}; NN vision weight {nn_weight:g}"
            + (" (radius 0: every visit its own hard location)" if radius == 0 else "")
        )

    sdm = _sdm(blocks, radius, weight, cfg.seed).fit(X, y)
    nn = NearestNeighbourRooms(blocks, vision_weight=nn_weight).fit(X, y)
    nn_l1 = NearestNeighbourRooms(blocks, vision_weight=nn_weight, metric="manhattan").fit(X, y)
    counts = {f"sdm_{c}": _per_day(sdm, Xt, yt, tdays, c) for c in CUES}
    counts |= {f"nn_{c}": _per_day(nn, Xt, yt, tdays, c) for c in CUES}
    counts["nn_l1_crossmodal"] = _per_day(nn_l1, Xt, yt, tdays, "crossmodal")

    print(
        f"\n## Fig. 8.6: rooms localised correctly, of {n_rooms}, per test day (day {TEST_DAY0}..)"
    )
    print(
        f"{'':<30} "
        + " ".join(f"d{d - TEST_DAY0:<4d}" for d in np.unique(tdays))
        + "    mean   thesis (of 18)"
    )
    for c in CUES:
        print(
            _row(f"SDM {c}" + (" only" if c != "crossmodal" else ""), counts[f"sdm_{c}"], THESIS[c])
        )
    for c in CUES:
        print(_row(f"NN (euclidean) {c}", counts[f"nn_{c}"]))
    print(_row("NN (manhattan) crossmodal", counts["nn_l1_crossmodal"]))
    print(f"chance: 1 room of {n_rooms} per day")

    sweep = _weight_table(cfg, blocks, (X, y, days), (Xt, yt, tdays), radius, sdm_val)
    per_room = _room_table(sdm, Xt, yt)
    if cfg.out_dir is not None:
        _figures(cfg.out_dir, per_room, rooms)

    summary = {
        "crossmodal_rooms": round(float(np.mean(counts["sdm_crossmodal"])), 2),
        "laser_rooms": round(float(np.mean(counts["sdm_laser"])), 2),
        "vision_rooms": round(float(np.mean(counts["sdm_vision"])), 2),
        "nn_rooms": round(float(np.mean(counts["nn_crossmodal"])), 2),
        "nn_laser_rooms": round(float(np.mean(counts["nn_laser"])), 2),
        "nn_vision_rooms": round(float(np.mean(counts["nn_vision"])), 2),
        "nn_manhattan_rooms": round(float(np.mean(counts["nn_l1_crossmodal"])), 2),
        "n_rooms": n_rooms,
        "test_days": n_test,
        "crossmodal_per_day": counts["sdm_crossmodal"],
        "radius": radius,
        "vision_weight": weight,
        "nn_vision_weight": nn_weight,
        "weight_sweep": sweep,
        "thesis": THESIS,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary))
    return 0


def _weight_table(
    cfg: EvalLocalisationConfig,
    blocks: dict[str, slice],
    train: tuple[NDArray, NDArray, NDArray],
    test: tuple[NDArray, NDArray, NDArray],
    radius: float,
    sdm_val: dict,
) -> dict[str, float]:
    """Crossmodal rooms against the vision weight, at the chosen radius (Sect. 8.3.4)."""
    X, y, days = train
    Xt, yt, tdays = test
    print(
        f"\n## Modality weighting (Sect. 8.2.3, 8.3.4): crossmodal rooms of {len(np.unique(y))} at radius {radius:g}"
    )
    print(
        "laser 722 dims, vision 36: at weight 1 the laser portion outweighs vision ~20x by length"
    )
    print(f"{'vision weight':<22} {'validation':>10} {'test mean':>10}")
    out: dict[str, float] = {}
    for w in (0.0, *cfg.sweep_weights):
        model = _sdm(blocks, radius, w, cfg.seed).fit(X, y)
        cue = "laser" if w == 0 else "crossmodal"
        on_test = float(np.mean(_per_day(model, Xt, yt, tdays, cue)))
        if cfg.quick:
            val = float("nan")
        elif (radius, w) in sdm_val:
            val = sdm_val[(radius, w)]
        else:
            val = leave_one_day_out(
                functools.partial(_sdm, blocks, radius, w, cfg.seed), X, y, days, cue
            )
        label = "0 (laser only)" if w == 0 else f"{w:g}" + (" (thesis)" if w == 60 else "")
        print(f"{label:<22} {val:>10.1f} {on_test:>10.1f}")
        out[f"{w:g}"] = round(on_test, 2)
    return out


def _room_table(
    sdm: MultiSDMLocaliser, Xt: NDArray, yt: NDArray
) -> dict[str, dict[str, tuple[int, float]]]:
    """Per room and cue: test days right, and the mean belief of the true room (x100)."""
    classes = list(sdm.classes_)
    out: dict[str, dict[str, tuple[int, float]]] = {r: {} for r in classes}
    for c in CUES:
        proba = sdm.predict_proba(Xt, c)
        pred = sdm.classes_[proba.argmax(axis=1)]
        for r in classes:
            idx = yt == r
            out[r][c] = (
                int((pred[idx] == r).sum()),
                float(100 * proba[idx, classes.index(r)].mean()),
            )
    n = int((yt == classes[0]).sum())
    print(
        f"\n## Per room (Fig. 8.6 bars): days right of {n}, mean belief of the true room x100 (uniform {100 / len(classes):.1f})"
    )
    print(f"{'room':<12} " + "  ".join(f"{c:>16}" for c in CUES))
    for r in classes:
        print(f"{r:<12} " + "  ".join(f"{out[r][c][0]:>7d} {out[r][c][1]:>8.2f}" for c in CUES))
    return out


def _figures(
    out: Path, per_room: dict[str, dict[str, tuple[int, float]]], rooms: list[Room]
) -> None:
    try:
        import matplotlib  # optional: telesdm[eval]

        matplotlib.use("Agg")
        import matplotlib.patches as mpatches  # optional: telesdm[eval]
        import matplotlib.pyplot as plt  # optional: telesdm[eval]
    except ImportError:  # checked in main; only a broken install gets here
        log.warning("matplotlib is not installed (pip install telesdm[eval]): no figures")
        return
    out.mkdir(parents=True, exist_ok=True)
    names = list(per_room)
    colours = {"laser": "tab:red", "vision": "gold", "crossmodal": "tab:green"}
    fig, ax = plt.subplots(figsize=(12, 4.5))
    x = np.arange(len(names))
    for k, c in enumerate(CUES):
        right = [per_room[r][c][0] for r in names]
        n_days = max([*right, 1])
        vals = [per_room[r][c][1] * len(names) / 100 for r in names]  # 1 = uniform
        bars = ax.bar(
            x + (k - 1) * 0.27,
            vals,
            0.27,
            color=colours[c],
            label=c,
            edgecolor="black",
            linewidth=0.4,
        )
        for bar, ok in zip(bars, right, strict=True):
            if ok < (n_days + 1) / 2:  # wrong on most days: a crossed bar, as in Fig. 8.6
                bar.set_hatch("xx")
    ax.axhline(1.0, color="grey", lw=0.8, ls="--", label="uniform belief")
    low = min(v[c][1] for v in per_room.values() for c in CUES) * len(names) / 100
    ax.set_ylim(min(low, 1.0) - 0.005, None)
    ax.set_xticks(x, names, rotation=45, ha="right")
    ax.set_ylabel("belief of the true room / uniform (Eq. 8.5)")
    ax.set_title(
        "Crossmodal localisation (Fig. 8.6 analogue): crossed bars are rooms missed on most test days"
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig_8_6_beliefs.png", dpi=110)
    plt.close(fig)

    most = max(v["crossmodal"][0] for v in per_room.values())
    fig, ax = plt.subplots(figsize=(12, 4))
    for room in rooms:
        if room.side == "C":
            continue
        (x0, y0), (x1, y1) = room.to_world(0, 0), room.to_world(room.width_m, room.depth_m)
        ax.add_patch(
            mpatches.Rectangle((min(x0, x1), min(y0, y1)), abs(x1 - x0), abs(y1 - y0), fill=False)
        )
    for room in rooms:
        cx, cy = room.capture_xy_m
        found = per_room.get(room.name, {}).get("crossmodal", (0, 0.0))[0]
        ax.plot(cx, cy, "o", color="tab:green" if found >= most / 2 else "tab:red")
        ax.annotate(f"{room.name}", (cx, cy), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_title("The office floor and its capture points (green: found on most test days)")
    fig.tight_layout()
    fig.savefig(out / "floor_plan.png", dpi=110)
    plt.close(fig)
    print(f"\nfigures: {out / 'fig_8_6_beliefs.png'}, {out / 'floor_plan.png'}")
