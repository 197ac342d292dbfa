"""The reach margin of the commit rule: an early re-target between two close tasks is not
offered as the first, operators the memory never saw are decided, the margin is fitted on
held-out runs, and a memory with nothing to cross-validate still has it."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from telesdm.experiments.synthetic import HOME, make_tasks, task_goals
from telesdm.intent.calibration import Calibration, KeyframeRecord
from telesdm.intent.calibration_fit import MARGIN_FLOOR, MARGIN_GRID, fit_calibration, uncalibrated
from telesdm.intent.classifier import MultiSDMClassifier


@pytest.fixture(scope="module")
def fitted() -> MultiSDMClassifier:
    X, y = make_tasks(8, seed=0)
    return MultiSDMClassifier(seed=0).fit(X, y)


def _double_step(a: int, b: int, switch: float, n: int = 200) -> np.ndarray:
    """A reach for task ``a``'s goal with a second movement, from ``a``'s goal to ``b``'s,
    added on top of it at ``switch`` of its duration (a re-target in flight, Flash & Henis
    1991); minimum-jerk profiles, (n_steps, 6)."""
    goals, home = task_goals(5, 6), np.resize(HOME, 6).astype(float)
    t = np.linspace(0.0, 1.0 + switch, round(n * (1.0 + switch)))

    def mj(s: np.ndarray) -> np.ndarray:
        s = np.clip(s, 0.0, 1.0)
        return 10 * s**3 - 15 * s**4 + 6 * s**5

    return home + np.outer(mj(t), goals[a] - home) + np.outer(mj(t - switch), goals[b] - goals[a])


def _first_commit(clf: MultiSDMClassifier, x: np.ndarray) -> tuple[str | None, str]:
    """The label of the first decided estimate (``None``: never decided) and the last label."""
    tracker, first = clf.tracker(), None
    for row in x:
        est = tracker.update(row)
        if est.decided and first is None:
            first = est.label
    return first, est.label


@pytest.mark.parametrize(("a", "b"), [(1, 2), (2, 1)])  # the close pair: same reach, other wrist
@pytest.mark.parametrize("switch", [0.2, 0.3])
def test_an_early_retarget_is_not_offered_as_the_first_task(fitted, a: int, b: int, switch) -> None:
    """Heading for one task and turning early to a close one: the margin keeps the first task
    from being offered (without it, the same calibration offers it)."""
    cal = fitted.calibration_
    assert MARGIN_GRID[0] <= cal.commit_margin <= MARGIN_GRID[-1]
    x = _double_step(a, b, switch)
    first, last = _first_commit(fitted, x)
    assert last == f"task_{b}"
    assert first != f"task_{a}"
    loose = copy.copy(fitted)
    loose.calibration_ = replace(cal, commit_margin=math.inf, commit_margins=())
    assert _first_commit(loose, x)[0] == f"task_{a}"


def test_operators_the_memory_never_saw_are_decided_and_right(fitted) -> None:
    """Less skilled demonstrations of another seed: every run decided, every decision right,
    and never before the label's relative progress is twice every other task's."""
    Xt, yt = make_tasks(4, seed=1, skill=1.3)
    cal = fitted.calibration_
    for x, task in zip(Xt, yt, strict=True):
        tracker, first = fitted.tracker(), None
        for row in x:
            est = tracker.update(row)
            if est.decided and first is None:
                first = est
        assert first is not None and first.label == task
        k = list(fitted.classes_).index(first.label)
        assert first.remaining[k] <= cal.commit_margin * np.delete(first.remaining, k).min()


def _records(n_kf: int = 40, end: float = 0.32) -> list[KeyframeRecord]:
    """Twenty direct runs (their task explains the motion and its end comes nearer linearly)
    and three that head for task 0 -- its end to ``end`` of the start while task 1's stays as
    far -- and then turn to task 1, their label (few enough that the fitted probability of
    task 0 on their way, 0.94, passes the least threshold)."""
    records, z = [], np.zeros((n_kf, 2))
    ramp = np.linspace(1.0, 0.0, n_kf)
    for label in (0, 1) * 10:
        e = np.ones((n_kf, 2))
        e[:, label] = 1e-3
        rem = np.ones((n_kf, 2))
        rem[:, label] = ramp
        records.append(KeyframeRecord(e, e, e, np.ones(n_kf), label, z, z, rem))
    half = n_kf // 2
    for _ in range(3):
        e = np.ones((n_kf, 2))
        e[:half, 0] = e[half:, 1] = 1e-3
        rem = np.ones((n_kf, 2))
        rem[:half, 0] = np.linspace(1.0, end, half)
        rem[half:, 1] = np.linspace(1.0, 0.0, n_kf - half)
        records.append(KeyframeRecord(e, e, e, np.ones(n_kf), 1, z, z, rem))
    return records


def test_the_margin_is_the_largest_the_held_out_commits_stay_right_with() -> None:
    """The turning runs would be offered task 0 once two keyframes in a row are within the
    margin: with task 0's end at 1 - 0.68 j / 19 of the start and task 1's at 1, keyframes 17
    and 18 (0.392, 0.356) pass 0.4, only 18 and 19 (0.356, 0.32) pass 0.35 but 19 is the last
    before the turn -- so 0.35 is the largest right margin; the threshold then starts at 0.8."""
    cal = fit_calibration(_records(), commit_precision=0.99, commit_keyframes=2, min_keyframes=0)
    assert cal.commit_margin == pytest.approx(0.35)
    assert MARGIN_FLOOR <= cal.commit_threshold < 0.99
    assert cal.commit_margins == (0.35, 0.5)  # the turning runs head for task 0, never for 1
    assert cal.cv_commit_precision >= 0.99
    harmonic = fit_calibration(
        _records(), commit_precision=None, commit_keyframes=2, min_keyframes=0
    )
    assert math.isinf(harmonic.commit_margin)  # the margin is a precision rule


def test_reached_is_the_reach_gate_and_the_margin() -> None:
    """``reached`` needs the top task's share within ``commit_reach`` and within
    ``commit_margin`` of every other task's least share; one task has no other to beat."""
    rem = np.array([[0.4, 1.0, 0.9], [0.4, 0.7, 1.0], [0.2, 0.3, 1.0]])
    top = np.zeros(3, dtype=int)
    cal = Calibration(commit_margin=0.5)
    assert cal.reached(rem, top).tolist() == [True, False, False]
    assert replace(cal, commit_reach=0.3).reached(rem, top).tolist() == [False, False, False]
    assert Calibration().reached(rem, top).all()  # an archive from before the margin
    assert cal.reached(np.array([[0.9]]), np.array([0])).all()


def test_nothing_to_cross_validate_keeps_the_margin() -> None:
    """One demonstration per task: no held-out run, so the uncalibrated rule -- the largest
    margin, the threshold at 0.8 -- and it loads back from the archive's meta as it was."""
    X, y = make_tasks(1, seed=0)
    clf = MultiSDMClassifier(seed=0).fit(X, y)
    meta = clf.calibration_.to_meta()  # NaN compares unequal, its string does not
    assert meta == uncalibrated().to_meta()
    assert clf.calibration_.commit_margin == MARGIN_GRID[-1]
    assert clf.calibration_.commit_threshold == MARGIN_FLOOR
    assert Calibration.from_meta(meta).to_meta() == meta
    old = {k: v for k, v in meta.items() if k != "commit_margin"}
    assert math.isinf(Calibration.from_meta(old).commit_margin)
