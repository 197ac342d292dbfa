"""Eq. 7.2 carried through the live service (Sect. 7.6): a motion like none of the learnt tasks
is flagged unknown, the operator names it (the viewer's ``learn`` request), the service learns
it as a new SDM (``partial_fit`` with a new label, into a copy it then swaps in), and the next
run of that motion is recognised as the new task.

Everything is real: a memory of four of the scene's five tasks trained on scripted runs recorded
through the pipeline, a lockstep robot server, the intention service, and scripted runs of the
fifth task (``middle_object_1a``, which the other four do not cover) driven through a teleop
loop, all on one in-process session.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from telesdm.client.devices.scripted import ScriptedConfig, ScriptedDevice
from telesdm.client.homing import move_to
from telesdm.client.teleop import TeleopConfig, TeleopLoop
from telesdm.client.viewer_control import ViewerIntent
from telesdm.intent.arm import load_demos
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.intent.learning import train
from telesdm.intent.service import IntentService
from telesdm.protocol import IntentEstimate
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from telesdm.recording import generate_dataset, record_run
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer

pytestmark = pytest.mark.slow

NEW = "middle_object_1a"  # left out of the memory: the motion the operator names
NAME = "left_front"  # what the operator calls it


@pytest.fixture(scope="module")
def four_tasks(tmp_path_factory: pytest.TempPathFactory) -> MultiSDMClassifier:
    """A memory of the four other tasks: three skilled and two unskilled runs of each."""
    out = tmp_path_factory.mktemp("four-tasks")
    tasks = [t for t in Scene.load().task_names if t != NEW]
    table = [("A", "skilled", 3), ("C", "unskilled", 2)]
    generate_dataset(out, table=table, tasks=tasks, seed=3, progress=False)
    return train(load_demos(out, ("joints",)), ("joints",))


@pytest.fixture
def rig(tmp_path: Path, four_tasks: MultiSDMClassifier) -> Iterator[tuple[TeleopLoop, Any, Any]]:
    """A lockstep server, the service and an operator's teleop loop on one session."""
    session = open_session(BusConfig())
    scfg = ServerConfig(lockstep=True, watchdog_ms=1e6, max_command_age_ms=0.0)
    cfg = IntentConfig(memory=tmp_path / "memory.tsdm", demos=tmp_path / "demos")
    try:
        with (
            RobotServer(scfg, session=session) as server,
            IntentService(cfg, session, classifier=four_tasks) as svc,
            RobotLink(session, client_id="operator-1") as link,
        ):
            server.start()
            loop = TeleopLoop(link, ScriptedDevice(ScriptedConfig()), config=TeleopConfig())
            loop.begin(timeout_s=10.0)
            yield loop, svc, session
            loop.stop()
    finally:
        session.close()


def _run(loop: TeleopLoop, svc: IntentService, seed: int) -> None:
    """A scripted run of ``NEW`` from home, through the loop; returns once the service has
    taken its last state (its states reach the service a little later)."""
    traj = record_run(loop, Scene.load(), NEW, "unskilled", "C", seed, rate_hz=100.0)
    assert traj.success
    _caught_up(loop, svc)


def _caught_up(loop: TeleopLoop, svc: IntentService) -> None:
    """Wait until the service's link has passed the operator's latest state: its callbacks run
    one after the other, so the service has tracked every state up to that one."""
    last = loop.link.state()
    assert last is not None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        st = svc.link.state()
        if st is not None and st.seq > last.seq:
            return
        time.sleep(0.05)
    raise AssertionError("the service did not catch up with the run")


def _home(loop: TeleopLoop, svc: IntentService) -> None:
    """Back home and at rest: the service starts a new trajectory (with its newest memory)."""
    q_home = np.asarray(loop.link.info().q_home, float)
    move_to(loop, q_home)
    for _ in range(30):  # a few states at rest at home
        loop.link.step(q_home, timeout_s=2.0)
    _caught_up(loop, svc)


def test_an_unknown_motion_named_by_the_operator_becomes_a_task_recognised_next_time(
    rig: tuple[TeleopLoop, Any, Any],
) -> None:
    loop, svc, session = rig
    assert NEW not in svc.clf.classes_
    estimates: list[IntentEstimate] = []
    with ViewerIntent(session, client_id="viewer-1") as viewer:
        viewer.on_estimate(estimates.append)
        _home(loop, svc)
        _run(loop, svc, seed=501)
        snap = svc.live.snapshot()
        flagged = snap.estimate.unknown or any(e.unknown for e in estimates)
        assert flagged, ("not flagged unknown", snap.label, snap.estimate.novelty)
        # (Whether the commit rule offers a task before the flag is the classifier's business.)

        rep = viewer.learn(NAME)  # what the viewer's "Learn as a new task" sends
        assert rep is not None and rep.state == "idle", rep
        assert rep.detail.startswith(f"learning a new task, {NAME!r}")
        deadline = time.monotonic() + 120
        while NAME not in svc.clf.classes_ and time.monotonic() < deadline:
            time.sleep(0.2)
        assert NAME in svc.clf.classes_, "not learnt"
        assert (svc.store.path).is_file()  # saved, with the new SDM

        _home(loop, svc)
        assert NAME in svc.live.snapshot().classes  # the new trajectory uses the new memory
        estimates.clear()
        _run(loop, svc, seed=502)
        snap = svc.live.snapshot()
    assert snap.label == NAME, (
        snap.label,
        dict(zip(snap.classes, snap.estimate.proba, strict=True)),
    )
    assert not snap.estimate.unknown
