"""``telesdm eval intention``: Experiments A-E of thesis Ch. 7 with baselines in the same run.

Usage::

    telesdm eval intention                      # the recorded data set (telesdm record)
    telesdm eval intention --synthetic          # the synthetic stand-in (no recordings needed)
    telesdm eval intention --no-basic-motions --noise-runs 3

Prints Table 7.2 (success per teacher-user skill), Fig. 7.11 (time until correct
classification: median and quartiles), Tables 7.3/7.4 (per task), Table 7.5 (white noise on the
trigger), accuracy at 10/20/30/50/100 % of the trajectory, earliness and the harmonic mean of
the ``decided`` commit rule against 1-NN DTW and 1-NN Euclidean on the same splits, the Brier
score, and the accuracy-at-prefix table on UEA BasicMotions (shipped inside the ``aeon`` wheel)
against 1-NN DTW. The last line is one JSON object. No hyperparameter is tuned on test data:
the classifier runs with its defaults, its calibration is fitted by cross-validation on each
training split, and the baselines' thresholds by leave-one-out on the training split.
"""

from __future__ import annotations

import importlib.util
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from telesdm.memory.classifier import MultiSDMClassifier
from telesdm.memory.intent_baselines import FRACTIONS, NearestDTW, NearestEuclid, commit_stats
from telesdm.memory.intent_baselines import harmonic_mean as hm_of
from telesdm.memory.intent_data import (
    Demo,
    blocks_for,
    load_demos,
    periodic_for,
    synthetic_demos,
)
from telesdm.memory.intent_experiments import (
    EXPERIMENTS,
    PREFIXES,
    SKILL_CELL,
    Outcome,
    score_trace,
    splits,
)

__all__ = ["EvalIntentionConfig", "load_basic_motions", "main"]

log = logging.getLogger(__name__)
_FRAC_IDX = [int(np.argmin(np.abs(FRACTIONS - p))) for p in PREFIXES]


@dataclass(frozen=True, kw_only=True)
class EvalIntentionConfig:
    """Settings of ``telesdm eval intention``."""

    data: Path | None = field(
        default=None, metadata={"help": "data set directory (default: the telesdm record cache)"}
    )
    synthetic: bool = field(default=False, metadata={"help": "use the synthetic data set"})
    seed: int = field(default=0, metadata={"help": "seed of the random splits and the noise"})
    noise_runs: int = field(default=10, metadata={"help": "noisy trials per level (Table 7.5)"})
    baselines: bool = field(default=True, metadata={"help": "run 1-NN DTW and 1-NN Euclidean"})
    basic_motions: bool = field(default=True, metadata={"help": "evaluate UEA BasicMotions too"})
    modalities: tuple[str, ...] = field(
        default=("joints", "tool_pose"),
        metadata={"help": "feature blocks: joints, tool_pose, stylus, force (recorded data only)"},
    )
    select: bool = field(
        default=True,
        metadata={
            "help": "choose between these and joints only by CV log loss on each training split"
        },
    )
    plots: Path | None = field(
        default=None, metadata={"help": "folder for Fig. 7.8 / 7.11 PNGs (needs matplotlib)"}
    )


def _demos(cfg: EvalIntentionConfig) -> tuple[list[Demo], str]:
    if cfg.synthetic:
        return synthetic_demos(cfg.seed), "synthetic"
    try:
        return load_demos(cfg.data, cfg.modalities), str(cfg.data or "recorded data set")
    except Exception as exc:  # no recordings: say so and fall back
        log.warning("no recorded data set (%s); using the synthetic one", exc)
        return synthetic_demos(cfg.seed), "synthetic (no recordings found)"


