"""The whole system, end to end: ``telesdm demo`` as a user runs it.

The first run starts from the memory shipped for the default scene (nothing is recorded) and
saves what it learns into the cache; every run lets a scripted operator start a task, waits for
the intention service to offer the completion, accepts it and checks that the service drove the
arm to touch the task's object from its required side. Each run is a separate ``telesdm``
process on its own loopback port.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from telesdm.protocol.scene import Scene
from tests.support import free_port

TASKS = Scene.load().task_names
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One cache for the module: the first demo starts from the shipped memory and saves what
    it learns there; the others start from that."""
    return tmp_path_factory.mktemp("telesdm-cache")


def _demo(cache: Path, *args: str, timeout: float = 900) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "TELESDM_CACHE": str(cache)}
    argv = [sys.executable, "-m", "telesdm", "demo", "--listen", f"tcp/127.0.0.1:{free_port()}"]
    return subprocess.run([*argv, *args], capture_output=True, text=True, timeout=timeout, env=env)


def test_a_first_run_starts_from_the_shipped_memory_in_seconds(tmp_path: Path) -> None:
    """With an empty cache the headless demo records nothing, finishes within 2 minutes and
    leaves the memory it learnt in the cache."""
    t0 = time.monotonic()
    proc = _demo(tmp_path, "--headless", "--task", "bottom_object", timeout=300)
    took = time.monotonic() - t0
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert "starting from the one shipped for the default scene" in proc.stderr
    assert "recording" not in out.lower()
    assert took < 120, f"the first headless run took {took:.0f} s"
    assert (tmp_path / "intent" / "memory.tsdm").is_file()  # what it learnt, in the cache


def test_demo_prints_its_url_within_30_s(tmp_path: Path) -> None:
    env = {**os.environ, "TELESDM_CACHE": str(tmp_path)}
    argv = [sys.executable, "-m", "telesdm", "demo", "--port", "0", "--duration-s", "2"]
    argv += ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    t0 = time.monotonic()
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env
    )
    seen: list[float] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("viewer: http://127.0.0.1:") and not seen:
                seen.append(time.monotonic() - t0)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(5)
    assert seen, "no viewer URL printed"
    assert seen[0] < 30, f"the URL came after {seen[0]:.1f} s"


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


def test_three_processes_server_intent_and_an_operator_that_accepts(cache: Path) -> None:
    """The deployment shape on one machine: ``telesdm server``, ``telesdm intent`` and
    ``telesdm operator --accept-offer`` as three processes on loopback (they mesh by gossip);
    a fourth session queries the live estimates. Uses the memory the demo runs trained."""
    from telesdm.protocol.bus import BusConfig, open_session
    from telesdm.protocol.intent_link import IntentClient

    memory = cache / "intent" / "memory.tsdm"
    assert memory.is_file(), "the headless demo runs train the memory first"
    ep = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "TELESDM_CACHE": str(cache)}
    cli = [sys.executable, "-m", "telesdm"]
    server = subprocess.Popen(
        [*cli, "server", "--listen", ep, "--log-level", "WARNING"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    intent = subprocess.Popen(
        [*cli, "intent", "--connect", ep, "--memory", str(memory), "--log-level", "WARNING"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        with open_session(BusConfig(connect=(ep,))) as session, IntentClient(session) as client:
            deadline = time.monotonic() + 60
            while client.current(timeout_s=1.0) is None and time.monotonic() < deadline:
                time.sleep(0.5)
            assert client.current(timeout_s=2.0) is not None, "no estimate answered a query"
            task = "middle_object_2"
            op = subprocess.run(
                [*cli, "operator", "--connect", ep, "--task", task, "--accept-offer",
                 "--seed", "5", "--timeout-s", "90"],
                env=env, capture_output=True, text=True, timeout=150,
            )  # fmt: skip
            out = op.stdout + op.stderr
            assert op.returncode == 0, out[-3000:]
            assert f"offer: complete '{task}'" in op.stdout
            assert f"completion done: task {task}, success True" in op.stdout
            assert len(client.history(20)) == 20  # the recent history answers a query too
    finally:
        for proc in (intent, server):
            proc.terminate()
        for proc in (intent, server):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
    assert server.returncode == 0 and intent.returncode == 0, (
        (server.stderr.read() if server.stderr else "")
        + (intent.stderr.read() if intent.stderr else "")
    )[-3000:]
