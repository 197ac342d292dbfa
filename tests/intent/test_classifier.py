"""MultiSDMClassifier: scikit-learn API laws, online tracking, unknown tasks, completion."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.errors import NotFittedError
from telesdm.experiments.synthetic import make_tasks, task_goals
from telesdm.intent.calibration import KeyframeRecord, commit_index
from telesdm.intent.calibration_fit import fit_calibration
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.cross_validation import fold_of
from telesdm.intent.errors import IntentInputError, UnknownTaskError
from telesdm.intent.store import load_classifier, save_classifier


@pytest.fixture(scope="module")
def data() -> tuple[list[np.ndarray], np.ndarray, list[np.ndarray], np.ndarray]:
    X, y = make_tasks(8, seed=0)
    Xt, yt = make_tasks(4, seed=1, skill=1.3)
    return X, y, Xt, yt


@pytest.fixture(scope="module")
def clf(data) -> MultiSDMClassifier:
    X, y, _, _ = data
    return MultiSDMClassifier(seed=0).fit(X, y)


def test_fitted_attributes(clf, data) -> None:
    X, y, _, _ = data
    assert list(clf.classes_) == sorted(set(y))  # first-seen order, here sorted
    assert clf.n_features_in_ == 6
    assert set(clf.memories_) == set(clf.classes_)
    assert clf.calibration_.n_trajectories == len(X)
    assert 0.5 <= clf.calibration_.commit_threshold < 1.0


def test_not_fitted_and_bad_input() -> None:
    with pytest.raises(NotFittedError):
        MultiSDMClassifier().predict([np.zeros((5, 3))])
    with pytest.raises(IntentInputError):
        MultiSDMClassifier().fit([np.zeros((5, 3)), np.zeros((5, 4))], ["a", "b"])
    with pytest.raises(IntentInputError):
        MultiSDMClassifier().fit([np.zeros((5, 3))], ["a", "b"])
    with pytest.raises(IntentInputError):
        MultiSDMClassifier().fit([np.full((5, 3), np.nan)], ["a"])


def test_full_trajectories_are_classified(clf, data) -> None:
    _, _, Xt, yt = data
    assert np.mean(clf.predict(Xt) == yt) >= 0.95


def test_predict_is_argmax_of_proba(clf, data) -> None:
    _, _, Xt, _ = data
    prefixes = [x[: len(x) // 2] for x in Xt]
    proba = clf.predict_proba(prefixes)
    assert proba.shape == (len(Xt), len(clf.classes_))
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, atol=1e-9)
    assert (clf.predict(prefixes) == clf.classes_[np.argmax(proba, axis=1)]).all()


@settings(deadline=None, max_examples=15)
@given(i=st.integers(0, 19), frac=st.floats(0.0, 1.0))
def test_proba_on_any_prefix_sums_to_one(clf, data, i: int, frac: float) -> None:
    _, _, Xt, _ = data
    x = Xt[i]
    n = max(1, int(frac * len(x)))
    p = clf.predict_proba([x[:n]])[0]
    assert np.all(p >= 0) and abs(p.sum() - 1.0) < 1e-9


def test_tracker_matches_predict_proba(clf, data) -> None:
    _, _, Xt, _ = data
    tracker = clf.tracker()
    for row in Xt[3]:
        est = tracker.update(row)
    np.testing.assert_allclose(est.proba, clf.predict_proba([Xt[3]])[0])
    assert est.label == clf.predict([Xt[3]])[0]
    assert abs(est.belief.sum() - 1.0) < 1e-9  # Eq. 8.5 sums to one
    assert 0.0 <= est.progress <= 1.0 and est.n_samples == len(Xt[3])
    with pytest.raises(IntentInputError):
        tracker.update(np.zeros(5))


def test_decided_commits_are_right(clf, data) -> None:
    """Commits are right at the calibrated precision (>= 0.95 on held-out trajectories like the
    training ones, >= 0.9 with more variation than the training data, skill 1.3)."""
    _, _, Xt, yt = data
    Xs, ys = make_tasks(6, seed=1, skill=1.0)
    for X_, y_, need in ((Xs, ys, 0.95), (Xt, yt, 0.9)):
        right = wrong = 0
        for x, label in zip(X_, y_, strict=True):
            trace = clf.trace(x)
            idx = np.flatnonzero(trace.decided)
            if len(idx):
                ok = clf.classes_[trace.labels[idx[0]]] == label
                right, wrong = right + ok, wrong + (not ok)
        assert right + wrong >= len(X_) // 2
        assert right / (right + wrong) >= need


def test_fit_resets(data) -> None:
    X, y, _, _ = data
    clf = MultiSDMClassifier().fit(X, y)
    keep = y != "task_4"
    clf.fit([x for x, k in zip(X, keep, strict=True) if k], y[keep])
    assert "task_4" not in clf.classes_


def test_partial_fit_adds_a_task_without_touching_the_others(data) -> None:
    X, y, Xt, _ = data
    old = y != "task_4"
    clf = MultiSDMClassifier(seed=0).fit([x for x, k in zip(X, old, strict=True) if k], y[old])
    before = clf.tracker()
    for row in Xt[0]:
        e_before = before.update(row)
    clf.partial_fit([x for x, k in zip(X, old, strict=True) if not k][:3], ["task_4"] * 3)
    assert list(clf.classes_)[-1] == "task_4"
    after = clf.tracker()
    for row in Xt[0]:
        e_after = after.update(row)
    np.testing.assert_allclose(e_after.errors[:4], e_before.errors)  # the rest is untouched
    new_task = [
        x for x, lab in zip(Xt, make_tasks(4, seed=1, skill=1.3)[1], strict=True) if lab == "task_4"
    ]
    assert np.mean(clf.predict(new_task) == "task_4") >= 0.75


@settings(deadline=None, max_examples=6)
@given(n_features=st.integers(2, 9), seed=st.integers(0, 50))
def test_any_number_of_features(n_features: int, seed: int) -> None:
    X, y = make_tasks(4, n_tasks=3, n_features=n_features, seed=seed)
    clf = MultiSDMClassifier(seed=seed).fit(X, y)
    assert clf.n_features_in_ == n_features
    assert np.mean(clf.predict(X) == y) >= 0.9


def test_unknown_task_is_rejected(data) -> None:
    X, y, Xt, yt = data
    known = y != "task_0"
    clf = MultiSDMClassifier(seed=0).fit([x for x, k in zip(X, known, strict=True) if k], y[known])
    # A task to a goal unlike all the learnt ones.
    far = task_goals(5)[0] + np.array([0.0, -0.6, 0.7, 0.5, -0.5, 0.4])
    Xn, _ = make_tasks(4, n_tasks=1, goals=far[None], seed=3)
    assert np.mean(clf.is_unknown(Xn)) >= 0.75
    known_test = [x for x, lab in zip(Xt, yt, strict=True) if lab != "task_0"]
    assert np.mean(clf.is_unknown(known_test)) <= 0.1


def test_modality_mask(data) -> None:
    X, y, Xt, yt = data

    # A second, smooth modality (a "tool pose" of the joints); at test time it is broken.
    def tool(x: np.ndarray) -> np.ndarray:
        return np.stack([np.cos(x[:, 0]), np.sin(x[:, 1] + x[:, 2]), x[:, 3] * x[:, 4]], axis=1)

    rng = np.random.default_rng(0)
    both = [np.concatenate([x, tool(x)], axis=1) for x in X]
    blocks = {"joints": range(6), "tool": range(6, 9)}
    clf = MultiSDMClassifier(blocks=blocks, weights={"tool": 2.0}, seed=0).fit(both, y)
    test = [np.concatenate([x, rng.normal(size=(len(x), 3))], axis=1) for x in Xt]
    proba = []
    for x in test:
        tr = clf.tracker(mask=["joints"])
        for row in x:
            est = tr.update(row)
        proba.append(est.label)
    assert np.mean(np.array(proba) == yt) >= 0.9
    with pytest.raises(IntentInputError):
        clf.tracker(mask=["nope"])


def test_complete_reaches_the_learnt_end(clf, data) -> None:
    _, _, Xt, yt = data
    goals = task_goals(5)
    for x, label in list(zip(Xt, yt, strict=True))[::4]:
        rest = clf.complete(x[: len(x) // 2], label)
        k = int(str(label).split("_")[1])
        assert rest.shape[1] == 6 and len(rest) >= 2
        assert np.max(np.abs(rest[-1] - goals[k])) < 0.1
    with pytest.raises(UnknownTaskError):
        clf.complete(Xt[0][:10], "no_such_task")


def test_commit_index_needs_evidence_and_typical_motion() -> None:
    """The commit rule waits for the minimum evidence and skips keyframes the gate rejects."""
    proba = np.array([[0.99, 0.01]] * 10)
    assert commit_index(proba, 0.95, 2) == 1
    assert commit_index(proba, 0.95, 2, min_keyframes=6) == 6  # the 6th and 7th keyframes
    typical = np.ones(10, bool)
    typical[5:8] = False  # the run restarts after the gap
    assert commit_index(proba, 0.95, 2, typical, min_keyframes=6) == 9
    assert commit_index(proba, 0.995, 2) is None


def test_decided_needs_evidence_and_a_typical_motion(data) -> None:
    """No commit before ``commit_min_keyframes`` (here two prediction intervals), nor while the
    top task's motion is farther from its memory than every held-out training keyframe was
    (the novelty gate)."""
    X, y, Xt, _ = data
    clf = MultiSDMClassifier(seed=0, commit_min_keyframes=6).fit(X, y)
    cal = clf.calibration_
    assert np.isfinite(cal.commit_nearest_max) and np.isfinite(cal.commit_error_max)
    n_decided = 0
    for x in Xt:
        tracker = clf.tracker()
        prev = tracker.estimate
        for row in x:
            est = tracker.update(row)
            if est.decided and not prev.decided:  # the moment of the commit
                n_decided += 1
                k = list(clf.classes_).index(est.label)
                assert est.n_keyframes >= 6
                assert est.nearest[k] <= cal.commit_nearest_max
                assert est.errors[k] <= cal.commit_error_max
            prev = est
    assert n_decided >= len(Xt) // 2


def test_typicality_quantile_tightens_the_gate(data) -> None:
    X, y, _, _ = data
    loose = MultiSDMClassifier(seed=0).fit(X, y).calibration_
    tight = MultiSDMClassifier(seed=0, commit_typicality=0.5).fit(X, y).calibration_
    assert tight.commit_nearest_max < loose.commit_nearest_max
    assert tight.commit_error_max < loose.commit_error_max


def test_periodic_joints_are_compared_on_the_circle(data) -> None:
    """A revolute joint a whole turn away puts the arm in the same pose: with the joint marked
    periodic the classifier sees the same trajectory; without, it does not."""
    X, y, Xt, yt = data
    turned = [x + np.array([0.0, 0.0, 0.0, 2 * np.pi, 0.0, 0.0]) for x in Xt]
    circ = MultiSDMClassifier(seed=0, periodic=range(6)).fit(X, y)
    np.testing.assert_allclose(circ.predict_proba(turned), circ.predict_proba(Xt), atol=1e-9)
    assert (circ.predict(turned) == yt).mean() >= 0.9
    assert (clf_plain := MultiSDMClassifier(seed=0).fit(X, y)).scaler_.periodic == ()
    assert (clf_plain.predict(turned) == yt).mean() < 0.5


def test_completion_continues_on_the_joints_winding(data) -> None:
    """``complete`` returns joint angles on the winding the prefix is on, continuously."""
    X, y, Xt, yt = data
    circ = MultiSDMClassifier(seed=0, periodic=range(6)).fit(X, y)
    prefix = Xt[0][: len(Xt[0]) // 2]
    turn = np.array([0.0, 0.0, 0.0, -2 * np.pi, 0.0, 0.0])
    rest = circ.complete(prefix, yt[0])
    np.testing.assert_allclose(circ.complete(prefix + turn, yt[0]), rest + turn, atol=1e-9)
    assert np.max(np.abs(np.diff(np.concatenate([prefix[-1:], rest]), axis=0))) < 1.0


def test_wrap_keeps_one_turn_data_and_cuts_in_the_widest_gap() -> None:
    from telesdm.intent.features import Blocks, Scaler, wrap_centers

    a = np.array([[-3.0], [-2.5], [2.9], [3.1]])  # straddles +-pi: the gap is around 0
    c = wrap_centers(a)[0]
    assert abs(np.mod(c, 2 * np.pi) - np.pi) < 0.3  # centred opposite the empty arc near 0
    on_turn = np.linspace(-1.0, 2.0, 50)[:, None]  # no need to wrap: left as it is
    s = Scaler.fit([on_turn], Blocks.from_spec(None, None, 1), periodic=(0,))
    z = s.transform(on_turn)
    np.testing.assert_allclose(s.inverse(z), on_turn, atol=1e-12)
    np.testing.assert_allclose(s.transform(on_turn + 2 * np.pi), z, atol=1e-12)
    with pytest.raises(IntentInputError):
        Scaler.fit([on_turn], Blocks.from_spec(None, None, 1), periodic=(3,))


def test_temperatures_are_fitted_on_held_out_runs(data) -> None:
    """The weights of the evidence are fitted by held-out log loss with or without operators
    (a data set without operator ids needs calibrated probabilities too); with operators the
    folds leave one operator out."""
    X, y, _, _ = data
    one = MultiSDMClassifier(seed=0).fit(X, y).calibration_
    assert one.cv_log_loss < np.log(len(set(y)))  # better than knowing nothing
    assert one.weights().any() and (one.weights() >= 0).all()
    groups = [i % 2 for i in range(len(X))]
    two = MultiSDMClassifier(seed=0).fit(X, y, groups=groups).calibration_
    assert two.n_trajectories == len(X) and two.cv_log_loss < np.log(len(set(y)))
    assert (fold_of(list(map(str, y)), groups, 4, 0) == np.array(groups)).all()


def test_remaining_distance_runs_from_the_start_to_a_learnt_end(clf, data) -> None:
    """The reach gate's quantity is 1 at the first keyframe and about 0 at the end of a
    trajectory the memory learnt (its own end is one of the learnt ends)."""
    X, y, _, _ = data
    ev = clf.tracker().evidence(X[0])
    k = list(clf.classes_).index(y[0])
    np.testing.assert_allclose(ev["remaining"][0], 1.0)
    assert ev["remaining"][-1, k] < 0.05
    assert ev["remaining"].shape == ev["errors"].shape


def test_no_commit_before_the_reach_gate(data) -> None:
    """With a reach gate, a commit waits until the label's learnt ends are that near; without
    one (``inf``, the default) the same trajectories commit earlier or as early."""
    X, y, Xt, _ = data
    clf = MultiSDMClassifier(seed=0).fit(X, y)
    assert 0.1 <= clf.calibration_.commit_reach <= 1.0 or np.isinf(clf.calibration_.commit_reach)
    first: dict[float, list[int]] = {}
    for reach in (np.inf, 0.3):
        clf.calibration_ = replace(clf.calibration_, commit_reach=reach)
        first[reach] = []
        for x in Xt:
            tracker = clf.tracker()
            prev = tracker.estimate
            at = len(x)
            for i, row in enumerate(x):
                est = tracker.update(row)
                if est.decided and not prev.decided:
                    assert est.remaining[list(clf.classes_).index(est.label)] <= reach
                    at = min(at, i)
                if not est.decided and est.reason in ("reach", "consecutive keyframes"):
                    assert est.confidence >= clf.calibration_.commit_threshold
                prev = est
            first[reach].append(at)
    assert all(a <= b for a, b in zip(first[np.inf], first[0.3], strict=True))
    assert sum(first[np.inf]) < sum(first[0.3])  # the gate held some commits back


def test_the_reach_gate_is_chosen_for_the_decision_targets() -> None:
    """On held-out records the gate is the most cautious one that keeps the decisions (95 % of
    them), the median decision before 40 % of the run and the precision: here the records are
    sure from the first keyframe and every task's learnt end comes nearer alike, so no reach
    margin is met (the label's end is never nearer than the other's) and there is none; with
    the other task's end going farther (from 1 to 3 times its start) the margin 0.5 is met
    from keyframe 10 on (1 - j / 39 <= 0.5 (1 + 2 j / 39)) and replaces the gate."""
    n_kf, records = 40, []
    for label in (0, 1) * 10:
        e = np.ones((n_kf, 2))
        e[:, label] = 1e-3  # the true task explains the motion far better from the start
        remaining = np.repeat(np.linspace(1.0, 0.0, n_kf)[:, None], 2, axis=1)
        z = np.zeros((n_kf, 2))
        records.append(KeyframeRecord(e, e, e, np.ones(n_kf), label, z, z, remaining))
    cal = fit_calibration(records, commit_precision=0.95, commit_keyframes=2, min_keyframes=0)
    # Keyframe j has 1 - j / 39 still to go and a commit there (two in a row) comes at
    # (j + 1) / 40 of the run: the latest at most 40 % is j = 15, which needs keyframe 14 past
    # the gate, 1 - 14 / 39 = 0.64: the gate 0.65 of the grid.
    assert cal.commit_reach == pytest.approx(0.65)
    assert np.isinf(cal.commit_margin) and cal.commit_margins == ()
    apart = []
    for r in records:
        rem = r.remaining.copy()
        rem[:, 1 - r.label] = np.linspace(1.0, 3.0, n_kf)
        apart.append(replace(r, remaining=rem))
    cal = fit_calibration(apart, commit_precision=0.95, commit_keyframes=2, min_keyframes=0)
    assert cal.commit_margins == (0.5, 0.5) and np.isinf(cal.commit_reach)
    no_record = [replace(r, remaining=None) for r in records]
    loose = fit_calibration(no_record, commit_precision=0.95, commit_keyframes=2, min_keyframes=0)
    assert np.isinf(loose.commit_reach)


def test_a_commit_is_withheld_when_the_motion_turns_to_another_task(clf, data) -> None:
    """A re-target -- most of the way to one task, then across to another's path: while the
    motion goes farther from the committed label's learnt ends than at the commit and nearer
    to another task's, the commit is withheld (the service stops offering it). The latch is
    seen on its own, without the reach gate and margin (and the threshold then from the
    precision asked, 0.99); with them, fewer of these runs are offered the first task."""
    _, _, Xt, yt = data
    cal = clf.calibration_
    latch = copy.copy(clf)
    latch.calibration_ = replace(
        cal,
        commit_margin=np.inf,
        commit_margins=(),
        commit_reach=np.inf,
        commit_threshold=max(0.99, cal.commit_threshold),
    )
    classes = list(clf.classes_)
    withheld, first_task = 0, {id(clf): 0, id(latch): 0}
    pairs = [(i, j) for i in range(len(Xt)) for j in range(len(Xt)) if yt[i] != yt[j]][:12]
    for model, (i, j) in [(c, p) for c in (latch, clf) for p in pairs]:
        a, b = Xt[i], Xt[j]
        m, m2 = int(0.6 * len(a)), int(0.6 * len(b))
        bridge = np.linspace(a[m - 1], b[m2], 40)
        tracker = model.tracker()
        prev, at = tracker.estimate, None
        for n, row in enumerate(np.concatenate([a[:m], bridge, b[m2:]])):
            est = tracker.update(row)
            k = classes.index(est.label)
            others = float(np.delete(est.remaining, k).min())
            if est.label != prev.label:
                at = None
            if est.decided and at is None:  # a commit to this label
                at = (float(est.remaining[k]), others)
                first_task[id(model)] += n < m and est.label == yt[i]
            if est.decided:
                assert not (est.remaining[k] > at[0] and others < at[1])
            withheld += (
                model is latch and prev.decided and not est.decided and est.label == prev.label
            )
            prev = est
    assert withheld >= 1
    assert first_task[id(clf)] < first_task[id(latch)]


def _waves(n: int, seed: int) -> tuple[list[np.ndarray], np.ndarray]:
    """A one-dimensional signal, sin or -sin over a period: every level is passed going up
    and going down, so the level alone does not tell where the signal goes next."""
    rng = np.random.default_rng(seed)
    X, y = [], []
    for name, sign in (("up_first", 1.0), ("down_first", -1.0)):
        for _ in range(n):
            m = int(rng.integers(90, 130))
            t = np.linspace(0, 2 * np.pi, m) * rng.uniform(0.95, 1.05)
            X.append((sign * np.sin(t) + rng.normal(scale=0.02, size=m))[:, None])
            y.append(name)
    return X, np.array(y)


def test_motion_columns_let_eq_7_1_read_a_one_dimensional_signal() -> None:
    """Θ alone from the level alone is at chance halfway through; with the motion columns
    the memories predict where the signal goes and Θ tells the tasks apart."""
    X, y = _waves(6, 0)
    Xt, yt = _waves(5, 1)
    halves = [x[: len(x) // 2] for x in Xt]
    plain = MultiSDMClassifier(seed=0, decision="theta").fit(X, y)
    moving = MultiSDMClassifier(seed=0, decision="theta", velocity=1.0).fit(X, y)
    assert (plain.predict(halves) == yt).mean() <= 0.7
    assert (moving.predict(halves) == yt).mean() == 1.0
    assert (moving.predict(Xt) == yt).mean() == 1.0
    assert moving.scaler_.lag == moving.time_stride_ and moving.n_features_in_ == 1


def test_motion_columns_stream_as_they_fit_and_survive_the_archive(tmp_path) -> None:
    """The tracker's sample-by-sample transform gives the keyframes of the whole-trajectory
    one, a completion comes back in the caller's columns, and a saved memory reads alike."""
    X, y = _waves(4, 2)
    clf = MultiSDMClassifier(seed=0, velocity=1.0).fit(X, y)
    tracker = clf.tracker()
    for row in X[0]:
        tracker.update(row)
    offline = clf.tracker().evidence(X[0])
    assert len(offline["errors"]) == tracker.estimate.n_keyframes
    np.testing.assert_allclose(offline["errors"][-1], tracker.estimate.errors)
    assert clf.complete(X[0][:40]).shape[1] == 1
    z = clf.scaler_.transform(X[0])
    np.testing.assert_allclose(clf.scaler_.inverse(z)[:, 0], X[0][:, 0], atol=1e-9)
    np.testing.assert_allclose(clf.scaler_.inverse(z[5]), X[0][5], atol=1e-9)  # one sample
    save_classifier(clf, tmp_path / "m.tsdm")
    again = load_classifier(tmp_path / "m.tsdm")
    np.testing.assert_allclose(again.predict_proba(X[:3]), clf.predict_proba(X[:3]))
    with pytest.raises(IntentInputError):
        MultiSDMClassifier(velocity=-1.0).fit(X, y)
