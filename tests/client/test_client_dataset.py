"""The data set format: round trip, filters, refusal of malformed directories, cache location."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from telesdm.client.dataset import (
    DatasetError,
    Trajectory,
    default_dataset_dir,
    load_dataset,
    save_dataset,
    save_demonstration,
)


def _traj(n: int, task: str, skill: str, seed: int) -> Trajectory:
    rng = np.random.default_rng(seed)
    touched = np.array([""] * (n - 1) + ["top_object"])
    return Trajectory(
        t=np.arange(n) / 10.0,
        q=rng.normal(size=(n, 6)),
        dq=rng.normal(size=(n, 6)),
        q_cmd=rng.normal(size=(n, 6)),
        tool_pos=rng.normal(size=(n, 3)),
        tool_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        stylus_pos=rng.normal(size=(n, 3)),
        stylus_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        force=rng.normal(size=(n, 3)),
        touched=touched,
        side=np.where(touched != "", "front", ""),
        task=task,
        operator="A",
        skill=skill,
        success=True,
        rate_hz=10.0,
        run=seed,
        strategy="direct",
    )


def test_round_trip_and_filters(tmp_path: Path) -> None:
    trajs = [
        _traj(5 + i, "top_object" if i % 2 else "bottom_object", "skilled", i) for i in range(4)
    ]
    save_dataset(tmp_path, trajs)
    back = load_dataset(tmp_path)
    assert len(back) == 4
    for a, b in zip(trajs, back, strict=True):
        for name in ("t", "q", "dq", "tool_pos", "force"):
            assert np.array_equal(getattr(a, name), getattr(b, name))
        assert list(b.touched) == list(a.touched) and b.task == a.task and b.success
    assert [t.run for t in load_dataset(tmp_path, task="top_object")] == [1, 3]


def test_demonstrations_append(tmp_path: Path) -> None:
    save_demonstration(_traj(4, "new_task", "", 0), tmp_path)
    save_demonstration(_traj(6, "new_task", "", 1), tmp_path)
    assert [len(t) for t in load_dataset(tmp_path)] == [4, 6]


def test_malformed_data_sets_are_refused(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"index\.json"):
        load_dataset(tmp_path)
    save_dataset(tmp_path, [_traj(3, "top_object", "skilled", 0)])
    index = json.loads((tmp_path / "index.json").read_text())
    index["version"] = 99
    (tmp_path / "index.json").write_text(json.dumps(index))
    with pytest.raises(DatasetError, match="unknown format"):
        load_dataset(tmp_path)
    bad = _traj(3, "top_object", "skilled", 0)
    bad.q = bad.q[:2]
    with pytest.raises(DatasetError, match="q has shape"):
        save_dataset(tmp_path / "x", [bad])


def test_cache_location_follows_telesdm_cache(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("TELESDM_CACHE", str(tmp_path))
    assert default_dataset_dir() == tmp_path / "dataset"
    monkeypatch.delenv("TELESDM_CACHE")
    assert default_dataset_dir() == Path.home() / ".cache" / "telesdm" / "dataset"
