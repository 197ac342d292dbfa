"""``telesdm eval intention``: Experiments A-E of thesis Ch. 7 with baselines in the same run.

Usage::

    telesdm eval intention                      # the recorded data set (telesdm record)
    telesdm eval intention --synthetic          # the synthetic stand-in (no recordings needed)
    telesdm eval intention --quick --plots out/    # < 5 min: small recorded sets, no studies
    telesdm eval intention --benchmarks populations scale --noise-runs 3

Prints Tables 7.2-7.5, Fig. 7.11, then the benchmarks, each beside its baselines, and a JSON line.
"""

from __future__ import annotations

import importlib.util
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from telesdm.errors import ConfigError
from telesdm.experiments.baselines import NearestDTW, NearestEuclid
from telesdm.experiments.baselines import harmonic_mean as hm_of
from telesdm.experiments.benchmark_runs import run_benchmarks
from telesdm.experiments.benchmarks import Run, as_trace, score_baseline, score_run, track
from telesdm.experiments.benchmarks import summary as bench_summary
from telesdm.experiments.novelty import unknown_benchmarks
from telesdm.experiments.scoring import (
    EXPERIMENTS,
    PREFIXES,
    SKILL_CELL,
    Outcome,
    score_trace,
    splits,
)
from telesdm.experiments.studies import (
    learning_table,
    noise_table,
    pct,
    plots,
    unknown_table,
)
from telesdm.experiments.suite import GROUPS, arm_fit
from telesdm.experiments.synthetic import synthetic_demos
from telesdm.intent.arm import (
    LAYOUT,
    Demo,
    arm_classifier,
    blocks_for,
    load_demos,
)
from telesdm.intent.learning import check_data_dir
from telesdm.protocol.dataset import DatasetError, default_dataset_dir

__all__ = ["EvalIntentionConfig", "main"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class EvalIntentionConfig:
    """Settings of ``telesdm eval intention``."""

    data: Path | None = field(
        default=None,
        metadata={
            "help": "data set directory (default: the telesdm record cache, or the synthetic set"
            " if nothing was recorded; a --data that is no data set is an error)"
        },
    )
    synthetic: bool = field(default=False, metadata={"help": "use the synthetic data set"})
    seed: int = field(default=0, metadata={"help": "seed of the random splits and the noise"})
    noise_runs: int = field(default=10, metadata={"help": "noisy trials per level (Table 7.5)"})
    baselines: bool = field(default=True, metadata={"help": "run 1-NN DTW and 1-NN Euclidean"})
    basic_motions: bool = field(
        default=True,
        metadata={
            "help": "evaluate the public human-motion sets (BasicMotions, GunPoint,"
            " PickupGestureWiimoteZ) too"
        },
    )
    benchmarks: tuple[str, ...] = field(
        default=GROUPS,
        metadata={
            "help": "benchmark groups beyond Table 7.1 (recorded in the cache on first use;"
            " many_tasks takes ~15 min to record; unknown: the novelty AUROC of a task left"
            " out, on the arm and the public sets): " + ", ".join(GROUPS)
        },
    )
    quick: bool = field(
        default=False,
        metadata={
            "help": "under 5 minutes: Table 7.1 thinned (5 / 2 runs per task), small recorded"
            " sets, no noise/unknown/learning studies, no feature selection, public test sets"
            " thinned, no many_tasks, scale 5 only"
        },
    )
    modalities: tuple[str, ...] = field(
        default=("joints", "tool_pose"),
        metadata={"help": "feature blocks: joints, tool_pose, stylus, force (recorded data only)"},
    )
    read: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "the recorded benchmarks' memories read only these state fields (q,"
            " tool_pos, tool_quat, ...; the live service reads tool_pos) and store the rest"
            " (default: every modality read)",
        },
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

    def __post_init__(self) -> None:
        known = ("joints", "tool_pose", "stylus", "force")
        if not self.modalities or not set(self.modalities) <= set(known):
            raise ConfigError("modalities", self.modalities, f"a non-empty subset of {known}")
        fields = {f for m in self.modalities for f, _ in LAYOUT[m]}
        if not set(self.read) <= fields:
            raise ConfigError("read", self.read, f"a subset of the fields {sorted(fields)}")
        if not set(self.benchmarks) <= set(GROUPS):
            raise ConfigError("benchmarks", self.benchmarks, f"a subset of {GROUPS}")


