"""Archives keep every fitted attribute of the aligned reading; version 1 archives still load."""

from __future__ import annotations

import numpy as np
import pytest

from telesdm.experiments.synthetic import make_tasks
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.store import load_classifier, save_classifier
from telesdm.memory import CorruptMemoryFile
from telesdm.memory.persistence import load_archive, save_archive

READING = ("keyframing_", "stride_", "time_stride_", "direction_", "dir_scale_")


@pytest.fixture(scope="module", params=["path", "time"])
def fitted(request) -> tuple[MultiSDMClassifier, list[np.ndarray]]:
    X, y = make_tasks(4, n_tasks=3, seed=4)
    Xt, _ = make_tasks(2, n_tasks=3, seed=5)
    clf = MultiSDMClassifier(seed=0, keyframing=request.param, direction=0.5).fit(X, y)
    return clf, Xt


def test_every_reading_attribute_round_trips(tmp_path, fitted) -> None:
    clf, Xt = fitted
    save_classifier(clf, tmp_path / "m.tsdm")
    back = load_classifier(tmp_path / "m.tsdm")
    for name in READING:
        assert getattr(back, name) == getattr(clf, name), name
    for label in clf.classes_:
        for a, b in zip(back.memories_[label], clf.memories_[label], strict=True):
            assert len(a.episodes) == len(b.episodes) == b.n_learnt
            for ea, eb in zip(a.episodes, b.episodes, strict=True):
                np.testing.assert_array_equal(ea, eb)
    assert back.calibration_.to_meta() == clf.calibration_.to_meta()
    for x in Xt:
        a, b = back.final_estimates([x])[0], clf.final_estimates([x])[0]
        np.testing.assert_array_equal(a.proba, b.proba)
        np.testing.assert_array_equal(a.aligned, b.aligned)
        assert (a.decided, a.reason, a.novelty) == (b.decided, b.reason, b.novelty)


def _as_version_1(src, dst) -> None:
    """Rewrite an archive as version 1 wrote it: no reading, no episodes, the v1 fields."""
    arrays, meta = load_archive(src)
    arrays = {k: v for k, v in arrays.items() if "_episode_" not in k}
    meta = dict(meta, version=1)
    del meta["reading"]
    for metas in meta["memories"]:
        for m in metas:
            del m["task_memory"]["n_episodes"]
    old = ("beta", "beta_motion", "beta_nearest", "eps", "eps_motion", "eps_nearest")
    old += ("error_ref", "motion_ref", "commit_threshold", "commit_error_max")
    old += ("commit_nearest_max", "novelty_threshold", "cv_brier", "cv_log_loss")
    meta["calibration"] = {k: v for k, v in meta["calibration"].items() if k in old}
    for k in ("decision", "keyframing", "direction", "open_begin", "warp"):
        del meta["params"][k]
    save_archive(dst, arrays, meta)


def test_a_version_1_archive_still_loads_and_classifies(tmp_path) -> None:
    """A memory saved before the aligned reading loads: its learnt sequences are recovered from
    the hard locations, and it decides by the v1 logits (no aligned evidence, no unknown)."""
    X, y = make_tasks(4, n_tasks=3, seed=4)
    clf = MultiSDMClassifier(seed=0, keyframing="path", direction=0.0).fit(X, y)
    save_classifier(clf, tmp_path / "v2.tsdm")
    _as_version_1(tmp_path / "v2.tsdm", tmp_path / "v1.tsdm")
    old = load_classifier(tmp_path / "v1.tsdm")
    assert old.keyframing_ == "path" and old.direction_ == 0.0
    assert old.calibration_.beta_aligned == 0.0 and np.isinf(old.calibration_.novelty_threshold)
    for label in clf.classes_:
        got, want = old.memories_[label][0].episodes, clf.memories_[label][0].episodes
        assert sum(len(e) for e in got) == old.memories_[label][0]._mem.n_locations
        assert len(got) == len(want)
    Xt, yt = make_tasks(2, n_tasks=3, seed=5)
    assert np.mean(old.predict(Xt) == yt) >= 0.8
    assert not old.is_unknown(Xt).any()


def test_an_archive_of_a_later_version_is_refused_by_name(tmp_path, fitted) -> None:
    clf, _ = fitted
    save_classifier(clf, tmp_path / "m.tsdm")
    arrays, meta = load_archive(tmp_path / "m.tsdm")
    save_archive(tmp_path / "v9.tsdm", arrays, dict(meta, version=9))
    with pytest.raises(CorruptMemoryFile, match="version 9"):
        load_classifier(tmp_path / "v9.tsdm")
