"""``telesdm record`` never records over a complete data set unless told to (issue 12, item 5)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from telesdm.protocol.dataset import load_dataset, read_index

ONE_RUN = ["--runs-skilled", "1", "--runs-unskilled", "0", "--tasks", "top_object", "--no-progress"]


def _record(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "telesdm", "record", "--out", str(out), *ONE_RUN, *extra],
        capture_output=True,
        text=True,
        timeout=180,
    )


def test_a_complete_set_is_replaced_only_with_replace(tmp_path: Path) -> None:
    first = _record(tmp_path)
    assert first.returncode == 0, first.stdout + first.stderr
    index = read_index(tmp_path)
    again = _record(tmp_path, "--seed", "3")
    assert again.returncode == 1
    assert "holds a complete data set; --replace records anew" in again.stderr
    assert read_index(tmp_path) == index  # untouched
    replaced = _record(tmp_path, "--seed", "3", "--replace")
    assert replaced.returncode == 0, replaced.stdout + replaced.stderr
    assert [t.run for t in load_dataset(tmp_path)] == [3000]
