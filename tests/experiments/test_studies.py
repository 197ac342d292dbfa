"""The evaluation's further studies: learning confirmed trajectories (Sect. 7.6)."""

from __future__ import annotations

import numpy as np

from telesdm.experiments.scoring import score_trace
from telesdm.experiments.studies import learning_table
from telesdm.experiments.synthetic import synthetic_demos
from telesdm.intent.classifier import MultiSDMClassifier


def test_a_learnt_confirmed_run_is_recognised_at_least_as_soon() -> None:
    """Learning a confirmed run into its task's memory makes that motion familiar: tracked
    again, it is right at least as early and ends at least as sure."""
    demos = synthetic_demos(0)
    teach = [d for d in demos if d.operator == "A"][::4]
    users = [d for d in demos if d.operator == "C"]
    clf = MultiSDMClassifier(seed=0).fit([d.x for d in teach], [d.task for d in teach])
    classes = list(clf.classes_)
    before = [score_trace(clf.trace(d.x), classes, d.task) for d in users]
    p_before = clf.predict_proba([d.x for d in users])
    for d in users:
        clf.learn(d.x, d.task)
    after = [score_trace(clf.trace(d.x), classes, d.task) for d in users]
    p_after = clf.predict_proba([d.x for d in users])
    truth = [classes.index(d.task) for d in users]
    assert np.mean([o.time_to_correct for o in after]) <= np.mean(
        [o.time_to_correct for o in before]
    )
    rows = np.arange(len(users))
    assert p_after[rows, truth].mean() >= p_before[rows, truth].mean()
    assert all(o.correct for o in after)


def test_learning_table_compares_a_learning_and_a_static_memory(capsys) -> None:
    demos = synthetic_demos(0)
    train = [i for i, d in enumerate(demos) if d.operator == "A"][::4]
    test = [i for i, d in enumerate(demos) if d.operator in "BC"]
    out = learning_table(demos, (train, test), ("joints",), seed=0)
    assert set(out) == {"decided_static", "decided_learning", "hm_static", "hm_learning"}
    assert all(0.0 <= v <= 1.0 for v in out.values())
    printed = capsys.readouterr().out
    assert printed.count("2nd half") == 2 and "learning" in printed
