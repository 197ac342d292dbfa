"""The evaluation's splits (Sect. 7.5.1-7.5.5), measures and baselines."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from telesdm.errors import ConfigError
from telesdm.experiments import eval_intention
from telesdm.experiments.baselines import NearestDTW, NearestEuclid, harmonic_mean
from telesdm.experiments.eval_intention import EvalIntentionConfig
from telesdm.experiments.scoring import score_trace, splits
from telesdm.experiments.synthetic import synthetic_demos
from telesdm.intent.tracker import Trace
from telesdm.protocol.dataset import DatasetError


def test_splits_follow_the_thesis() -> None:
    demos = synthetic_demos(0)
    assert len(demos) == 200
    sp = splits(demos, seed=0)
    sizes = {e: [(len(tr), len(te)) for tr, te in sp[e]] for e in sp}
    assert sizes["A"] == [(100, 100)] and sizes["D"] == [(100, 100)]
    assert sizes["B"] == [(75, 25)]
    assert sizes["C"] == [(60, 40)]
    assert sizes["E"] == [(25, 30)] * 4
    for e in sp:
        for tr, te in sp[e]:
            assert not set(tr) & set(te)  # mutually exclusive
    for (tr, te), teacher in zip(sp["E"], "BCDE", strict=True):
        assert {demos[i].operator for i in tr} == {teacher}
        assert teacher not in {demos[i].operator for i in te}


def test_score_trace_measures() -> None:
    classes = ["a", "b"]
    # Wrong for the first 3 of 10 samples, then right; decided at sample 5.
    proba = np.array([[0.2, 0.8]] * 3 + [[0.9, 0.1]] * 7)
    trace = Trace(
        proba=proba,
        decided=np.arange(10) >= 5,
        unknown=np.zeros(10, bool),
        novelty=np.zeros(10),
        errors=np.ones((10, 2)),
    )
    o = score_trace(trace, classes, "a")
    assert o.correct and abs(o.time_to_correct - 0.4) < 1e-12
    assert o.acc_at == (False, False, False, True, True)
    assert o.commit_correct and abs(o.earliness - 0.6) < 1e-12
    assert abs(harmonic_mean(1.0, 0.6) - 2 * 0.4 / 1.4) < 1e-12


def test_baselines_classify_full_trajectories() -> None:
    demos = synthetic_demos(0)
    train = [d for d in demos if d.operator == "A"][::4]
    test = [d for d in demos if d.operator == "B"][::3]
    for cls in (NearestDTW, NearestEuclid):
        b = cls().fit([d.x for d in train], [d.task for d in train])
        acc = np.mean([b.predict_prefix(d.x, 1.0) == d.task for d in test])
        assert acc >= 0.8
        assert 0.0 <= b.tau_ <= 0.95


def test_eval_with_a_data_that_is_no_data_set_is_an_error(
    monkeypatch: pytest.MonkeyPatch, not_a_data_set: Path
) -> None:
    monkeypatch.setattr(eval_intention, "splits", _no_work)
    cfg = EvalIntentionConfig(data=not_a_data_set, baselines=False, basic_motions=False)
    with pytest.raises(ConfigError, match=r"data=.*typo.*no data set there"):
        eval_intention.main(cfg)  # not the synthetic set instead


def test_eval_falls_back_to_synthetic_only_when_nothing_was_recorded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TELESDM_CACHE", str(tmp_path))
    demos, source = eval_intention._demos(EvalIntentionConfig())
    assert source.startswith("synthetic") and len(demos) == 200
    (tmp_path / "dataset").mkdir()
    (tmp_path / "dataset" / "index.json").write_text("{not json")
    with pytest.raises(DatasetError, match="invalid JSON"):  # a damaged recording is no fallback
        eval_intention._demos(EvalIntentionConfig())


def test_eval_rejects_unknown_modalities() -> None:
    with pytest.raises(ConfigError, match="modalities"):
        EvalIntentionConfig(modalities=("joints", "bogus"))


def test_eval_checks_optional_modules_before_any_work(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "dtaidistance" else real(name, *a),
    )
    monkeypatch.setattr(eval_intention, "_demos", _no_work)
    with pytest.raises(ConfigError, match=r"dtaidistance: pip install 'telesdm\[eval\]'"):
        eval_intention.main(EvalIntentionConfig(synthetic=True))
    monkeypatch.setattr(eval_intention, "_demos", lambda cfg: (_ for _ in ()).throw(_Reached))
    with pytest.raises(_Reached):  # without the baselines it does not need dtaidistance
        eval_intention.main(EvalIntentionConfig(baselines=False, basic_motions=False))


class _Reached(Exception):
    pass


def _no_work(*args: object, **kwargs: object) -> None:
    raise AssertionError("the evaluation started")
