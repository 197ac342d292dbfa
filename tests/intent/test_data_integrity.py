"""What the intention service reads from disk is never lost, mixed or silently replaced
(issue 12, items 5, 7, 9 and 10)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from telesdm.experiments.synthetic import make_tasks
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.intent.learning import load_or_train
from telesdm.intent.store import MemoryStore, save_classifier
from telesdm.memory.errors import CorruptMemoryFile
from telesdm.memory.persistence import load_archive, save_archive
from telesdm.protocol.dataset import (
    DatasetError,
    MissingDatasetError,
    Trajectory,
    default_dataset_dir,
    save_dataset,
)


def _fitted(seed: int = 0) -> MultiSDMClassifier:
    X, y = make_tasks(3, n_tasks=2, seed=seed)
    return MultiSDMClassifier(seed=0).fit(X, y)


def _as_trajectory(x: np.ndarray, task: str, run: int) -> Trajectory:
    n = len(x)
    return Trajectory(
        t=np.arange(n) / 10.0,
        q=x,
        dq=np.zeros((n, 6)),
        q_cmd=x,
        tool_pos=np.zeros((n, 3)),
        tool_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        stylus_pos=np.zeros((n, 3)),
        stylus_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        force=np.zeros((n, 3)),
        touched=np.array([""] * n),
        side=np.array([""] * n),
        task=task,
        operator="A",
        skill="skilled",
        run=run,
    )


def _never(out: Path) -> None:
    raise AssertionError(f"recorded a data set into {out}")


def test_a_damaged_cached_data_set_is_refused_by_name_not_recorded_over(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TELESDM_CACHE", str(tmp_path))
    X, y = make_tasks(3, n_tasks=2, seed=1)
    save_dataset(
        default_dataset_dir(),
        [_as_trajectory(x, str(t), k) for k, (x, t) in enumerate(zip(X, y, strict=True))],
    )
    victim = default_dataset_dir() / "traj_0002.npz"
    victim.write_bytes(victim.read_bytes()[:100])  # truncated
    before = sorted(p.name for p in default_dataset_dir().iterdir())
    cfg = IntentConfig(memory=tmp_path / "m.tsdm")
    with pytest.raises(DatasetError, match=r"traj_0002\.npz.*telesdm record --replace"):
        load_or_train(cfg, MemoryStore(cfg.memory), record=_never)
    assert sorted(p.name for p in default_dataset_dir().iterdir()) == before
    assert not (tmp_path / "m.tsdm").exists()


def test_a_missing_data_set_is_recorded_then_trained(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TELESDM_CACHE", str(tmp_path))
    X, y = make_tasks(3, n_tasks=2, seed=1)
    recorded: list[Path] = []

    def record(out: Path) -> None:
        recorded.append(out)
        save_dataset(
            out, [_as_trajectory(x, str(t), k) for k, (x, t) in enumerate(zip(X, y, strict=True))]
        )

    cfg = IntentConfig(memory=tmp_path / "m.tsdm", shipped_memory=False)  # else: the shipped one
    clf = load_or_train(cfg, MemoryStore(cfg.memory), record=record)
    assert recorded == [default_dataset_dir()] and len(clf.classes_) == 2
    monkeypatch.setenv("TELESDM_CACHE", str(tmp_path / "empty"))
    with pytest.raises(MissingDatasetError):  # and without a recorder: said, not guessed
        load_or_train(
            IntentConfig(memory=tmp_path / "o.tsdm", shipped_memory=False),
            MemoryStore(tmp_path / "o.tsdm"),
        )


def test_memory_and_last_good_copy_both_corrupt_are_refused_and_kept(tmp_path: Path) -> None:
    store = MemoryStore(tmp_path / "m.tsdm")
    store.save(_fitted())
    store.path.write_bytes(b"garbage")
    store.good.write_bytes(store.good.read_bytes()[:-10])
    kept = (store.path.read_bytes(), store.good.read_bytes())
    with pytest.raises(CorruptMemoryFile) as err:
        MemoryStore(store.path).load()
    assert str(store.path) in str(err.value) and str(store.good) in str(err.value)
    assert (store.path.read_bytes(), store.good.read_bytes()) == kept
    assert not store.corrupt.exists()


def test_a_corrupt_memory_falls_back_to_the_good_copy(tmp_path: Path) -> None:
    store = MemoryStore(tmp_path / "m.tsdm")
    clf = _fitted()
    store.save(clf, learnt=["demo-1"])
    store.path.write_bytes(b"garbage")
    again = MemoryStore(store.path)
    back = again.load()
    assert back is not None and list(back.classes_) == list(clf.classes_)
    assert again.learnt == {"demo-1"} and store.corrupt.read_bytes() == b"garbage"


def test_the_learnt_demonstrations_live_in_the_memory_archive(tmp_path: Path) -> None:
    store = MemoryStore(tmp_path / "m.tsdm")
    store.save(_fitted(), learnt=["a", "b"])
    store.save(_fitted(1), learnt=["c"])
    assert MemoryStore(store.path).load() is not None
    fresh = MemoryStore(store.path)
    fresh.load()
    assert fresh.learnt == {"a", "b", "c"}
    assert not store.legacy_learnt.exists()


def test_a_truncated_legacy_list_is_an_error_not_learn_everything_again(tmp_path: Path) -> None:
    path = tmp_path / "m.tsdm"
    save_classifier(_fitted(), path)
    meta_free = MemoryStore(path)
    # An archive written before the list moved into it: its list is the legacy side file.
    arrays, meta = load_archive(path)
    del meta["learnt"]
    save_archive(path, arrays, meta)
    meta_free.legacy_learnt.write_text('["traj_0000.npz", "traj_00')
    with pytest.raises(CorruptMemoryFile, match=r"demos\.json.*delete it to learn them again"):
        MemoryStore(path).load()
    meta_free.legacy_learnt.write_text('["traj_0000.npz"]')
    legacy = MemoryStore(path)
    legacy.load()
    assert legacy.learnt == {"traj_0000.npz"}


def test_temporaries_of_killed_saves_are_cleaned_at_start(tmp_path: Path) -> None:
    store = MemoryStore(tmp_path / "m.tsdm")
    store.save(_fitted())
    stale = [tmp_path / ".m.tsdm.abc123.tmp", tmp_path / ".m.tsdm.good.xyz.tmp"]
    young = tmp_path / ".m.tsdm.fresh.tmp"  # another process's save under way
    for f in [*stale, young]:
        f.write_bytes(b"partial")
    old = time.time() - 3600
    for f in stale:
        os.utime(f, (old, old))
    assert MemoryStore(store.path).load() is not None
    assert not any(f.exists() for f in stale) and young.exists()
