"""The intention service when a completion breaks: it must give the arm back and say why.

A memory whose completion raises (a corrupt or incompatible memory) must not leave the service
holding the control lease or claiming a completion is still running: the operator gets a
``failed`` status naming the error and can take the lease again at once.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from telesdm.kinematics import DampedLeastSquaresIK, RobotModel
from telesdm.memory.classifier import MultiSDMClassifier
from telesdm.memory.intent_client import IntentClient
from telesdm.memory.intent_synthetic import make_tasks
from telesdm.memory.service import IntentConfig, IntentService
from telesdm.server.app import RobotServer, ServerConfig
from telesdm.server.bus import BusConfig, open_session
from telesdm.server.link import RobotLink
from telesdm.server.scene import Scene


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
