"""The thesis' intention experiments A-E (Sect. 7.5.1-7.5.5) and what each test run yields.

On the data set of Table 7.1 (operator ``A`` skilled, ``B``..``E`` unskilled), :func:`splits`
gives each experiment's train/test runs: A (S-U), B (S-S, 75/25 of A's runs), C (U-U, 3 runs per
task of each unskilled operator against the other 2), D (U-S) and E (one unskilled teacher at a
time); :func:`score_trace` turns one test trajectory's trace into the measures of Sect. 7.5.6.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from telesdm.intent.arm import Demo
from telesdm.intent.tracker import Trace

__all__ = ["EXPERIMENTS", "PREFIXES", "Outcome", "score_trace", "splits"]

EXPERIMENTS = ("A", "B", "C", "D", "E")
PREFIXES = (0.1, 0.2, 0.3, 0.5, 1.0)
SKILL_CELL = {"A": "S-U", "B": "S-S", "C": "U-U", "D": "U-S", "E": "U-U (exclusive)"}


@dataclass(frozen=True)
class Outcome:
    """Measures of one test trajectory.

    Attributes:
        task: True task.
        correct: The winner after the last sample is the true task.
        time_to_correct: Share of the trajectory after which the winner stays right (1 if never).
        acc_at: Correct at each share of :data:`PREFIXES`.
        commit_correct: The label at the first ``decided`` is right (at the end if never decided).
        earliness: Share of the trajectory at the first ``decided`` (1 if never).
        brier: Mean Brier score over the samples.
        unknown_end: ``unknown`` after the last sample.
    """

    task: str
    correct: bool
    time_to_correct: float
    acc_at: tuple[bool, ...]
    commit_correct: bool
    earliness: float
    brier: float
    unknown_end: bool


def splits(demos: Sequence[Demo], seed: int = 0) -> dict[str, list[tuple[list[int], list[int]]]]:
    """Train/test index lists per experiment (E has one pair per unskilled teacher)."""
    rng = np.random.default_rng(seed)
    idx = {(d.operator, d.task): [] for d in demos}  # type: dict[tuple[str, str], list[int]]
    for i, d in enumerate(demos):
        idx[(d.operator, d.task)].append(i)
    tasks = sorted({d.task for d in demos})
    skilled = sorted({d.operator for d in demos if d.skilled})
    unskilled = sorted({d.operator for d in demos if not d.skilled})
    all_s = [i for i, d in enumerate(demos) if d.skilled]
    all_u = [i for i, d in enumerate(demos) if not d.skilled]
    out: dict[str, list[tuple[list[int], list[int]]]] = {
        "A": [(all_s, all_u)],
        "D": [(all_u, all_s)],
    }
    tr, te = [], []
    for op in skilled:
        for t in tasks:
            runs = list(rng.permutation(idx.get((op, t), [])))
            k = round(0.75 * len(runs))
            tr += runs[:k]
            te += runs[k:]
    out["B"] = [(sorted(map(int, tr)), sorted(map(int, te)))]
    tr, te = [], []
    for op in unskilled:
        for t in tasks:
            runs = list(rng.permutation(idx.get((op, t), [])))
            k = round(0.6 * len(runs))
            tr += runs[:k]
            te += runs[k:]
    out["C"] = [(sorted(map(int, tr)), sorted(map(int, te)))]
    out["E"] = []
    for teacher in unskilled:
        train = [i for t in tasks for i in idx.get((teacher, t), [])]
        test = []
        for op in unskilled:
            if op == teacher:
                continue
            for t in tasks:
                test += list(rng.permutation(idx.get((op, t), [])))[:2]
        out["E"].append((sorted(train), sorted(map(int, test))))
    return out


def score_trace(trace: Trace, classes: Sequence[str], task: str) -> Outcome:
    """The measures of Sect. 7.5.6 for one traced test trajectory.

    Correct classification (the winner at the end is the true task), the time until correct
    classification (the share of the trajectory after which the winner stays the true task),
    accuracy at the shares of :data:`PREFIXES`, and the first commit of the ``decided`` rule.
    """
    n = len(trace.labels)
    truth = list(classes).index(task) if task in classes else -1
    right = trace.labels == truth
    wrong_at = np.flatnonzero(~right)
    if right[-1]:
        first_ok = 0 if len(wrong_at) == 0 else int(wrong_at[-1]) + 1
        ttc = (first_ok + 1) / n  # share of the trajectory seen when it is right for good
    else:
        ttc = 1.0
    acc = tuple(bool(right[max(0, round(f * n) - 1)]) for f in PREFIXES)
    dec = np.flatnonzero(trace.decided)
    j = int(dec[0]) if len(dec) else n - 1
    onehot = np.zeros(trace.proba.shape[1])
    if truth >= 0:
        onehot[truth] = 1.0
    brier = float(np.mean(np.sum((trace.proba - onehot) ** 2, axis=1)))
    return Outcome(
        task=task,
        correct=bool(right[-1]),
        time_to_correct=ttc,
        acc_at=acc,
        commit_correct=bool(right[j]),
        earliness=(j + 1) / n if len(dec) else 1.0,
        brier=brier,
        unknown_end=bool(trace.unknown[-1]),
    )