def _demos(cfg: EvalIntentionConfig) -> tuple[list[Demo], str]:
    """The demonstrations to evaluate on: ``--synthetic``; ``--data`` (an error if it is no
    data set); else the recorded set in the cache, or -- only when nothing was recorded there --
    the synthetic one (with a warning)."""

    if cfg.synthetic:
        return synthetic_demos(cfg.seed), "synthetic"
    if cfg.data is not None:
        try:
            return load_demos(check_data_dir(cfg.data), cfg.modalities), str(cfg.data)
        except DatasetError as exc:
            why = exc.reason if exc.path == Path(cfg.data) else str(exc)
            raise ConfigError("data", str(cfg.data), f"no data set there ({why})") from exc
    cache = default_dataset_dir()
    if not (cache / "index.json").exists():  # nothing recorded yet: say so and fall back
        log.warning("no recorded data set in %s (telesdm record); using the synthetic one", cache)
        return synthetic_demos(cfg.seed), "synthetic (no recordings found)"
    return load_demos(cache, cfg.modalities), f"recorded data set {cache}"


def thinned(demos: list[Demo]) -> list[Demo]:
    """The ``--quick`` share of a Table 7.1 set: the first 5 runs per task of each skilled
    operator and 2 of each unskilled one (the splits keep their shape)."""
    seen: dict[tuple[str, str], int] = {}
    out = []
    for d in demos:
        k = (d.operator, d.task)
        seen[k] = seen.get(k, 0) + 1
        if seen[k] <= (5 if d.skilled else 2):
            out.append(d)
    return out


