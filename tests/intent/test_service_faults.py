"""The intention service when a completion breaks: it must give the arm back and say why.

A memory whose completion raises (a corrupt or incompatible memory) must not leave the service
holding the control lease or claiming a completion is still running: the operator gets a
``failed`` status naming the error and can take the lease again at once.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from telesdm.experiments.synthetic import make_tasks
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.intent.service import IntentService
from telesdm.intent.store import MemoryStore
from telesdm.kinematics import DampedLeastSquaresIK, RobotModel
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.intent_link import IntentClient
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer
from tests.support import free_port


class BrokenCompletion(MultiSDMClassifier):
    """A memory that classifies but cannot complete (as a damaged memory file might)."""

    def complete(self, prefix: np.ndarray, label: str | None = None) -> np.ndarray:
        raise RuntimeError("memory damaged")


@pytest.fixture(scope="module")
def setup() -> tuple[BrokenCompletion, np.ndarray]:
    scene, model = Scene.load(), RobotModel.pa10()
    ik = DampedLeastSquaresIK(model)
    goals = []
    for task in scene.tasks:
        point, _ = scene.touch_point(task.name)
        goals.append(ik.solve(point, q_init=model.q_home).q)
    X, y = make_tasks(6, len(goals), 6, seed=0, goals=np.asarray(goals), home=model.q_home)
    labels = [scene.task_names[int(v.split("_")[1])] for v in y]
    clf = BrokenCompletion(seed=0).fit(X, labels)
    Xt, _ = make_tasks(1, len(goals), 6, seed=5, goals=np.asarray(goals), home=model.q_home)
    return clf, Xt[scene.task_names.index("bottom_object")]


def test_a_failing_completion_gives_the_lease_back(endpoint: str, tmp_path, setup) -> None:
    clf, trigger = setup
    server_bus, other = BusConfig(listen=(endpoint,)), BusConfig(connect=(endpoint,))
    server_cfg = ServerConfig(bus=server_bus, lockstep=True, rate_hz=50.0, watchdog_ms=1e6)
    svc_cfg = IntentConfig(bus=other, memory=tmp_path / "m.tsdm", demos=tmp_path / "demos")
    with (
        RobotServer(server_cfg),
        IntentService(svc_cfg, classifier=clf),
        open_session(other) as session,
        IntentClient(session) as intent,
        RobotLink(session, client_id="op-faults") as link,
    ):
        assert link.wait_for_server(10.0) and link.acquire(duration_ms=5000).granted
        offered = threading.Event()
        intent.on_estimate(lambda e: offered.set() if e.offer else None)
        for i, q in enumerate(trigger):
            link.step(q, timeout_s=2.0)
            if i % 5 == 0 and offered.wait(0.06):
                break
        assert offered.is_set(), "the service never offered"
        link.release()
        seq = intent.status.seq if intent.status is not None else -1
        reply = intent.accept()
        assert reply is not None and reply.state == "running"
        final = intent.wait_status(("done", "failed", "cancelled"), 10.0, seq)
        assert final is not None and final.state == "failed"
        assert "memory damaged" in final.detail
        deadline = time.monotonic() + 5.0
        while not link.acquire(duration_ms=2000).granted:
            assert time.monotonic() < deadline, "the service kept the lease"
            time.sleep(0.1)
        again = intent.accept()
        assert again is not None and "already running" not in again.detail


# ------------------------------------------------------------------ stopping the CLI while it starts


def _intent_cli(tmp_path: Path, clf: MultiSDMClassifier) -> tuple[subprocess.Popen[str], str]:
    """``telesdm intent`` with a prepared memory (so it records nothing), connecting to a free
    port that nothing listens on: it waits for the server's ``info``."""
    memory = tmp_path / "memory.tsdm"
    MemoryStore(memory).save(clf)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "TELESDM_CACHE": str(tmp_path / "cache")}
    argv = [sys.executable, "-m", "telesdm", "intent", "--connect", endpoint]
    argv += ["--memory", str(memory), "--demos", str(tmp_path / "demos")]
    proc = subprocess.Popen(
        argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env
    )
    return proc, endpoint


def _read_until(proc: subprocess.Popen[str], text: str, timeout_s: float) -> list[str]:
    """Lines of ``proc``'s stderr up to the first that holds ``text`` (fails after the timeout)."""
    lines: list[str] = []
    found = threading.Event()

    def reader() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if text in line:
                found.set()
                return

    threading.Thread(target=reader, daemon=True).start()
    if not found.wait(timeout_s):
        proc.kill()
        pytest.fail(f"no {text!r} within {timeout_s} s; stderr: {''.join(lines)[-2000:]}")
    return lines


@pytest.mark.parametrize(
    ("sig", "rc"), [(signal.SIGTERM, 0), (signal.SIGINT, 130)], ids=["SIGTERM", "SIGINT"]
)
def test_intent_cli_stops_while_it_waits_for_the_server(
    tmp_path: Path, synthetic_classifier: MultiSDMClassifier, sig: signal.Signals, rc: int
) -> None:
    proc, endpoint = _intent_cli(tmp_path, synthetic_classifier)
    try:
        lines = _read_until(proc, "waiting for robot server", 60.0)
        assert endpoint in lines[-1] and "'pa10'" in lines[-1]
        time.sleep(1.0)  # inside start(): the 5 s wait for the server's info
        proc.send_signal(sig)
        assert proc.wait(timeout=10.0) == rc  # it used to hang forever here
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_intent_cli_says_it_still_waits_for_the_server(
    tmp_path: Path, synthetic_classifier: MultiSDMClassifier
) -> None:
    proc, endpoint = _intent_cli(tmp_path, synthetic_classifier)
    try:
        _read_until(proc, "intention service up", 60.0)
        lines = _read_until(proc, "still no state from robot 'pa10'", 30.0)
        assert endpoint in lines[-1]
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10.0) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_server_that_comes_up_later_gives_its_info(
    endpoint: str, tmp_path: Path, synthetic_classifier: MultiSDMClassifier
) -> None:
    server_bus, other = BusConfig(listen=(endpoint,)), BusConfig(connect=(endpoint,))
    svc_cfg = IntentConfig(bus=other, memory=tmp_path / "m.tsdm", demos=tmp_path / "demos")
    with IntentService(svc_cfg, classifier=synthetic_classifier) as svc:  # no server: 5 s wait
        assert not svc._have_info and svc.completion is not None and svc.completion.scene is None
        with RobotServer(ServerConfig(bus=server_bus)):
            deadline = time.monotonic() + 20.0
            while not (svc._have_info and svc.link.state() is not None):
                assert time.monotonic() < deadline, "the service never got the server's info"
                time.sleep(0.2)
            assert svc.completion.scene is not None
