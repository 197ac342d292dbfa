"""A data set is never lost or mixed: entries checked against files, runs committed one by one,
a killed recording resumed or the previous set left intact (issue 12, items 5 and 6)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from telesdm.protocol.dataset import (
    DatasetError,
    MissingDatasetError,
    load_dataset,
    read_index,
    save_dataset,
)
from telesdm.protocol.dataset_writer import PARTIAL_INDEX, DatasetExistsError, DatasetWriter
from tests.support.data import trajectory

PLAN = {"seed": 0, "runs": 40}

WRITER = """
import sys
from pathlib import Path
from telesdm.protocol.dataset_writer import DatasetWriter
from tests.support.data import trajectory
out = Path(sys.argv[1])
with DatasetWriter(out, {"seed": 0, "runs": 40}, replace=True) as w:
    for k in range(40):
        if ("new_task", "B", "unskilled", k) in w.done:
            continue
        w.add(trajectory(200, "new_task", "unskilled", seed=k, operator="B"))
        print(len(w.entries), flush=True)
    w.finish()
print("finished", flush=True)
"""


def _runs(directory: Path) -> list[tuple[str, int]]:
    return [(t.task, t.run) for t in load_dataset(directory)]


def test_an_entry_that_names_another_file_is_refused(tmp_path: Path) -> None:
    """The silent mix of issue 12: an old index beside new files of other tasks."""
    save_dataset(
        tmp_path, [trajectory(5, "top_object", seed=0), trajectory(5, "bottom_object", seed=1)]
    )
    index = json.loads((tmp_path / "index.json").read_text())
    index["trajectories"][0]["file"], index["trajectories"][1]["file"] = (
        "traj_0001.npz",
        "traj_0000.npz",
    )
    (tmp_path / "index.json").write_text(json.dumps(index))
    with pytest.raises(DatasetError, match=r"traj_0001\.npz: does not match its index entry"):
        load_dataset(tmp_path, task="top_object")
    for entry in index["trajectories"]:  # a v1 index has no digest: the scalars still disagree
        del entry["sha256"]
    (tmp_path / "index.json").write_text(json.dumps({**index, "version": 1}))
    with pytest.raises(DatasetError, match=r"task is 'bottom_object' but index\.json lists"):
        load_dataset(tmp_path, task="top_object")


def test_a_missing_set_and_a_damaged_one_are_told_apart(tmp_path: Path) -> None:
    with pytest.raises(MissingDatasetError):
        read_index(tmp_path / "nothing")
    save_dataset(tmp_path, [trajectory(5, "top_object")])
    (tmp_path / "traj_0000.npz").unlink()
    with pytest.raises(DatasetError, match=r"listed in index\.json but missing") as err:
        load_dataset(tmp_path)
    assert not isinstance(err.value, MissingDatasetError)


def test_a_recording_replaces_the_old_set_only_when_complete_and_resumes(tmp_path: Path) -> None:
    old = [trajectory(5, "top_object", seed=k) for k in range(3)]
    save_dataset(tmp_path, old)
    with pytest.raises(DatasetExistsError):
        DatasetWriter(tmp_path, PLAN).__enter__()
    with DatasetWriter(tmp_path, PLAN, replace=True) as w:
        w.add(trajectory(5, "new_task", "unskilled", seed=10, operator="B"))
        w.add(trajectory(5, "new_task", "unskilled", seed=11, operator="B"))
    # Not finished (the process "died"): the old set is what loads, whole.
    assert _runs(tmp_path) == [("top_object", 0), ("top_object", 1), ("top_object", 2)]
    with DatasetWriter(tmp_path, PLAN, replace=True) as w:
        assert w.done == {("new_task", "B", "unskilled", 10), ("new_task", "B", "unskilled", 11)}
        w.add(trajectory(5, "new_task", "unskilled", seed=12, operator="B"))
        w.finish()
    assert _runs(tmp_path) == [("new_task", 10), ("new_task", 11), ("new_task", 12)]
    assert sorted(f.name for f in tmp_path.glob("traj_*.npz")) == [
        e["file"] for e in read_index(tmp_path)["trajectories"]
    ]
    with DatasetWriter(tmp_path, {**PLAN, "seed": 1}, replace=True) as w:
        assert w.done == set()  # another plan: nothing to resume


def test_two_recorders_of_one_directory_are_refused(tmp_path: Path) -> None:
    with DatasetWriter(tmp_path, PLAN):
        with pytest.raises(DatasetError, match="another process is writing"):
            DatasetWriter(tmp_path, PLAN).__enter__()


def _wait_for_lines(proc: subprocess.Popen[str], n: int, timeout_s: float = 120.0) -> int:
    """Read the writer's progress until it has committed ``n`` runs; the last count read."""
    deadline = time.monotonic() + timeout_s
    last = 0
    assert proc.stdout is not None
    while last < n and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if line.strip().isdigit():
            last = int(line)
    return last


@pytest.mark.slow
def test_kill_9_at_random_instants_loses_at_most_the_run_under_way(tmp_path: Path) -> None:
    """A writer process is killed with SIGKILL after a random number of commits, again and
    again: the previous set always loads whole and unmixed, every committed run survives, and
    the last start completes the set."""
    out = tmp_path / "set"
    old = [trajectory(5, "top_object", seed=k) for k in range(4)]
    save_dataset(out, old)
    rng = np.random.default_rng(0)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    committed = 0
    for _ in range(5):
        proc = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(out)], stdout=subprocess.PIPE, text=True, env=env
        )
        target = min(40, committed + int(rng.integers(1, 6)))
        got = _wait_for_lines(proc, target)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        assert got >= target - 1 or got == 40
        if (out / PARTIAL_INDEX).exists():
            assert _runs(out) == [("top_object", k) for k in range(4)]  # intact, unmixed
            partial = len(read_index(out, PARTIAL_INDEX)["trajectories"])
            assert partial >= got  # at most the run under way is lost
            committed = partial
    proc = subprocess.run(
        [sys.executable, "-c", WRITER, str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _runs(out) == [("new_task", k) for k in range(40)]
    assert not list(out.glob(".*.tmp")) and not (out / PARTIAL_INDEX).exists()
