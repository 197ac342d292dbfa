"""Ablation study of the multi-SDM classifier's decision against 1-NN DTW on the same folds.

Usage::

    python benchmarks/study_intent.py                       # every benchmark, default design
    python benchmarks/study_intent.py --sets BasicMotions --variants default,path,time
    python benchmarks/study_intent.py --novelty            # unknown-task AUROC as well

Benchmarks: the recorded arm set leave-one-operator-out, every public human-motion set of
:mod:`telesdm.experiments.public_sets`, the synthetic set leave-one-operator-out, and each
operator population recorded under ``--populations`` (train on the recorded set, test on it).
Every row is scored by :func:`telesdm.experiments.benchmarks.evaluate` (the same folds for the
classifier and the baselines). Prints a table per benchmark, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.experiments.baselines import NearestDTW
from telesdm.experiments.benchmarks import Benchmark, evaluate, summary
from telesdm.experiments.public_sets import PUBLIC_SETS, load_public_set
from telesdm.experiments.synthetic import synthetic_demos
from telesdm.intent.arm import Demo, load_demos, periodic_for
from telesdm.intent.classifier import MultiSDMClassifier

VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "theta": {"decision": "theta"},
    "nearest": {"decision": "nearest"},
    "path": {"keyframing": "path"},
    "time": {"keyframing": "time"},
    "no-direction": {"direction": 0.0},
    "anchored": {"open_begin": False},
    "slope": {"warp": "slope"},
    "hm": {"commit_precision": None},
}
"""Ablation rows: hyperparameters that differ from the default classifier."""


def _loo(demos: list[Demo]) -> list[tuple[list[Demo], list[Demo]]]:
    ops = sorted({d.operator for d in demos})
    return [
        ([d for d in demos if d.operator != o], [d for d in demos if d.operator == o]) for o in ops
    ]


def _fitter(params: dict[str, Any], periodic: tuple[int, ...]) -> Callable[[list[Demo]], Any]:
    def fit(train: list[Demo]) -> MultiSDMClassifier:
        groups = [d.operator for d in train]
        clf = MultiSDMClassifier(seed=0, periodic=periodic, **params)
        return clf.fit(
            [d.x for d in train],
            [d.task for d in train],
            groups=groups if len(set(groups)) > 1 else None,
        )

    return fit


def benchmarks(
    names: list[str], populations: Path | None
) -> dict[str, tuple[list, tuple[int, ...]]]:
    """name -> (folds, periodic columns)."""
    out: dict[str, tuple[list, tuple[int, ...]]] = {}
    joints = periodic_for(("joints",))
    arm: list[Demo] | None = None
    if "arm" in names:
        arm = load_demos(None)
        out["arm-LOOO"] = (_loo(arm), joints)
    if "synthetic" in names:
        out["synthetic-LOOO"] = (_loo(synthetic_demos(0)), ())
    for name in PUBLIC_SETS:
        if name in names:
            s = load_public_set(name)
            if s is None:
                continue
            tr = [Demo(x, y, "train", True) for x, y in zip(s.X_train, s.y_train, strict=True)]
            te = [Demo(x, y, "test", True) for x, y in zip(s.X_test, s.y_test, strict=True)]
            out[name] = ([(tr, te)], ())
    if populations is not None and "populations" in names:
        arm = arm if arm is not None else load_demos(None)
        for folder in sorted(p for p in populations.iterdir() if (p / "index.json").exists()):
            out[f"F:{folder.name}"] = ([(arm, load_demos(folder))], joints)
    return out


def _auroc(pos: list[float], neg: list[float]) -> float:
    """P(score of a positive > score of a negative), ties counting half."""
    if not pos or not neg:
        return float("nan")
    p, n = np.asarray(pos)[:, None], np.asarray(neg)[None, :]
    return float(np.mean((p > n) + 0.5 * (p == n)))


def novelty_auroc(
    folds: list, periodic: tuple[int, ...], params: dict[str, Any], max_tasks: int = 5
) -> dict[str, float]:
    """Leave one task out of training; AUROC at 10 % and 30 % of the test runs of the task
    left out (positives) against the learnt tasks' (negatives): Eq. 7.2's novelty and 1-NN DTW's
    distance to the nearest training series."""
    train, test = folds[0]
    tasks = sorted({d.task for d in train})[:max_tasks]
    scores: dict[str, dict[float, tuple[list[float], list[float]]]] = {
        m: {f: ([], []) for f in (0.1, 0.3)} for m in ("sdm", "dtw")
    }
    for t in tasks:
        tr = [d for d in train if d.task != t]
        clf = _fitter(params, periodic)(tr)
        dtw = NearestDTW().fit([d.x for d in tr], [d.task for d in tr])
        for d in test:
            for f in (0.1, 0.3):
                prefix = d.x[: max(2, round(f * len(d.x)))]
                nov = float(clf.novelty([prefix])[0])
                dist = float(np.min(dtw._distances(prefix)))
                k = 0 if d.task == t else 1
                scores["sdm"][f][k].append(nov)
                scores["dtw"][f][k].append(dist)
    return {
        f"novelty_auroc_{round(100 * f)}{'' if m == 'sdm' else '_dtw'}": _auroc(*scores[m][f])
        for m in scores
        for f in (0.1, 0.3)
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sets", default="arm,synthetic,populations," + ",".join(PUBLIC_SETS))
    ap.add_argument("--variants", default="default,theta,nearest")
    ap.add_argument(
        "--populations", type=Path, default=None, help="folder of recorded population sets"
    )
    ap.add_argument("--novelty", action="store_true", help="unknown-task AUROC (default design)")
    args = ap.parse_args()
    names = args.sets.split(",")
    result: dict[str, dict[str, float]] = {}
    keys = (
        "acc_10",
        "dtw_acc_10",
        "acc_30",
        "dtw_acc_30",
        "acc_100",
        "dtw_acc_100",
        "hm",
        "hm_dtw",
        "brier_10",
        "brier_10_dtw",
        "decided_rate",
        "wrong_decided_rate",
        "earliness",
        "fit_s",
    )
    for bname, (folds, periodic) in benchmarks(names, args.populations).items():
        print(f"\n## {bname}: {len(folds)} fold(s), {sum(len(te) for _, te in folds)} test runs")
        print(f"{'variant':<14}" + "".join(f"{k:>13}" for k in keys))
        for v in args.variants.split(","):
            t0 = time.perf_counter()
            runs, cost = evaluate(
                Benchmark(bname, folds, _fitter(VARIANTS[v], periodic)), baselines=True
            )
            s = {**summary(runs), **cost}
            dec = [r for r in runs if r.commit["sdm"][2]]
            s["median_decision"] = (
                float(np.median([r.commit["sdm"][1] for r in dec])) if dec else 1.0
            )
            result[f"{bname}/{v}"] = {k: round(float(x), 4) for k, x in s.items()}
            print(
                f"{v:<14}" + "".join(f"{s.get(k, float('nan')):>13.3f}" for k in keys),
                f"({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
        if args.novelty:
            nov = novelty_auroc(folds, periodic, {})
            result[f"{bname}/novelty"] = {k: round(x, 4) for k, x in nov.items()}
            print("novelty", {k: round(x, 3) for k, x in nov.items()}, flush=True)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