def _run(
    train: list[Demo],
    test: list[Demo],
    seed: int,
    baselines: bool,
    mods: tuple[str, ...],
    select: bool,
) -> dict:
    """Fit (choosing the feature set by cross-validated log loss on ``train``), test, baselines."""
    candidates = [mods] + ([("joints",)] if select and mods != ("joints",) else [])
    best = None
    for cand in candidates:
        cols = list(range(sum(len(c) for c in blocks_for(cand).values())))
        blocks = blocks_for(cand) if len(cand) > 1 else None
        clf = MultiSDMClassifier(seed=seed, blocks=blocks, periodic=periodic_for(cand)).fit(
            [d.x[:, cols] for d in train],
            [d.task for d in train],
            groups=[d.operator for d in train],
        )
        if best is None or clf.calibration_.cv_log_loss < best[0].calibration_.cv_log_loss:
            best = (clf, cols, cand)
    assert best is not None
    clf, cols, chosen = best
    train = [Demo(d.x[:, cols], d.task, d.operator, d.skilled) for d in train]
    test = [Demo(d.x[:, cols], d.task, d.operator, d.skilled) for d in test]
    classes = list(clf.classes_)
    outcomes = [score_trace(clf.trace(d.x), classes, d.task) for d in test]
    res: dict = {"outcomes": outcomes, "clf": clf, "base": {}, "test": test, "features": chosen}
    if baselines:
        for name, cls in (("dtw", NearestDTW), ("euclid", NearestEuclid)):
            b = cls().fit([d.x for d in train], [d.task for d in train])
            curves = [b.curve(d.x) for d in test]
            y = [d.task for d in test]
            acc_at = [
                np.mean([c[j][0] == t for c, t in zip(curves, y, strict=True)]) for j in _FRAC_IDX
            ]
            acc, earl = commit_stats(curves, y, b.tau_)
            res["base"][name] = {"acc_at": acc_at, "acc": acc, "earl": earl, "n": len(y)}
    return res


def _pct(v: float) -> str:
    return f"{100 * v:6.1f}%"


def _quart(v: list[float]) -> str:
    if not v:
        return "   -"
    q = np.percentile(v, [0, 25, 50, 75, 100])
    return "  ".join(f"{100 * x:5.1f}" for x in q)


def _noise_table(
    demos: list[Demo],
    split: tuple[list[int], list[int]],
    cfg: EvalIntentionConfig,
    features: tuple[str, ...],
) -> list[tuple[int, float, float]]:
    blocks = blocks_for(features) if len(features) > 1 else None
    cols = list(range(sum(len(c) for c in blocks_for(features).values())))
    train = [Demo(demos[i].x[:, cols], demos[i].task, demos[i].operator, True) for i in split[0]]
    test = [Demo(demos[i].x[:, cols], demos[i].task, demos[i].operator, True) for i in split[1]]
    clf = MultiSDMClassifier(seed=cfg.seed, blocks=blocks, periodic=periodic_for(features)).fit(
        [d.x for d in train], [d.task for d in train]
    )
    task = "bottom_object" if any(d.task == "bottom_object" for d in test) else test[0].task
    trig = next(d for d in test if d.task == task)
    std = np.concatenate([d.x for d in train]).std(axis=0)
    rng = np.random.default_rng(cfg.seed)
    rows = []
    for level in range(0, 101, 10):
        ttc, errors = [], 0
        for _ in range(cfg.noise_runs):
            noisy = trig.x + rng.normal(size=trig.x.shape) * std * level / 100.0
            o = score_trace(clf.trace(noisy), list(clf.classes_), task)
            if o.correct:
                ttc.append(o.time_to_correct)
            else:
                errors += 1
        rows.append((level, float(np.mean(ttc)) if ttc else float("nan"), errors / cfg.noise_runs))
    return rows


def _unknown_table(
    demos: list[Demo],
    split: tuple[list[int], list[int]],
    features: tuple[str, ...],
    cfg: EvalIntentionConfig,
) -> tuple[float, float]:
    """Sect. 7.6: leave one task out of experiment D's training set; how often is a trajectory
    of the left-out task flagged ``unknown`` at its end, and how often one of a learnt task."""
    blocks = blocks_for(features) if len(features) > 1 else None
    cols = list(range(sum(len(c) for c in blocks_for(features).values())))
    tasks = sorted({demos[i].task for i in split[0]})
    print("\n## Unknown tasks (Sect. 7.6, Eq. 7.2): one task left out of experiment D's training")
    print(f"{'left-out task':<20} unknown (left out)   unknown (learnt tasks)")
    hits, alarms = [], []
    for t in tasks:
        train = [demos[i] for i in split[0] if demos[i].task != t]
        clf = MultiSDMClassifier(seed=cfg.seed, blocks=blocks, periodic=periodic_for(features)).fit(
            [d.x[:, cols] for d in train],
            [d.task for d in train],
            groups=[d.operator for d in train],
        )
        test = [demos[i] for i in split[1]]
        flags = clf.is_unknown([d.x[:, cols] for d in test])
        new = [f for f, d in zip(flags, test, strict=True) if d.task == t]
        old = [f for f, d in zip(flags, test, strict=True) if d.task != t]
        hits += new
        alarms += old
        print(f"{t:<20} {_pct(float(np.mean(new))):>12}        {_pct(float(np.mean(old))):>12}")
    print(f"{'all':<20} {_pct(float(np.mean(hits))):>12}        {_pct(float(np.mean(alarms))):>12}")
    return float(np.mean(hits)), float(np.mean(alarms))


