"""The data set format: round trip, filters, refusal of malformed directories, cache location."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from telesdm.protocol.dataset import (
    DatasetError,
    default_dataset_dir,
    load_dataset,
    save_dataset,
    save_demonstration,
)
from telesdm.protocol.stylus_file import StylusFileError, load_stylus, save_stylus
from tests.support.client import still_recording
from tests.support.data import trajectory as _traj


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


def test_appending_never_overwrites_a_listed_file(tmp_path: Path) -> None:
    save_dataset(tmp_path, [_traj(3 + i, "top_object", "skilled", i) for i in range(3)])
    index = json.loads((tmp_path / "index.json").read_text())
    index["trajectories"] = index["trajectories"][1:]  # traj_0000 removed from the list
    (tmp_path / "index.json").write_text(json.dumps(index))
    save_demonstration(_traj(9, "new_task", "", 7), tmp_path)
    files = [e["file"] for e in json.loads((tmp_path / "index.json").read_text())["trajectories"]]
    assert len(set(files)) == 3 and files[-1] == "traj_0003.npz"
    assert [t.run for t in load_dataset(tmp_path)] == [1, 2, 7]


def test_concurrent_appends_keep_every_demonstration(tmp_path: Path) -> None:
    """Two writers (two viewers teaching into one directory) append at once."""

    def teach(first_run: int) -> None:
        for k in range(6):
            save_demonstration(_traj(3, "new_task", "", first_run + k), tmp_path)

    writers = [threading.Thread(target=teach, args=(100 * w,)) for w in (1, 2)]
    for t in writers:
        t.start()
    for t in writers:
        t.join()
    runs = sorted(t.run for t in load_dataset(tmp_path))
    assert runs == [*range(100, 106), *range(200, 206)]


def test_a_truncated_file_is_a_format_error(tmp_path: Path) -> None:
    save_dataset(tmp_path, [_traj(30, "top_object", "skilled", 0)])
    f = tmp_path / "traj_0000.npz"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    with pytest.raises(DatasetError, match=r"traj_0000\.npz: does not match its index entry"):
        load_dataset(tmp_path)
    index = json.loads((tmp_path / "index.json").read_text())
    index["version"] = 1  # a v1 set lists no digest: the file itself is refused
    del index["trajectories"][0]["sha256"]
    (tmp_path / "index.json").write_text(json.dumps(index))
    with pytest.raises(DatasetError, match=r"traj_0000\.npz: not a trajectory file"):
        load_dataset(tmp_path)
    stylus = tmp_path / "s.npz"
    save_stylus(stylus, still_recording(50))
    stylus.write_bytes(stylus.read_bytes()[:-40])  # the zip directory is cut off
    with pytest.raises(StylusFileError, match="not a stylus"):
        load_stylus(stylus)
    stylus.write_text("t,x,y,z\n0,0,0,0\n")  # not an .npz at all: said so, not "pickled data"
    with pytest.raises(StylusFileError, match="not a zip archive"):
        load_stylus(stylus)
