"""Benchmark scoring: the figures of summary(), the ablation columns, the scale series and a quick
smoke of ``telesdm eval intention``'s per-benchmark JSON fields."""

from __future__ import annotations

import json

import numpy as np
import pytest

from telesdm.experiments import benchmark_runs, eval_intention, suite
from telesdm.experiments.baselines import FRACTIONS, NearestDTW, _prefix
from telesdm.experiments.benchmarks import Run, evaluate, summary
from telesdm.experiments.eval_intention import EvalIntentionConfig
from telesdm.experiments.synthetic import SCALE_OPERATORS, scale_demos, synthetic_demos

BRIEF_FIELDS = (
    "acc_10",
    "dtw_acc_10",
    "acc_100",
    "dtw_acc_100",
    "hm",
    "hm_dtw",
    "brier_10",
    "brier_10_dtw",
    "decided_rate",
    "wrong_decided_rate",
)


def _run(task: str, sdm: tuple[bool, ...], commit: tuple[bool, float, bool]) -> Run:
    r = Run(task=task, operator="X")
    r.acc["sdm"] = sdm
    r.acc["dtw"] = (False, False, False, True, True)
    r.commit["sdm"] = commit
    r.commit["dtw"] = (True, 0.1, True)
    r.brier_10 = {"sdm": 0.2, "dtw": 0.6}
    r.time_to_correct = 0.25
    return r


def test_summary_counts_decisions_and_wrong_decisions() -> None:
    runs = [
        _run("a", (True, True, True, True, True), (True, 0.2, True)),
        _run("a", (False, True, True, True, True), (False, 0.4, True)),
        _run("b", (False, False, False, False, False), (False, 1.0, False)),  # never decided
        _run("b", (True, True, True, True, True), (True, 0.2, True)),
    ]
    s = summary(runs)
    assert s["acc_10"] == 0.5 and s["acc_100"] == 0.75 and s["dtw_acc_10"] == 0.0
    assert s["decided_rate"] == 0.75
    assert s["wrong_decided_rate"] == pytest.approx(1 / 3)
    assert s["earliness"] == pytest.approx(0.45)
    acc, earl = 0.5, 0.45
    assert s["hm"] == pytest.approx(2 * acc * (1 - earl) / (acc + 1 - earl))
    assert s["brier_10"] == pytest.approx(0.2) and s["brier_10_dtw"] == pytest.approx(0.6)
    assert s["median_time_to_correct"] == 0.25