def _plots(folder: Path, results: dict[str, list[dict]], ttc: dict[str, list[float]]) -> None:
    """Fig. 7.8 (relative error of each SDM over progress) and Fig. 7.11 (box plot)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("plots: matplotlib is not installed; skipped")
        return
    folder.mkdir(parents=True, exist_ok=True)
    r = results["A"][0]
    clf, demo = r["clf"], r["test"][0]
    trace = clf.trace(demo.x)
    theta = trace.errors
    rel = 100 * theta / np.maximum(theta.sum(axis=1, keepdims=True), 1e-300)
    prog = 100 * np.arange(1, len(rel) + 1) / len(rel)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for c, name in enumerate(clf.classes_):
        ax.plot(prog, rel[:, c], lw=2.5 if name == demo.task else 1.2, label=str(name))
    ax.set_xlabel("Progress in %")
    ax.set_ylabel("Relative error Θ in %")
    ax.set_title(f"Fig. 7.8: trigger {demo.task} (operator {demo.operator}), experiment A")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(folder / "fig_7_8_relative_error.png", dpi=120)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.boxplot([[100 * v for v in ttc[e]] for e in EXPERIMENTS], whis=(0, 100))
    ax.set_xticks(range(1, len(EXPERIMENTS) + 1), [SKILL_CELL[e] for e in EXPERIMENTS], fontsize=7)
    ax.set_ylabel("% of the trajectory")
    ax.set_title("Fig. 7.11: duration until correct classification")
    fig.tight_layout()
    fig.savefig(folder / "fig_7_11_time_to_correct.png", dpi=120)
    plt.close("all")
    print(f"plots written to {folder}")


def _read_ts(path: Path) -> tuple[list[np.ndarray], list[str]]:
    X, y = [], []
    data = False
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.lower().startswith("@data"):
            data = True
            continue
        if data:
            *dims, label = line.split(":")
            X.append(np.array([[float(v) for v in d.split(",")] for d in dims]).T)
            y.append(label)
    return X, y


def load_basic_motions() -> tuple[list[np.ndarray], list[str], list[np.ndarray], list[str]] | None:
    """UEA BasicMotions from the ``aeon`` package's data folder (read without importing aeon),
    as ``(X_train, y_train, X_test, y_test)`` with series of shape (100, 6); ``None`` if absent."""
    spec = importlib.util.find_spec("aeon")
    if spec is None or not spec.submodule_search_locations:
        return None
    base = Path(next(iter(spec.submodule_search_locations))) / "datasets" / "data" / "BasicMotions"
    if not (base / "BasicMotions_TRAIN.ts").exists():
        return None
    return (*_read_ts(base / "BasicMotions_TRAIN.ts"), *_read_ts(base / "BasicMotions_TEST.ts"))


def main(cfg: EvalIntentionConfig) -> int:
    """Run the evaluation, print the tables and the JSON line; returns 0."""
    t0 = time.perf_counter()
    demos, source = _demos(cfg)
    sp = splits(demos, cfg.seed)
    width = sum(len(c) for c in blocks_for(cfg.modalities).values())
    mods = tuple(cfg.modalities) if demos[0].x.shape[1] == width else ("joints",)
    print(
        f"# Intention evaluation on {len(demos)} trajectories ({source}); "
        f"candidate features: {' + '.join(mods)}"
        + (
            " or joints only, chosen per training split by CV log loss"
            if cfg.select and mods != ("joints",)
            else ""
        )
    )
    results: dict[str, list[dict]] = {}
    for exp in EXPERIMENTS:
        results[exp] = [
            _run(
                [demos[i] for i in tr],
                [demos[i] for i in te],
                cfg.seed,
                cfg.baselines,
                mods,
                cfg.select,
            )
            for tr, te in sp[exp]
        ]
    chosen = {e: sorted({"+".join(r["features"]) for r in results[e]}) for e in EXPERIMENTS}
    print("features chosen: " + ", ".join(f"{e}: {'/'.join(v)}" for e, v in chosen.items()))
    out: dict[str, list[Outcome]] = {
        e: [o for r in results[e] for o in r["outcomes"]] for e in EXPERIMENTS
    }
    success = {e: float(np.mean([o.correct for o in out[e]])) for e in EXPERIMENTS}

    print("\n## Table 7.2: success rate of correct classification (teacher-user)")
    print("teacher \\ user      skilled           unskilled")
    print(f"skilled            {_pct(success['B'])} (B)     {_pct(success['A'])} (A)")
    print(
        f"unskilled          {_pct(success['D'])} (D)     {_pct(success['C'])} (C) / {_pct(success['E'])} (E)"
    )

    print("\n## Fig. 7.11: time until correct classification, % of the trajectory")
    print("cell              n    min    q1   median   q3    max")
    ttc_all = {}
    for e in EXPERIMENTS:
        v = [o.time_to_correct for o in out[e] if o.correct]
        ttc_all[e] = v
        print(f"{e} {SKILL_CELL[e]:<15} {len(v):3d}  {_quart(v)}")

    tasks = sorted({d.task for d in demos})
    print("\n## Table 7.3: success rate per task and experiment")
    print(f"{'task':<20}" + "".join(f"{e:>9}" for e in EXPERIMENTS))
    for t in tasks:
        cells = []
        for e in EXPERIMENTS:
            v = [o.correct for o in out[e] if o.task == t]
            cells.append(_pct(float(np.mean(v))) if v else "     -")
        print(f"{t:<20}" + "".join(f"{c:>9}" for c in cells))
    print("\n## Table 7.4: success rate per task, all experiments")
    for t in tasks:
        v = [o.correct for e in EXPERIMENTS for o in out[e] if o.task == t]
        print(f"{t:<20} {_pct(float(np.mean(v)))}")

    pooled = [o for e in EXPERIMENTS for o in out[e]]
    acc_at = [float(np.mean([o.acc_at[k] for o in pooled])) for k in range(len(PREFIXES))]
    acc_c = float(np.mean([o.commit_correct for o in pooled]))
    earl = float(np.mean([o.earliness for o in pooled]))
    hm = hm_of(acc_c, earl)
    brier = float(np.mean([o.brier for o in pooled]))
    base: dict[str, dict[str, float | list[float]]] = {}
    if cfg.baselines:
        for name in ("dtw", "euclid"):
            runs = [r["base"][name] for e in EXPERIMENTS for r in results[e]]
            n = sum(r["n"] for r in runs)
            b_acc_at = [
                sum(r["acc_at"][k] * r["n"] for r in runs) / n for k in range(len(PREFIXES))
            ]
            b_acc = sum(r["acc"] * r["n"] for r in runs) / n
            b_earl = sum(r["earl"] * r["n"] for r in runs) / n
            base[name] = {
                "acc_at": b_acc_at,
                "acc": b_acc,
                "earl": b_earl,
                "hm": hm_of(b_acc, b_earl),
            }
    print("\n## Accuracy at a share of the trajectory (all test sets of A-E pooled)")
    print(f"{'method':<22}" + "".join(f"{int(100 * p):>8}%" for p in PREFIXES))
    print(f"{'multi-SDM':<22}" + "".join(f"{_pct(a):>9}" for a in acc_at))
    for name, label in (("dtw", "1-NN DTW (open end)"), ("euclid", "1-NN Euclid resampled")):
        if name in base:
            print(f"{label:<22}" + "".join(f"{_pct(a):>9}" for a in base[name]["acc_at"]))  # type: ignore[union-attr]
    print("\n## Early classification: commit rule accuracy, earliness, harmonic mean")
    print(f"{'method':<22} accuracy  earliness    HM")
    for e in EXPERIMENTS:
        a = float(np.mean([o.commit_correct for o in out[e]]))
        r = float(np.mean([o.earliness for o in out[e]]))
        print(f"{'multi-SDM decided, ' + e:<22} {_pct(a)}  {_pct(r)}   {hm_of(a, r):.3f}")
    print(f"{'multi-SDM decided':<22} {_pct(acc_c)}  {_pct(earl)}   {hm:.3f}")
    for name, label in (("dtw", "1-NN DTW + threshold"), ("euclid", "1-NN Euclid + thresh.")):
        if name in base:
            b = base[name]
            print(f"{label:<22} {_pct(b['acc'])}  {_pct(b['earl'])}   {b['hm']:.3f}")  # type: ignore[arg-type]
    print(
        f"\nBrier score (mean over samples, pooled): {brier:.4f}; "
        f"cross-validated on training (A): {results['A'][0]['clf'].calibration_.cv_brier:.4f}"
    )

    print(
        "\n## Table 7.5: white noise on the trigger (std = n% of each feature's std), experiment A"
    )
    print("noise   time to correct   error rate")
    for level, ttc, err in _noise_table(demos, sp["A"][0], cfg, results["A"][0]["features"]):
        print(f"{level:4d}%      {_pct(ttc) if ttc == ttc else '    -':>9}      {_pct(err)}")

    unknown_rate, false_unknown = _unknown_table(
        demos, sp["D"][0], results["D"][0]["features"], cfg
    )

    if cfg.plots is not None:
        _plots(cfg.plots, results, ttc_all)

    acc10_bm = acc10_bm_dtw = None
    if cfg.basic_motions:
        bm = load_basic_motions()
        if bm is None:
            print("\nBasicMotions: aeon is not installed; skipped")
        else:
            Xtr, ytr, Xte, yte = bm
            clf = MultiSDMClassifier(seed=cfg.seed).fit(Xtr, ytr)
            dtw = NearestDTW().fit(Xtr, ytr)
            print("\n## UEA BasicMotions (aeon's copy): accuracy at a share of the series")
            print(f"{'method':<22}" + "".join(f"{int(100 * p):>8}%" for p in PREFIXES))
            ours = [
                float(
                    np.mean(
                        clf.predict([x[: max(2, int(p * len(x)))] for x in Xte]) == np.array(yte)
                    )
                )
                for p in PREFIXES
            ]
            theirs = [
                float(
                    np.mean([dtw.predict_prefix(x, p) == t for x, t in zip(Xte, yte, strict=True)])
                )
                for p in PREFIXES
            ]
            print(f"{'multi-SDM':<22}" + "".join(f"{_pct(a):>9}" for a in ours))
            print(f"{'1-NN DTW (open end)':<22}" + "".join(f"{_pct(a):>9}" for a in theirs))
            acc10_bm, acc10_bm_dtw = ours[0], theirs[0]

    summary = {
        **{e: round(success[e], 4) for e in EXPERIMENTS},
        "median_time_to_correct": round(
            float(np.median([v for e in EXPERIMENTS for v in ttc_all[e]])), 4
        ),
        "hm": round(hm, 4),
        "hm_dtw": round(float(base["dtw"]["hm"]), 4) if "dtw" in base else None,  # type: ignore[arg-type]
        "hm_euclid": round(float(base["euclid"]["hm"]), 4) if "euclid" in base else None,  # type: ignore[arg-type]
        "acc_10": round(acc_at[0], 4),
        "acc_30": round(acc_at[2], 4),
        "acc_10_dtw": round(float(base["dtw"]["acc_at"][0]), 4) if "dtw" in base else None,  # type: ignore[index]
        "acc_30_dtw": round(float(base["dtw"]["acc_at"][2]), 4) if "dtw" in base else None,  # type: ignore[index]
        "brier": round(brier, 4),
        "decided_acc": round(acc_c, 4),
        **{
            f"decided_{e}": round(float(np.mean([o.commit_correct for o in out[e]])), 4)
            for e in EXPERIMENTS
        },
        "earliness": round(earl, 4),
        "unknown_detected": round(unknown_rate, 4),
        "unknown_false_alarm": round(false_unknown, 4),
        "basic_motions_acc_10": acc10_bm,
        "basic_motions_acc_10_dtw": acc10_bm_dtw,
        "data": source,
        "features": {e: "/".join(v) for e, v in chosen.items()},
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary))
    return 0
