"""``telesdm eval localisation``: crossmodal room localisation of thesis Ch. 8, with baselines.

Usage::

    telesdm eval localisation                       # 18 rooms, 5 test days, ~2-4 min
    telesdm eval localisation --out-dir /tmp/loc    # and the PNGs; --quick: 8 rooms, seconds

Prints the rooms found per test day (laser, vision, crossmodal; NN on the same features), the
vision weight's effect, the rooms one by one and a JSON line (docs/mobile.md). The crossmodal
reading is the evidence rule (each partial cue's error weighted by the mean over the variance of
its leave-one-day-out margin on the training visits); the vector and beliefs rules, their rule and
vision weight chosen by leave-one-day-out, are printed beside it. Test days are only ever
predicted.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import logging
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telesdm.errors import ConfigError
from telesdm.mobile.cues import CUES, balanced_vision_weight
from telesdm.mobile.layout import ROOMS, SIMILAR_ROOMS, Room
from telesdm.mobile.localisation import Combine, MultiSDMLocaliser, NearestNeighbourRooms
from telesdm.mobile.visits import Sensing, collect, modality_blocks
from telesdm.mobile.world import OfficeWorld

__all__ = ["EvalLocalisationConfig", "main"]

log = logging.getLogger(__name__)

THESIS = {"laser": 12, "vision": 12, "crossmodal": 14}  # Fig. 8.6, of 18
TEST_DAY0 = 1000
COMBINES: tuple[Combine, ...] = ("beliefs", "vector")  # ties on validation go to the first


@dataclass(frozen=True, kw_only=True)
class EvalLocalisationConfig:
    """Settings of ``telesdm eval localisation``."""

    out_dir: Path | None = field(
        default=None, metadata={"help": "folder for PNG figures (needs matplotlib)"}
    )
    seed: int = field(default=0, metadata={"help": "seed of the office (furniture, days, noise)"})
    test_seeds: int = field(default=5, metadata={"help": "test days, one visit of every room each"})
    radius: float = field(
        default=1.2,
        metadata={
            "help": "SDM radius in units of the noise level (mean distance between two visits"
            " of one room); Sect. 6.2 sets it 20%% above the noise"
        },
    )
    vision_weights: tuple[float, ...] = field(
        default=(20.0, 10.0, 40.0),
        metadata={"help": "vision weights to choose from (first: 20, balanced by length)"},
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
        if not self.radius >= 0:
            raise ConfigError("radius", self.radius, "must be >= 0")
        if not self.vision_weights or min(self.vision_weights) < 0:
            raise ConfigError(
                "vision_weights", self.vision_weights, "need at least one weight >= 0"
            )


def _sdm(
    blocks: dict[str, slice], radius: float, weight: float, seed: int, combine: Combine = "vector"
) -> MultiSDMLocaliser:
    return MultiSDMLocaliser(
        blocks, vision_weight=weight, radius=radius, seed=seed, combine=combine
    )


def _evidence_line(label: str, model: Any) -> str:
    m = model.validation_margins_
    w = model.evidence_
    ratio = w["vision"] / w["laser"] if w["laser"] > 0 else float("inf")
    parts = [
        f"{k} margin {np.mean(m[k]):.0f} +- {np.std(m[k]):.0f} (right {np.mean(m[k] > 0):.0%})"
        for k in ("laser", "vision")
    ]
    return f"{label}: " + ", ".join(parts) + f" -> w_vision / w_laser = {ratio:.2f}"


def leave_one_day_out(
    make: Callable[[], Any],
    X: NDArray,
    y: NDArray,
    days: NDArray,
    cue: str = "crossmodal",
    combines: tuple[Combine, ...] = ("vector",),
) -> dict[Combine, float]:
    """Rooms found per ``n_rooms`` visits when each training day is predicted by a model of
    the other days (a day holding a room seen on no other day is skipped), for each crossmodal
    rule in ``combines`` (one fit per day serves them all)."""
    right = dict.fromkeys(combines, 0)
    held_out = 0
    n_rooms = len(np.unique(y))
    for d in np.unique(days):
        train, held = days != d, days == d
        if len(np.unique(y[train])) < n_rooms:
            continue
        model = make().fit(X[train], y[train])
        for c in combines:
            model.combine = c
            right[c] += int((model.predict(X[held], cue) == y[held]).sum())
        held_out += int(held.sum())
    return {c: n_rooms * right[c] / max(1, held_out) for c in combines}


def _per_day(model: Any, X: NDArray, y: NDArray, days: NDArray, cue: str) -> list[int]:
    pred = model.predict(X, cue)
    return [int((pred[days == d] == y[days == d]).sum()) for d in np.unique(days)]


def _tune(
    cfg: EvalLocalisationConfig, blocks: dict[str, slice], X: NDArray, y: NDArray, days: NDArray
) -> tuple[dict, dict]:
    """Validation scores of every (rule, weight) for the SDM and for the Manhattan NN."""
    sdm_val: dict[tuple[Combine, float], float] = {}
    nn_val: dict[tuple[Combine, float], float] = {}
    for w in cfg.vision_weights:
        make_sdm = functools.partial(_sdm, blocks, cfg.radius, w, cfg.seed)
        make_nn = functools.partial(
            NearestNeighbourRooms, blocks, vision_weight=w, metric="manhattan"
        )
        for val, make in ((sdm_val, make_sdm), (nn_val, make_nn)):
            for c, score in leave_one_day_out(make, X, y, days, combines=COMBINES).items():
                val[(c, w)] = score
    order = [(c, w) for w in cfg.vision_weights for c in COMBINES]
    return {k: sdm_val[k] for k in order}, {k: nn_val[k] for k in order}


def _best(scores: dict) -> Any:
    """The best key; ties go to the first in the grid order."""
    return max(scores, key=lambda k: (scores[k], -list(scores).index(k)))


def _row(label: str, counts: list[int], thesis: int | str = "") -> str:
    cells = " ".join(f"{c:5d}" for c in counts)
    return f"{label:<34} {cells}   {np.mean(counts):5.1f}   {thesis}"


def _misses(model: Any, X: NDArray, y: NDArray, cue: str) -> dict[str, int]:
    """Wrong answers as ``"true -> taken for"``: count, most frequent first."""
    pred = model.predict(X, cue)
    pairs = Counter(f"{a} -> {b}" for a, b in zip(y, pred, strict=True) if a != b)
    return dict(pairs.most_common())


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

    balanced = balanced_vision_weight(blocks)
    if cfg.quick:
        combine, weight = COMBINES[0], balanced
        nn_combine, nn_weight = combine, weight
        sdm_val: dict = {}
    else:
        sdm_val, nn_val = _tune(cfg, blocks, X, y, days)
        combine, weight = _best(sdm_val)
        nn_combine, nn_weight = _best(nn_val)
        print(
            f"\n## Validation: leave-one-day-out on the training visits, rooms of {n_rooms}"
            f" (SDM radius {cfg.radius:g} x noise)"
        )
        print(f"{'rule / vision weight':<27} " + " ".join(f"{w:>6g}" for w in cfg.vision_weights))
        for label, val in (("SDM", sdm_val), ("NN (manhattan)", nn_val)):
            for rule in COMBINES:
                print(
                    f"{label + ' ' + rule:<27} "
                    + " ".join(f"{val[(rule, w)]:>6.1f}" for w in cfg.vision_weights)
                )
        print(
            f"chosen: SDM {combine} at vision weight {weight:g}; NN {nn_combine} at {nn_weight:g}"
            " (ties go to beliefs and to the first weight)"
        )

    other: Combine = "vector" if combine == "beliefs" else "beliefs"
    # the crossmodal reading: the evidence rule, one memory read with the three cues; the
    # memory's own distances (allocation, radius) weight vision by length (balanced)
    sdm = _sdm(blocks, cfg.radius, balanced, cfg.seed, "evidence").fit(X, y, days=days)
    ram = _sdm(blocks, 0.0, balanced, cfg.seed, "evidence").fit(X, y, days=days)
    tuned = _sdm(blocks, cfg.radius, weight, cfg.seed, combine).fit(X, y)
    nn = NearestNeighbourRooms(blocks, vision_weight=balanced, combine="evidence").fit(
        X, y, days=days
    )
    nn_l1 = NearestNeighbourRooms(
        blocks, vision_weight=balanced, combine="evidence", metric="manhattan"
    ).fit(X, y, days=days)
    nn_l1_tuned = NearestNeighbourRooms(
        blocks, vision_weight=nn_weight, combine=nn_combine, metric="manhattan"
    ).fit(X, y)
    counts = {f"sdm_{c}": _per_day(sdm, Xt, yt, tdays, c) for c in CUES}
    counts |= {f"nn_{c}": _per_day(nn, Xt, yt, tdays, c) for c in CUES}
    counts |= {f"nn_l1_{c}": _per_day(nn_l1, Xt, yt, tdays, c) for c in CUES}
    counts["ram_crossmodal"] = _per_day(ram, Xt, yt, tdays, "crossmodal")
    counts["sdm_tuned"] = _per_day(tuned, Xt, yt, tdays, "crossmodal")
    tuned.combine = other
    counts["sdm_other"] = _per_day(tuned, Xt, yt, tdays, "crossmodal")
    tuned.combine = combine
    counts["nn_l1_tuned"] = _per_day(nn_l1_tuned, Xt, yt, tdays, "crossmodal")

    print(
        f"\n## Fig. 8.6: rooms localised correctly, of {n_rooms}, per test day (day {TEST_DAY0}..)"
    )
    print(
        f"{'':<34} "
        + " ".join(f"d{d - TEST_DAY0:<4d}" for d in np.unique(tdays))
        + "    mean   thesis (of 18)"
    )
    for c in CUES:
        label = f"SDM {c}" + (" only" if c != "crossmodal" else " (evidence)")
        print(_row(label, counts[f"sdm_{c}"], THESIS[c]))
    print(_row(f"SDM crossmodal ({combine}, w {weight:g})", counts["sdm_tuned"]))
    print(_row(f"SDM crossmodal ({other}, w {weight:g})", counts["sdm_other"]))
    print(_row("SDM radius 0 crossmodal (= L1 NN)", counts["ram_crossmodal"]))
    for name, key in (("euclidean", "nn"), ("manhattan", "nn_l1")):
        for c in CUES:
            print(_row(f"NN ({name}) {c}", counts[f"{key}_{c}"]))
    print(_row(f"NN (manhattan) {nn_combine}, w {nn_weight:g}", counts["nn_l1_tuned"]))
    print(f"chance: 1 room of {n_rooms} per day")
    print(
        "evidence rule: crossmodal error = w_laser theta_laser + w_vision theta_vision, w = mean /"
        " variance of each partial cue's margin (best wrong room - true room) by leave-one-day-out"
        " on the training visits"
    )
    print(_evidence_line("  SDM", sdm))
    print(_evidence_line("  NN (manhattan)", nn_l1))
    print(
        f"SDM: {np.mean([len(m.rows) for m in sdm.memories_]):.1f} hard locations per room,"
        f" radius {sdm.radius_:.0f} = {cfg.radius:g} x noise {sdm.noise_:.0f}"
    )
    wins = _paired(sdm, Xt, yt)
    print(
        "crossmodal right where vision alone is wrong: {cross_not_vision}, the reverse:"
        " {vision_not_cross}; right where the laser alone is wrong: {cross_not_laser}, the"
        " reverse: {laser_not_cross}".format(**wins)
    )
    misses = {c: _misses(sdm, Xt, yt, c) for c in CUES}
    for c in CUES:
        print(f"misses, {c}: " + (", ".join(f"{k} x{v}" for k, v in misses[c].items()) or "none"))

    sweep = _weight_table(cfg, blocks, (X, y, days), (Xt, yt, tdays), combine, sdm_val)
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
        "nn_manhattan_laser_rooms": round(float(np.mean(counts["nn_l1_laser"])), 2),
        "nn_manhattan_vision_rooms": round(float(np.mean(counts["nn_l1_vision"])), 2),
        "radius0_rooms": round(float(np.mean(counts["ram_crossmodal"])), 2),
        f"crossmodal_{combine}_rooms": round(float(np.mean(counts["sdm_tuned"])), 2),
        f"crossmodal_{other}_rooms": round(float(np.mean(counts["sdm_other"])), 2),
        "nn_manhattan_tuned_rooms": round(float(np.mean(counts["nn_l1_tuned"])), 2),
        "crossmodal_rule": "evidence",
        "evidence_ratio": round(sdm.evidence_["vision"] / max(sdm.evidence_["laser"], 1e-300), 3),
        "n_rooms": n_rooms,
        "test_days": n_test,
        "per_day": {k: counts[k] for k in ("sdm_laser", "sdm_vision", "sdm_crossmodal")},
        "radius": cfg.radius,
        "noise_level": round(sdm.noise_, 1),
        "locations_per_room": round(float(np.mean([len(m.rows) for m in sdm.memories_])), 2),
        "combine": combine,
        "vision_weight": weight,
        "memory_vision_weight": round(balanced, 3),
        "nn_combine": nn_combine,
        "nn_vision_weight": nn_weight,
        "paired": wins,
        "misses": misses,
        "weight_sweep": sweep,
        "thesis": THESIS,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary))
    return 0


def _paired(sdm: MultiSDMLocaliser, Xt: NDArray, yt: NDArray) -> dict[str, int]:
    """Visits one cue gets right and the other wrong (can a combination win at all?)."""
    ok = {c: sdm.predict(Xt, c) == yt for c in CUES}
    cross = ok["crossmodal"]
    return {
        "cross_not_vision": int((cross & ~ok["vision"]).sum()),
        "vision_not_cross": int((ok["vision"] & ~cross).sum()),
        "cross_not_laser": int((cross & ~ok["laser"]).sum()),
        "laser_not_cross": int((ok["laser"] & ~cross).sum()),
        "both_unimodal_wrong": int((~ok["laser"] & ~ok["vision"]).sum()),
    }


def _weight_table(
    cfg: EvalLocalisationConfig,
    blocks: dict[str, slice],
    train: tuple[NDArray, NDArray, NDArray],
    test: tuple[NDArray, NDArray, NDArray],
    combine: Combine,
    sdm_val: dict,
) -> dict[str, dict[str, float]]:
    """Crossmodal rooms against the vision weight for both rules (Sect. 8.3.4)."""
    X, y, days = train
    Xt, yt, tdays = test
    print(
        f"\n## Modality weighting (Sect. 8.2.3, 8.3.4): crossmodal rooms of {len(np.unique(y))}"
        f" at radius {cfg.radius:g} x noise, validation / test mean (chosen rule: {combine})"
    )
    print(
        "laser 722 dims, vision 36: at weight 1 the laser portion outweighs vision ~20x by length;"
        " the beliefs rule uses the weight only in the memory's distances (allocation, radius)"
    )
    print(
        "evidence: test only (its weights come from the margins, not from this table; the vision"
        " weight is then the memory's own, for allocation and radius)"
    )
    print(f"{'vision weight':<22} " + " ".join(f"{c:>15}" for c in COMBINES) + f" {'evidence':>9}")
    out: dict[str, dict[str, float]] = {}
    for w in (0.0, *cfg.sweep_weights):
        model = _sdm(blocks, cfg.radius, w, cfg.seed).fit(X, y)
        cue = "laser" if w == 0 else "crossmodal"
        on_test: dict[str, float] = {}
        for c in COMBINES:
            model.combine = c
            on_test[c] = float(np.mean(_per_day(model, Xt, yt, tdays, cue)))
        if w == 0:
            on_test["evidence"] = on_test[COMBINES[0]]  # no vision portion: the laser alone
        else:
            ev = _sdm(blocks, cfg.radius, w, cfg.seed, "evidence").fit(X, y, days=days)
            on_test["evidence"] = float(np.mean(_per_day(ev, Xt, yt, tdays, cue)))
        if cfg.quick:
            val = dict.fromkeys(COMBINES, float("nan"))
        elif all((c, w) in sdm_val for c in COMBINES):
            val = {c: sdm_val[(c, w)] for c in COMBINES}
        else:
            make = functools.partial(_sdm, blocks, cfg.radius, w, cfg.seed)
            val = leave_one_day_out(make, X, y, days, cue, COMBINES)  # type: ignore[assignment]
        label = "0 (laser only)" if w == 0 else f"{w:g}" + (" (thesis)" if w == 60 else "")
        print(
            f"{label:<22} "
            + " ".join(f"{val[c]:>7.1f} {on_test[c]:>7.1f}" for c in COMBINES)
            + f" {on_test['evidence']:>9.1f}"
        )
        out[f"{w:g}"] = {c: round(v, 2) for c, v in on_test.items()}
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