def check_extras(cfg: EvalIntentionConfig) -> None:
    """Fail at once, before any work, on an optional module the run will need.

    Raises:
        ConfigError: ``dtaidistance`` is missing for the baselines or BasicMotions, or
            ``matplotlib`` for ``--plots`` (both in ``pip install 'telesdm[eval]'``).
    """
    needs = []
    if cfg.baselines or cfg.basic_motions:
        what = "baselines" if cfg.baselines else "basic_motions"
        needs.append(("dtaidistance", what, "--no-baselines --no-basic-motions"))
    if cfg.plots is not None:
        needs.append(("matplotlib", "plots", "no --plots"))
    for module, name, without in needs:
        if importlib.util.find_spec(module) is None:
            raise ConfigError(
                name,
                getattr(cfg, name),
                f"needs {module}: pip install 'telesdm[eval]' (or run with {without})",
            )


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
        clf = arm_classifier(cand, seed).fit(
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
    tracks = [track(clf, d.x) for d in test]
    outcomes = [
        score_trace(as_trace(tr), classes, d.task) for tr, d in zip(tracks, test, strict=True)
    ]
    # the benchmark figures of the same tracking (ablation, Brier at 10 %)
    runs = [score_run(clf, d, tr) for tr, d in zip(tracks, test, strict=True)]
    res: dict = {"outcomes": outcomes, "clf": clf, "base": {}, "test": test, "features": chosen}
    res["runs"] = runs
    if baselines:
        for name, cls in (("dtw", NearestDTW), ("euclid", NearestEuclid)):
            b = cls().fit([d.x for d in train], [d.task for d in train])
            score_baseline(b, name, test, runs)
            acc_at = [float(np.mean([r.acc[name][k] for r in runs])) for k in range(len(PREFIXES))]
            acc = float(np.mean([r.commit[name][0] for r in runs]))
            earl = float(np.mean([r.commit[name][1] for r in runs]))
            res["base"][name] = {"acc_at": acc_at, "acc": acc, "earl": earl, "n": len(runs)}
    return res


def _quart(v: list[float]) -> str:
    if not v:
        return "   -"
    q = np.percentile(v, [0, 25, 50, 75, 100])
    return "  ".join(f"{100 * x:5.1f}" for x in q)


def main(cfg: EvalIntentionConfig) -> int:
    """Run the evaluation, print the tables and the JSON line; returns 0."""
    t0 = time.perf_counter()
    check_extras(cfg)
    demos, source = _demos(cfg)
    if cfg.quick:
        demos = thinned(demos)
    if cfg.basic_motions and importlib.util.find_spec("aeon") is None:
        log.warning(
            "aeon is not installed (pip install 'telesdm[eval]'): the public human-motion sets"
            " will be skipped (--no-basic-motions skips them without this warning)"
        )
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
                cfg.select and not cfg.quick,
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
    print(f"skilled            {pct(success['B'])} (B)     {pct(success['A'])} (A)")
    print(
        f"unskilled          {pct(success['D'])} (D)     {pct(success['C'])} (C) / {pct(success['E'])} (E)"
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
            cells.append(pct(float(np.mean(v))) if v else "     -")
        print(f"{t:<20}" + "".join(f"{c:>9}" for c in cells))
    print("\n## Table 7.4: success rate per task, all experiments")
    for t in tasks:
        v = [o.correct for e in EXPERIMENTS for o in out[e] if o.task == t]
        print(f"{t:<20} {pct(float(np.mean(v)))}")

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
    print(f"{'multi-SDM':<22}" + "".join(f"{pct(a):>9}" for a in acc_at))
    for name, label in (("dtw", "1-NN DTW (open end)"), ("euclid", "1-NN Euclid resampled")):
        if name in base:
            print(f"{label:<22}" + "".join(f"{pct(a):>9}" for a in base[name]["acc_at"]))  # type: ignore[union-attr]
    print("\n## Early classification: commit rule accuracy, earliness, harmonic mean")
    print(f"{'method':<22} accuracy  earliness    HM")
    for e in EXPERIMENTS:
        a = float(np.mean([o.commit_correct for o in out[e]]))
        r = float(np.mean([o.earliness for o in out[e]]))
        print(f"{'multi-SDM decided, ' + e:<22} {pct(a)}  {pct(r)}   {hm_of(a, r):.3f}")
    print(f"{'multi-SDM decided':<22} {pct(acc_c)}  {pct(earl)}   {hm:.3f}")
    for name, label in (("dtw", "1-NN DTW + threshold"), ("euclid", "1-NN Euclid + thresh.")):
        if name in base:
            b = base[name]
            print(f"{label:<22} {pct(b['acc'])}  {pct(b['earl'])}   {b['hm']:.3f}")  # type: ignore[arg-type]
    print(
        f"\nBrier score (mean over samples, pooled): {brier:.4f}; "
        f"cross-validated on training (A): {results['A'][0]['clf'].calibration_.cv_brier:.4f}"
    )

    unknown_rate, false_unknown = float("nan"), float("nan")
    learning: dict[str, dict[str, float]] = {}
    if cfg.quick:
        print("\n(--quick: Table 7.5, the unknown-task and the learning studies are skipped)")
    else:
        noise_table(demos, sp["A"][0], results["A"][0]["features"], cfg.seed, cfg.noise_runs)
        unknown_rate, false_unknown = unknown_table(
            demos, sp["D"][0], results["D"][0]["features"], cfg.seed
        )
        learning = {  # one teacher (A) and four, with leave-one-operator-out calibration (D)
            e: learning_table(demos, sp[e][0], results[e][0]["features"], cfg.seed, e) for e in "AD"
        }
    if cfg.plots is not None:
        plots(cfg.plots, results, ttc_all)
    thesis_runs: list[Run] = [r for e in EXPERIMENTS for res in results[e] for r in res["runs"]]
    groups = tuple(g for g in cfg.benchmarks if g != "public" or cfg.basic_motions)
    bench = run_benchmarks(
        groups,
        seed=cfg.seed,
        quick=cfg.quick,
        modalities=tuple(cfg.modalities),
        baselines=cfg.baselines,
        plots=cfg.plots,
        first={"table_7_1": bench_summary(thesis_runs)},
        read=cfg.read or None,
    )
    bm = bench["benchmarks"].get("public:BasicMotions")
    unknown_auroc: dict[str, dict[str, float]] = {}
    if "unknown" in cfg.benchmarks:  # experiment D's split: a task left out in turn
        feats = results["D"][0]["features"]
        cols = list(range(sum(len(c) for c in blocks_for(feats).values())))
        arm = tuple(
            [Demo(d.x[:, cols], d.task, d.operator, d.skilled) for d in (demos[i] for i in idx)]
            for idx in sp["D"][0]
        )
        unknown_auroc = {
            name: {k: round(v, 4) for k, v in f.items()}
            for name, f in unknown_benchmarks(
                (arm[0], arm[1]), arm_fit(feats, cfg.seed), cfg.seed, cfg.basic_motions
            ).items()
        }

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
        "unknown_detected": None if cfg.quick else round(unknown_rate, 4),
        "unknown_false_alarm": None if cfg.quick else round(false_unknown, 4),
        **{f"learning_{e}_{k}": round(v, 4) for e in learning for k, v in learning[e].items()},
        **(
            {}
            if bm is None
            else {
                "basic_motions_acc_10": bm["acc_10"],
                "basic_motions_acc_10_dtw": bm["dtw_acc_10"],
            }
        ),
        **bench,
        "unknown_auroc": unknown_auroc,
        "data": source,
        "features": {e: "/".join(v) for e, v in chosen.items()},
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary))
    return 0
