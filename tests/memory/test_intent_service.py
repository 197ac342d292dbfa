"""The live intention service over loopback Zenoh: estimates, queries, offer, accept, complete.

A lockstep robot server, the service and a scripted operator each have their own session on a
fresh 127.0.0.1 port. The classifier is trained on synthetic joint-space demonstrations that go
from the robot's home pose to IK solutions of the scene's touch points.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from conftest import free_port

from telesdm.kinematics import DampedLeastSquaresIK, RobotModel
from telesdm.memory.classifier import MultiSDMClassifier
from telesdm.memory.intent_synthetic import make_tasks
from telesdm.memory.service import IntentConfig, IntentService
from telesdm.server.app import RobotServer, ServerConfig
from telesdm.server.bus import open_session
from telesdm.server.link import RobotLink
from telesdm.server.protocol import (
    AssistReply,
    AssistRequest,
    IntentEstimate,
    Keys,
    decode,
    encode,
    now_ns,
)
from telesdm.server.scene import Scene


def _goals(scene: Scene, model: RobotModel) -> np.ndarray:
    ik = DampedLeastSquaresIK(model)
    goals = []
    for task in scene.tasks:
        _, direction = scene.touch_point(task.name)
        obj = scene.object(task.object)
        target = np.asarray(obj.center) - (obj.radius - 0.01) * direction
        res = ik.solve(target, q_init=model.q_home)
        assert res.converged
        goals.append(res.q)
    return np.asarray(goals)


@pytest.fixture(scope="module")
def trained() -> tuple[MultiSDMClassifier, np.ndarray, list[str], np.ndarray]:
    scene, model = Scene.load(), RobotModel.pa10()
    goals = _goals(scene, model)
    X, y = make_tasks(8, len(goals), 6, seed=0, goals=goals, home=model.q_home)
    names = scene.task_names
    labels = [names[int(v.split("_")[1])] for v in y]
    clf = MultiSDMClassifier(seed=0).fit(X, labels)
    return clf, goals, names, model.q_home


@pytest.mark.parametrize("ending", ["complete", "takeover"])
def test_service_estimates_offer_and_completes(bus_pair, tmp_path, trained, ending: str) -> None:
    clf, goals, names, q_home = trained
    listen, connect = bus_pair
    keys = Keys(listen.robot)
    # Peers do not route for each other: the operator connects to the server and the service.
    svc_ep = f"tcp/127.0.0.1:{free_port()}"
    svc_bus = connect.with_endpoints(listen=(svc_ep,))
    op_bus = connect.with_endpoints(connect=(*connect.connect, svc_ep))
    task = "bottom_object"
    Xt, _ = make_tasks(1, len(goals), 6, seed=11, goals=goals, home=q_home)
    trigger = Xt[names.index(task)]
    server_cfg = ServerConfig(bus=listen, lockstep=True, rate_hz=50.0, watchdog_ms=1e6)
    svc_cfg = IntentConfig(
        bus=svc_bus,
        memory=tmp_path / "memory.tsdm",
        demos=tmp_path / "demos",
        publish_hz=20.0,
        speed_scale=0.3 if ending == "complete" else 0.05,  # a slow completion to interrupt
    )
    estimates: list[IntentEstimate] = []
    statuses: list[AssistReply] = []
    got_done = threading.Event()

    def on_status(sample) -> None:
        rep = decode(sample.payload.to_bytes(), AssistReply)
        statuses.append(rep)
        if rep.state in ("done", "failed", "cancelled"):
            got_done.set()

    with (
        RobotServer(server_cfg) as server,
        IntentService(svc_cfg, classifier=clf) as svc,
        open_session(op_bus) as op_session,
    ):
        server.start()
        sub = op_session.declare_subscriber(
            keys.intent, lambda s: estimates.append(decode(s.payload.to_bytes(), IntentEstimate))
        )
        status_sub = op_session.declare_subscriber(keys.assist_status, on_status)
        with RobotLink(op_session, robot=listen.robot, client_id="op-test") as link:
            assert link.wait_for_server(5.0)
            assert link.acquire(duration_ms=5000).granted
            # Drive the scripted motion until the service offers the right task.
            offered_at = None
            for i, q in enumerate(trigger):
                link.step(q, timeout_s=2.0)
                if i % 5 == 0:
                    time.sleep(0.06)  # let a few estimates (20 Hz) go out
                    last = estimates[-1] if estimates else None
                    if last is not None and last.offer and last.label == task:
                        offered_at = i / len(trigger)
                        break
            assert estimates, "no estimate arrived by subscription"
            assert offered_at is not None and offered_at < 0.9, [
                (e.label, e.confidence) for e in estimates[-3:]
            ]
            e = estimates[-1]
            assert e.classes == names and abs(float(e.proba.sum()) - 1.0) < 1e-4
            # Query the current estimate and the history.
            replies = op_session.get(f"{keys.intent_query}?history=5", timeout=2.0)
            got = [decode(r.ok.payload.to_bytes(), IntentEstimate) for r in replies if r.ok]
            assert 1 <= len(got) <= 5 and got[-1].label == task
            # Accept: the operator's client gives the lease up, the service takes it.
            link.release()
            req = AssistRequest(
                robot=listen.robot,
                seq=1,
                stamp_ns=now_ns(),
                client="op-test",
                action="accept",
                task=task,
            )
            rep = [
                decode(r.ok.payload.to_bytes(), AssistReply)
                for r in op_session.get(keys.assist, payload=encode(req), timeout=3.0)
                if r.ok
            ]
            assert rep and rep[0].state == "running", rep
            if ending == "takeover":
                # The operator moves the stylus: its client's (refused) targets move away.
                for k in range(5):
                    link.send(trigger[-1] + 0.05 * (k + 1))
                    time.sleep(0.02)
                assert got_done.wait(30.0), [s.state for s in statuses]
                final = statuses[-1]
                assert final.state == "cancelled" and "took over" in final.detail, final
                deadline = time.monotonic() + 3.0
                while svc.link.holds_lease and time.monotonic() < deadline:
                    time.sleep(0.05)
                assert not svc.link.holds_lease  # control handed back
                assert link.acquire(duration_ms=2000).granted  # the operator can take it
                return
            assert got_done.wait(30.0), [s.state for s in statuses]
            final = statuses[-1]
            assert final.state == "done", final
            assert final.task == task
            assert final.success, final.detail
            st = link.state()
            assert st is not None
            assert np.max(np.abs(st.q - trigger[-1])) < 0.2  # ended near the task's goal
            assert not svc.link.holds_lease  # control handed back
        sub.undeclare()
        status_sub.undeclare()
    assert (tmp_path / "memory.tsdm").exists()  # the confirmed trajectory was learnt and saved
