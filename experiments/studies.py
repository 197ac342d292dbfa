"""The further studies of ``telesdm eval intention``: noise, unknown tasks, learning, figures.

Each function fits its own classifiers on the given split (no hyperparameter sees test data),
prints its table and returns its figures for the JSON line: Table 7.5 (:func:`noise_table`),
a task left out (:func:`unknown_table`), learning confirmed trajectories (:func:`learning_table`,
Sect. 7.6) and the figures 7.8 and 7.11 (:func:`plots`). The public human-motion sets are
benchmarks now (:mod:`telesdm.experiments.suite`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from telesdm.experiments.baselines import harmonic_mean as hm_of
from telesdm.experiments.scoring import (
    EXPERIMENTS,
    SKILL_CELL,
    Outcome,
    score_trace,
)
from telesdm.intent.arm import Demo, arm_classifier, blocks_for

__all__ = [
    "learning_table",
    "noise_table",
    "pct",
    "plots",
    "unknown_table",
]

Split = tuple[list[int], list[int]]


def pct(v: float) -> str:
    """``v`` as a percentage, 6 characters wide."""
    return f"{100 * v:6.1f}%"


def _columns(features: Sequence[str]) -> list[int]:
    return list(range(sum(len(c) for c in blocks_for(features).values())))


def noise_table(
    demos: list[Demo], split: Split, features: Sequence[str], seed: int, runs: int
) -> list[tuple[int, float, float]]:
    """Table 7.5: Gaussian noise of 0..100 % of each feature's standard deviation on every
    sample of one trigger (a bottom-object test run), ``runs`` trials per level.

    Returns:
        ``(level in %, mean time to correct of the correct trials, error rate)`` per level.
    """
    cols = _columns(features)
    train = [demos[i] for i in split[0]]
    test = [demos[i] for i in split[1]]
    clf = arm_classifier(features, seed).fit([d.x[:, cols] for d in train], [d.task for d in train])
    task = "bottom_object" if any(d.task == "bottom_object" for d in test) else test[0].task
    trig = next(d for d in test if d.task == task).x[:, cols]
    std = np.concatenate([d.x[:, cols] for d in train]).std(axis=0)
    rng = np.random.default_rng(seed)
    rows = []
    for level in range(0, 101, 10):
        ttc, errors = [], 0
        for _ in range(runs):
            noisy = trig + rng.normal(size=trig.shape) * std * level / 100.0
            o = score_trace(clf.trace(noisy), list(clf.classes_), task)
            if o.correct:
                ttc.append(o.time_to_correct)
            else:
                errors += 1
        rows.append((level, float(np.mean(ttc)) if ttc else float("nan"), errors / runs))
    print("\n## Table 7.5: white noise on the trigger (std = n% of each feature's std)")
    print("noise   time to correct   error rate")
    for level, t, err in rows:
        print(f"{level:4d}%      {pct(t) if t == t else '    -':>9}      {pct(err)}")
    return rows


def unknown_table(
    demos: list[Demo], split: Split, features: Sequence[str], seed: int
) -> tuple[float, float]:
    """Sect. 7.6: leave one task out of the training set; how often is a trajectory of the
    left-out task flagged ``unknown`` at its end, and how often one of a learnt task.

    Returns:
        ``(share of left-out trajectories flagged, share of learnt-task trajectories flagged)``.
    """
    cols = _columns(features)
    tasks = sorted({demos[i].task for i in split[0]})
    print("\n## Unknown tasks (Sect. 7.6, Eq. 7.2): one task left out of experiment D's training")
    print(f"{'left-out task':<20} unknown (left out)   unknown (learnt tasks)")
    hits: list[bool] = []
    alarms: list[bool] = []
    test = [demos[i] for i in split[1]]
    for t in tasks:
        train = [demos[i] for i in split[0] if demos[i].task != t]
        clf = arm_classifier(features, seed).fit(
            [d.x[:, cols] for d in train],
            [d.task for d in train],
            groups=[d.operator for d in train],
        )
        flags = clf.is_unknown([d.x[:, cols] for d in test])
        new = [bool(f) for f, d in zip(flags, test, strict=True) if d.task == t]
        old = [bool(f) for f, d in zip(flags, test, strict=True) if d.task != t]
        hits += new
        alarms += old
        print(f"{t:<20} {pct(float(np.mean(new))):>12}        {pct(float(np.mean(old))):>12}")
    print(f"{'all':<20} {pct(float(np.mean(hits))):>12}        {pct(float(np.mean(alarms))):>12}")
    return float(np.mean(hits)), float(np.mean(alarms))


def learning_table(
    demos: list[Demo], split: Split, features: Sequence[str], seed: int, name: str = ""
) -> dict[str, float]:
    """Sect. 7.6, learning confirmed trajectories: the test users' runs arrive one after the
    other (a seeded random order); one memory learns each run into its task's SDM once it has
    ended (what the service does when the operator confirms the task), a copy does not.

    Returns:
        ``decided_static``, ``decided_learning``, ``hm_static``, ``hm_learning`` over the
        second half of the stream (the runs that come after the first half was learnt).
        ``name`` labels the printed table.
    """
    cols = _columns(features)
    train = [demos[i] for i in split[0]]
    static = arm_classifier(features, seed).fit(
        [d.x[:, cols] for d in train], [d.task for d in train], groups=[d.operator for d in train]
    )
    learner = copy.deepcopy(static)
    stream = [demos[i] for i in np.random.default_rng(seed).permutation(split[1])]
    classes = list(static.classes_)
    outcomes: dict[str, list[Outcome]] = {"static": [], "learning": []}
    for d in stream:
        x = d.x[:, cols]
        outcomes["static"].append(score_trace(static.trace(x), classes, d.task))
        outcomes["learning"].append(score_trace(learner.trace(x), classes, d.task))
        learner.learn(x, d.task)
    half = len(stream) // 2
    print(
        f"\n## Learning confirmed trajectories (Sect. 7.6): experiment {name}'s test runs in turn"
    )
    print(f"{'memory':<10} {'runs':<8} success  decided  earliness    HM   time to correct")
    out: dict[str, float] = {}
    for memory, outs in outcomes.items():
        for part, sel in (("1st half", outs[:half]), ("2nd half", outs[half:])):
            acc = float(np.mean([o.commit_correct for o in sel]))
            earl = float(np.mean([o.earliness for o in sel]))
            ok = float(np.mean([o.correct for o in sel]))
            ttc = float(np.median([o.time_to_correct for o in sel if o.correct]))
            print(
                f"{memory:<10} {part:<8} {pct(ok)}  {pct(acc)}  {pct(earl)}   "
                f"{hm_of(acc, earl):.3f}   {pct(ttc)}"
            )
            if part == "2nd half":
                out[f"decided_{memory}"] = acc
                out[f"hm_{memory}"] = hm_of(acc, earl)
    return out


def plots(folder: Path, results: dict[str, list[dict]], ttc: dict[str, list[float]]) -> None:
    """Fig. 7.8 (relative error of each SDM over progress) and Fig. 7.11 (box plot)."""
    try:
        import matplotlib  # optional: telesdm[eval]

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # optional: telesdm[eval]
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
