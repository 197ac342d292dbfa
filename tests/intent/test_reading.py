"""The packed reading of the task memories, the aligned reading, Θ alone and the commit reasons."""

from __future__ import annotations

import numpy as np
import pytest

from telesdm.experiments.synthetic import make_tasks
from telesdm.intent.calibration_fit import MARGIN_FLOOR
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.errors import IntentInputError
from telesdm.intent.reading import Alignment, Episodes
from telesdm.intent.tracker import REASONS


@pytest.fixture(scope="module")
def data() -> tuple[list[np.ndarray], np.ndarray, list[np.ndarray], np.ndarray]:
    X, y = make_tasks(6, n_tasks=4, seed=2)
    Xt, yt = make_tasks(3, n_tasks=4, seed=3, skill=1.3)
    return X, y, Xt, yt


@pytest.fixture(scope="module")
def clf(data) -> MultiSDMClassifier:
    X, y, _, _ = data
    return MultiSDMClassifier(seed=0, keyframing="path").fit(X, y)


def test_the_packed_read_is_every_sdm_read(clf) -> None:
    """One pass over the packed memories reads what each task's SDM reads (Algorithm 1) and
    finds each one's nearest hard location."""
    index = clf._index()
    rng = np.random.default_rng(0)
    states = rng.normal(scale=0.5, size=(len(clf.classes_), clf.n_features_in_))
    got = index.predict(states, np.ones(1))
    for c, label in enumerate(clf.classes_):
        mem = clf.memories_[label][0]
        np.testing.assert_allclose(got[c], mem.predict_ahead(states[c : c + 1], 1)[0], atol=1e-12)
        near = index.nearest(states[0], np.ones(1))[c]
        assert near == pytest.approx(mem.nearest_distance(states[0]) ** 2, rel=1e-9, abs=1e-12)


def _theta_by_the_book(clf: MultiSDMClassifier, x: np.ndarray) -> np.ndarray:
    """Eq. 7.1 as Algorithms 2 and 3 write it: every h keyframes each SDM predicts the next h
    by iterating its own read; interval i's squared errors count i times."""
    kf = clf.tracker()
    keys = []
    for row in x:
        before = kf.estimate.n_keyframes
        if kf.update(row).n_keyframes > before:
            keys.append(kf.keyframes[-1])
    h = clf.horizon
    theta, norm = np.zeros(len(clf.classes_)), 0.0
    for q, start in enumerate(range(0, len(keys), h), start=1):
        for c, label in enumerate(clf.classes_):
            pred = clf.memories_[label][0].predict_ahead(np.asarray(keys[start : start + 1]), h)
            for i, key in enumerate(keys[start + 1 : start + 1 + h]):
                theta[c] += q * float(np.sum((pred[i] - key) ** 2))
        norm += q * len(keys[start + 1 : start + 1 + h])
    return theta / norm


def test_theta_alone_is_the_argmin_of_eq_7_1(clf, data) -> None:
    """``decision="theta"``: the tracker's errors are Eq. 7.1 by the book, and the most
    probable task is their argmin."""
    _, _, Xt, _ = data
    theta = MultiSDMClassifier(**{**clf.get_params(), "decision": "theta"})
    for name in ("n_features_in_", "blocks_", "scaler_", "alpha_", "step_", "time_stride_"):
        setattr(theta, name, getattr(clf, name))
    for name in ("stride_", "keyframing_", "direction_", "dir_scale_", "classes_", "memories_"):
        setattr(theta, name, getattr(clf, name))
    theta.path_length_, theta.calibration_ = clf.path_length_, clf.calibration_
    for x in Xt[::3]:
        est = theta.final_estimates([x])[0]
        np.testing.assert_allclose(est.errors, _theta_by_the_book(clf, x), rtol=1e-9)
        assert est.label == clf.classes_[int(np.argmin(est.errors))]


def _dtw_by_the_book(q: np.ndarray, r: np.ndarray, open_begin: bool) -> float:
    """Open-end DTW of query ``q`` against reference ``r`` (squared Euclidean costs)."""
    c = ((q[:, None, :] - r[None, :, :]) ** 2).sum(axis=2)
    D = np.full((len(q), len(r)), np.inf)
    for t in range(len(q)):
        for j in range(len(r)):
            if t == 0:
                D[t, j] = c[t, j] if open_begin or j == 0 else c[t, j] + D[t, j - 1]
                continue
            best = min(D[t - 1, j], D[t - 1, j - 1] if j else np.inf, D[t, j - 1] if j else np.inf)
            D[t, j] = c[t, j] + best
    return float(D[-1].min())


@pytest.mark.parametrize("open_begin", [True, False])
def test_the_aligned_reading_is_open_end_dtw(open_begin: bool) -> None:
    rng = np.random.default_rng(1)
    seqs = [rng.normal(size=(n, 4)) for n in (5, 7, 6)]
    eps = Episodes(seqs, [0, 0, 1], 2)
    q = rng.normal(size=(6, 4))
    align = Alignment(eps, np.ones(4), open_begin)
    for t in range(len(q)):
        aligned, _ = align.push(q[t])
        want = [
            min(_dtw_by_the_book(q[: t + 1], s, open_begin) for s in seqs[:2]),
            _dtw_by_the_book(q[: t + 1], seqs[2], open_begin),
        ]
        np.testing.assert_allclose(aligned * (t + 1), want, rtol=1e-9)


def test_an_undecided_estimate_says_why(clf, data) -> None:
    """``reason`` is one of :data:`REASONS`, empty exactly when decided, and names the first
    rule that holds the commit back."""
    _, _, Xt, _ = data
    cal = clf.calibration_
    seen = set()
    for x in Xt:
        tracker = clf.tracker()
        for row in x:
            est = tracker.update(row)
            assert est.reason in REASONS
            assert (est.reason == "") == est.decided
            if est.reason == "threshold":
                assert est.confidence < cal.commit_threshold
            if est.reason == "unknown":
                assert est.unknown
            if est.reason in ("reach", "consecutive keyframes"):  # past threshold and gate
                k = list(clf.classes_).index(est.label)
                reached = cal.reached(est.remaining[None], np.array([k]))[0]
                assert est.confidence >= cal.commit_threshold
                assert reached == (est.reason == "consecutive keyframes")
            seen.add(est.reason)
    assert {"", "threshold"} <= seen


def test_bad_reading_parameters_are_refused(data) -> None:
    X, y, _, _ = data
    for bad in ({"decision": "vote"}, {"keyframing": "space"}, {"warp": "fold"}, {"direction": -1}):
        with pytest.raises(IntentInputError):
            MultiSDMClassifier(**bad).fit(X, y)


def test_the_commit_objective(clf, data) -> None:
    """By default the threshold is chosen for precision (never below it without a reach
    margin, from 0.5 with one); without a precision asked, for the best held-out harmonic mean
    of accuracy and 1 - earliness."""
    X, y, _, _ = data
    cal = clf.calibration_
    floor = MARGIN_FLOOR if np.isfinite(cal.commit_margin) else clf.commit_precision
    assert cal.commit_mode == "precision" and cal.commit_threshold >= floor
    assert cal.cv_commit_precision >= clf.commit_precision
    hm = MultiSDMClassifier(seed=0, keyframing="path", commit_precision=None).fit(X, y)
    assert hm.calibration_.commit_mode == "harmonic mean"
    assert 0.5 <= hm.calibration_.commit_threshold <= 0.999
