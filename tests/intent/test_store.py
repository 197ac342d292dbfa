"""Persistence of the classifier: round trip, corrupt files refused, the last good copy kept."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from telesdm.experiments.synthetic import make_tasks
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.store import MemoryStore, load_classifier, save_classifier
from telesdm.memory import CorruptMemoryFile


@pytest.fixture(scope="module")
def fitted() -> tuple[MultiSDMClassifier, list[np.ndarray]]:
    X, y = make_tasks(5, n_tasks=3, seed=2)
    Xt, _ = make_tasks(2, n_tasks=3, seed=3)
    return MultiSDMClassifier(seed=0, periodic=(0, 3)).fit(X, y), Xt


def test_round_trip_is_the_identity(tmp_path, fitted) -> None:
    clf, Xt = fitted
    save_classifier(clf, tmp_path / "m.tsdm")
    back = load_classifier(tmp_path / "m.tsdm")
    assert list(back.classes_) == list(clf.classes_)
    assert back.get_params() == clf.get_params()
    assert back.calibration_ == clf.calibration_
    prefixes = [x[: len(x) * 2 // 3] for x in Xt]
    np.testing.assert_array_equal(back.predict_proba(prefixes), clf.predict_proba(prefixes))
    np.testing.assert_array_equal(back.complete(Xt[0][:20]), clf.complete(Xt[0][:20]))
    # Learning continues after a restart.
    back.learn(Xt[1], "task_1")
    assert back.memories_["task_1"][0].n_learnt == clf.memories_["task_1"][0].n_learnt + 1


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage"])
def test_corrupt_file_is_refused(tmp_path, fitted, damage: str) -> None:
    clf, _ = fitted
    path = tmp_path / "m.tsdm"
    save_classifier(clf, path)
    blob = bytearray(path.read_bytes())
    if damage == "truncate":
        blob = blob[: len(blob) // 2]
    elif damage == "flip":
        blob[len(blob) // 2] ^= 0xFF
    else:
        blob = bytearray(b"not a memory at all")
    path.write_bytes(bytes(blob))
    with pytest.raises(CorruptMemoryFile):
        load_classifier(path)


def test_store_keeps_the_last_good_copy(tmp_path, fitted) -> None:
    clf, Xt = fitted
    store = MemoryStore(tmp_path / "intent" / "memory.tsdm")
    assert store.load() is None and not store.exists()
    store.save(clf)
    assert store.good.exists()
    store.path.write_bytes(store.path.read_bytes()[:100])  # the file gets corrupted
    back = store.load()
    assert back is not None and list(back.classes_) == list(clf.classes_)
    assert store.corrupt.exists()  # refused and moved aside
    assert load_classifier(store.path).calibration_ == clf.calibration_  # restored from good
    np.testing.assert_array_equal(back.predict_proba(Xt[:2]), clf.predict_proba(Xt[:2]))


def _trajectory(q: np.ndarray, task: str):
    from telesdm.protocol.dataset import Trajectory

    n = len(q)
    return Trajectory(
        t=np.arange(n) / 10.0,
        q=q,
        dq=np.zeros_like(q),
        q_cmd=q,
        tool_pos=np.zeros((n, 3)),
        tool_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        stylus_pos=np.zeros((n, 3)),
        stylus_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        force=np.zeros((n, 3)),
        touched=np.array([""] * n),
        side=np.array([""] * n),
        task=task,
        operator="viewer",
    )


def test_taught_demonstrations_are_learnt_once(tmp_path, fitted) -> None:
    from telesdm.intent.demos import DemoWatcher
    from telesdm.protocol.dataset import save_demonstration

    _, Xt = fitted
    store = MemoryStore(tmp_path / "memory.tsdm")
    store.save(fitted[0])
    clf = store.load()  # a copy: the module's fixture stays as it was
    assert clf is not None
    demos = tmp_path / "demos"
    watcher = DemoWatcher(demos, store)
    assert watcher.poll() == []  # no folder yet
    save_demonstration(_trajectory(Xt[0], "task_0"), demos)
    save_demonstration(_trajectory(Xt[2], "new_task"), demos)
    new = watcher.poll()
    assert [t.task for t in new] == ["task_0", "new_task"]
    np.testing.assert_allclose(new[0].x, Xt[0])
    assert len(DemoWatcher(demos, store).poll()) == 2, "not learnt yet: a restart sees them again"
    for t in new:
        clf.learn(t.x, t.task)
    store.save(clf, learnt=[t.id for t in new])  # the ids go into the memory's own archive
    assert watcher.poll() == []
    restarted = MemoryStore(store.path)
    assert restarted.load() is not None
    assert DemoWatcher(demos, restarted).poll() == []  # remembered across restarts
    assert "new_task" in clf.classes_  # a new task from one demonstration


def test_a_damaged_demonstration_is_quarantined_and_the_others_learnt(tmp_path, fitted) -> None:
    from telesdm.intent.demos import QUARANTINE, DemoWatcher
    from telesdm.protocol.dataset import save_demonstration

    _, Xt = fitted
    store = MemoryStore(tmp_path / "memory.tsdm")
    store.save(fitted[0])
    demos = tmp_path / "demos"
    for k in range(3):
        save_demonstration(_trajectory(Xt[k], f"task_{k % 2}"), demos)
    victim = demos / "traj_0001.npz"
    victim.write_bytes(victim.read_bytes()[:50])
    watcher = DemoWatcher(demos, store)
    new = watcher.poll()
    assert [t.id.split(":")[0] for t in new] == ["traj_0000.npz", "traj_0002.npz"]
    assert (demos / QUARANTINE / "traj_0001.npz").exists() and not victim.exists()
    assert [t.id for t in watcher.poll()] == [t.id for t in new]  # no second warning


def test_service_memory_survives_restarts(tmp_path) -> None:
    from telesdm.intent.config import IntentConfig
    from telesdm.intent.service import IntentService
    from telesdm.protocol.dataset import save_dataset

    X, y = make_tasks(4, n_tasks=3, seed=5)
    data = tmp_path / "data"
    save_dataset(data, [_trajectory(x, str(label)) for x, label in zip(X, y, strict=True)])
    cfg = IntentConfig(
        memory=tmp_path / "m.tsdm", data=(data,), record_if_missing=False, modalities=("joints",)
    )
    first = IntentService(cfg).load_memory()  # trained from the data set and saved
    assert (tmp_path / "m.tsdm").exists() and list(first.classes_) == ["task_0", "task_1", "task_2"]
    (data / "index.json").unlink()  # the data set is gone: the memory must come from disk
    again = IntentService(cfg).load_memory()
    np.testing.assert_array_equal(again.predict_proba(X[:3]), first.predict_proba(X[:3]))
    (tmp_path / "m.tsdm").write_bytes(b"garbage")  # a corrupt memory file is refused
    kept = IntentService(cfg).load_memory()
    np.testing.assert_array_equal(kept.predict_proba(X[:3]), first.predict_proba(X[:3]))


def test_an_explicit_data_that_is_no_data_set_is_an_error_not_recorded_into(
    tmp_path, monkeypatch: pytest.MonkeyPatch, not_a_data_set: Path
) -> None:
    from telesdm.errors import ConfigError
    from telesdm.intent.config import IntentConfig
    from telesdm.intent.service import IntentService

    def no_recording(*args: object, **kwargs: object) -> None:
        raise AssertionError("recorded a data set into the --data path")

    existed = not_a_data_set.exists()
    cfg = IntentConfig(memory=tmp_path / "m.tsdm", data=(not_a_data_set,))  # record_if_missing
    with pytest.raises(ConfigError, match=r"data=.*typo.*no data set there"):
        IntentService(cfg, record=no_recording).load_memory()
    assert existed or not not_a_data_set.exists()


def test_several_data_sets_are_trained_on_together_and_a_bad_one_is_named(
    tmp_path, not_a_data_set: Path
) -> None:
    """``--data a b``: the memory knows the tasks of both sets and the rate they were sampled
    at; a folder among them that is no data set is an error that names it, and nothing is
    saved."""
    from telesdm.errors import ConfigError
    from telesdm.intent.config import IntentConfig
    from telesdm.intent.service import IntentService
    from telesdm.protocol.dataset import save_dataset

    X, y = make_tasks(4, n_tasks=4, seed=7)
    folders = [tmp_path / "a", tmp_path / "b"]
    for folder, keep in zip(folders, ({"task_0", "task_1"}, {"task_2", "task_3"}), strict=True):
        runs = [_trajectory(x, str(k)) for x, k in zip(X, y, strict=True) if str(k) in keep]
        save_dataset(folder, runs)
    cfg = IntentConfig(memory=tmp_path / "m.tsdm", data=tuple(folders), record_if_missing=False)
    clf = IntentService(cfg).load_memory()
    assert list(clf.classes_) == ["task_0", "task_1", "task_2", "task_3"]
    assert clf.sample_hz == load_classifier(tmp_path / "m.tsdm").sample_hz == 10.0  # the sets'
    bad = IntentConfig(memory=tmp_path / "n.tsdm", data=(folders[0], not_a_data_set))
    with pytest.raises(
        ConfigError, match=re.escape(f"data={str(not_a_data_set)!r}: no data set there")
    ):
        IntentService(bad).load_memory()
    assert not (tmp_path / "n.tsdm").exists()
