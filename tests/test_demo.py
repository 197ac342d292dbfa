"""The whole system, end to end: ``telesdm demo`` as a user runs it.

The first headless run records the demonstration data set through the full pipeline (scripted
operators -> client IK -> server simulation), trains the multi-SDM memory and caches both; every
run then lets a scripted operator start a task, waits for the intention service to offer the
completion, accepts it and checks that the service drove the arm to touch the task's object from
its required side. Each run is a separate ``telesdm`` process on its own loopback port.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import free_port

from telesdm.server.scene import Scene

TASKS = Scene.load().task_names
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One cache for the module: the first demo records and trains, the others reuse it."""
    return tmp_path_factory.mktemp("telesdm-cache")


def _demo(cache: Path, *args: str, timeout: float = 900) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "TELESDM_CACHE": str(cache)}
    argv = [sys.executable, "-m", "telesdm", "demo", "--listen", f"tcp/127.0.0.1:{free_port()}"]
    return subprocess.run([*argv, *args], capture_output=True, text=True, timeout=timeout, env=env)


def test_list_tasks_prints_the_scene_tasks(cache: Path) -> None:
    proc = _demo(cache, "--list-tasks", timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == TASKS


def test_unknown_task_is_refused_with_the_known_ones(cache: Path) -> None:
    proc = _demo(cache, "--headless", "--task", "juggle", timeout=60)
    assert proc.returncode == 2
    assert "juggle" in proc.stderr and "bottom_object" in proc.stderr


@pytest.mark.parametrize(
    ("task", "skill"), [*((t, "skilled") for t in TASKS), ("middle_object_1b", "unskilled")]
)
def test_headless_demo_recognises_and_completes(cache: Path, task: str, skill: str) -> None:
    proc = _demo(cache, "--headless", "--task", task, "--skill", skill, "--seed", "11")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert f"offer: complete '{task}'" in proc.stdout
    assert "RESULT: recognised and completed" in proc.stdout
    assert (cache / "intent" / "memory.tsdm").is_file()


def test_demo_serves_the_viewer(cache: Path) -> None:
    proc = _demo(cache, "--port", "0", "--duration-s", "3", timeout=300)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    assert "viewer: http://127.0.0.1:" in proc.stdout