def test_scale_series_shares_first_halves_and_has_the_planned_runs() -> None:
    for n in (5, 30):
        demos = scale_demos(n, seed=0)
        per_task = sum(k for _, _, k in SCALE_OPERATORS)
        assert len(demos) == n * per_task
        assert len({d.task for d in demos}) == n
        assert all(80 <= len(d.x) <= 130 for d in demos)
    demos = [d for d in scale_demos(5, seed=0) if d.operator == "A"]
    mid = {d.task: d.x[len(d.x) // 2] for d in demos}
    # task_0..2 share a via point (the middle of the path), task_3 does not
    assert np.linalg.norm(mid["task_0"] - mid["task_1"]) < 0.2
    assert np.linalg.norm(mid["task_0"] - mid["task_3"]) > 0.3


def test_evaluate_scores_every_method_on_the_same_folds() -> None:
    demos = scale_demos(5, seed=1)
    bench = suite.scale(1, (5,))[0]
    runs, cost = evaluate(bench)
    assert len(runs) == len([d for d in demos if d.operator in "DE"])
    for r in runs:
        assert set(r.acc) == {"sdm", "theta", "nearest", "dtw", "euclid"}
        assert set(r.commit) == {"sdm", "dtw", "euclid"}
        assert 0 <= r.brier_10["sdm"] <= 2 and 0 <= r.brier_10["dtw"] <= 2
        assert r.belief.shape == (50,) and r.proba.shape == (50,)
    s = summary(runs)
    assert all(k in s for k in BRIEF_FIELDS)
    assert s["acc_100"] >= 0.8 and s["dtw_acc_100"] >= 0.8  # easy synthetic tasks
    assert cost["fit_s"] > 0


def test_leave_one_operator_out_never_tests_a_trained_operator() -> None:
    demos = scale_demos(5, seed=0)
    folds = suite.leave_one_operator_out(demos)
    assert len(folds) == len(SCALE_OPERATORS)
    for train, test in folds:
        assert {d.operator for d in test}.isdisjoint({d.operator for d in train})


def test_eval_intention_quick_json_has_every_benchmark_figure(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A small run of the real main: a thinned synthetic Table 7.1 set (one teacher in E), the
    scale series at 5 tasks and experiment F on two synthetic "kinds" of operators."""
    full = synthetic_demos(0)
    keep, seen = [], {}  # type: ignore[var-annotated]
    for d in full:
        k = (d.operator, d.task)
        seen[k] = seen.get(k, 0) + 1
        if seen[k] <= (4 if d.skilled else 2):
            keep.append(d)
    monkeypatch.setattr(eval_intention, "_demos", lambda cfg: (keep, "thinned synthetic"))
    real_splits = eval_intention.splits

    def one_teacher_in_e(demos, seed):  # type: ignore[no-untyped-def]
        sp = real_splits(demos, seed)
        return {**sp, "E": sp["E"][:1]}

    monkeypatch.setattr(eval_intention, "splits", one_teacher_in_e)
    scale = suite.scale
    monkeypatch.setattr(suite, "scale", lambda seed, sizes: scale(seed, (5,)))
    kinds = scale_demos(5, seed=2)
    monkeypatch.setattr(
        suite,
        "population_sets",
        lambda quick, modalities: {
            "one": [d for d in kinds if d.operator in "AB"],
            "two": [d for d in kinds if d.operator in "CD"],
        },
    )
    monkeypatch.setattr(benchmark_runs, "POPULATION_SETS", ("one", "two"))
    monkeypatch.setattr(benchmark_runs, "success_rate", lambda name, quick: 1.0)
    cfg = EvalIntentionConfig(
        quick=True,
        basic_motions=False,
        modalities=("joints",),
        benchmarks=("populations", "cross_population", "scale"),
    )
    assert eval_intention.main(cfg) == 0
    out = capsys.readouterr().out
    line = json.loads(out.strip().splitlines()[-1])
    assert all(line[e] is not None for e in "ABCDE") and "median_time_to_correct" in line
    names = set(line["benchmarks"])
    assert {"table_7_1", "scale:5", "population:one", "F:one->two", "F:two->one"} <= names
    assert {"F:rest->one", "F:rest->two"} <= names
    for name, figures in line["benchmarks"].items():
        assert all(k in figures for k in BRIEF_FIELDS), name
    assert set(line["experiment_F"]) == {"one->two", "two->one"}
    assert line["success_rate"] == {"one": 1.0, "two": 1.0}
    assert "## Experiment F" in out and "## Benchmarks" in out


def test_dtw_distance_curve_in_one_kernel_call_equals_one_call_per_prefix() -> None:
    """The batched open-end DTW (training series padded to one length) gives exactly the
    per-pair open-end distances, on series of unequal lengths."""
    demos = scale_demos(5, seed=3)
    train = [d for d in demos if d.operator in "ABC"]
    b = NearestDTW().fit([d.x for d in train], [d.task for d in train])
    assert len({len(s) for s in b.X_}) > 3  # unequal lengths
    for d in [d for d in demos if d.operator == "D"]:
        batched = np.array(b.distance_curve(d.x, skip=2))
        single = np.array([b._distances(_prefix(d.x, f), skip=2) for f in FRACTIONS])
        assert np.array_equal(np.isinf(batched), np.isinf(single))
        finite = np.isfinite(single)
        np.testing.assert_allclose(batched[finite], single[finite], rtol=1e-12)
        assert np.isinf(batched[:, 2]).all()


def test_leaving_one_kind_out_trains_on_every_other_kind_and_tests_on_it_alone() -> None:
    """Each fold of ``F:rest-><kind>`` tests every run of that kind, trains on every run of the
    others, and no operator is on both sides."""
    demos = scale_demos(5, seed=2)
    sets = {
        k: [d for d in demos if d.operator in ops]
        for k, ops in {"a": "A", "b": "BC", "c": "D"}.items()
    }
    benches = suite.leave_one_kind_out(sets, fit=lambda train: None)  # type: ignore[arg-type,return-value]
    assert [b.name for b in benches] == ["F:rest->a", "F:rest->b", "F:rest->c"]
    for bench, (kind, own) in zip(benches, sets.items(), strict=True):
        [(train, test)] = bench.folds
        assert test == own
        assert len(train) == sum(len(ds) for k, ds in sets.items() if k != kind)
        assert not {d.operator for d in train} & {d.operator for d in test}
