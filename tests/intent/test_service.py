"""The live intention service over loopback Zenoh: estimates, queries, offer, accept, complete.

A lockstep robot server, the service and a scripted operator each have their own session on a
fresh 127.0.0.1 port. The classifier is trained on synthetic joint-space demonstrations that go
from the robot's home pose to IK solutions of the scene's touch points.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from telesdm.experiments.synthetic import make_tasks
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.intent.service import IntentService
from telesdm.kinematics import DampedLeastSquaresIK, RobotModel
from telesdm.protocol import (
    AssistReply,
    AssistRequest,
    IntentEstimate,
    JointCommand,
    Keys,
    decode,
    encode,
    now_ns,
)
from telesdm.protocol.bus import open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer
from tests.support import free_port

TASK = "bottom_object"
OPERATOR = "op-test"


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
def trained() -> tuple[MultiSDMClassifier, np.ndarray]:
    """The classifier and the operator's (unseen) trajectory of ``TASK``."""
    scene, model = Scene.load(), RobotModel.pa10()
    goals = _goals(scene, model)
    X, y = make_tasks(8, len(goals), 6, seed=0, goals=goals, home=model.q_home)
    names = scene.task_names
    labels = [names[int(v.split("_")[1])] for v in y]
    clf = MultiSDMClassifier(seed=0).fit(X, labels)
    Xt, _ = make_tasks(1, len(goals), 6, seed=11, goals=goals, home=model.q_home)
    return clf, Xt[names.index(TASK)]


@dataclass
class Rig:
    """A server, the service and the operator's session and link, with what they published."""

    server: RobotServer
    svc: IntentService
    session: Any
    link: RobotLink
    keys: Keys
    estimates: list[IntentEstimate] = field(default_factory=list)
    statuses: list[AssistReply] = field(default_factory=list)
    service_targets: list[np.ndarray] = field(default_factory=list)
    ended: threading.Event = field(default_factory=threading.Event)

    def on_status(self, sample: Any) -> None:
        rep = decode(sample.payload.to_bytes(), AssistReply)
        self.statuses.append(rep)
        if rep.state in ("done", "failed", "cancelled"):
            self.ended.set()

    def on_command(self, sample: Any) -> None:
        cmd = decode(sample.payload.to_bytes(), JointCommand)
        if cmd.client == self.svc.link.client_id:
            self.service_targets.append(np.asarray(cmd.q, dtype=float))

    def final(self, timeout_s: float = 30.0) -> AssistReply:
        assert self.ended.wait(timeout_s), [s.state for s in self.statuses]
        return self.statuses[-1]


@contextmanager
def _rig(bus_pair: Any, tmp_path: Any, clf: MultiSDMClassifier, **svc: Any) -> Iterator[Rig]:
    listen, connect = bus_pair
    # Peers do not route for each other: the operator connects to the server and the service.
    svc_ep = f"tcp/127.0.0.1:{free_port()}"
    svc_bus = connect.with_endpoints(listen=(svc_ep,))
    op_bus = connect.with_endpoints(connect=(*connect.connect, svc_ep))
    server_cfg = ServerConfig(bus=listen, lockstep=True, rate_hz=50.0, watchdog_ms=1e6)
    svc_cfg = IntentConfig(
        bus=svc_bus, memory=tmp_path / "memory.tsdm", demos=tmp_path / "demos", **svc
    )
    keys = Keys(listen.robot)
    with (
        RobotServer(server_cfg) as server,
        IntentService(svc_cfg, classifier=clf) as service,
        open_session(op_bus) as session,
        RobotLink(session, robot=listen.robot, client_id=OPERATOR) as link,
    ):
        server.start()
        rig = Rig(server, service, session, link, keys)
        subs = [
            session.declare_subscriber(
                keys.intent,
                lambda s: rig.estimates.append(decode(s.payload.to_bytes(), IntentEstimate)),
            ),
            session.declare_subscriber(keys.assist_status, rig.on_status),
            session.declare_subscriber(keys.command, rig.on_command),
        ]
        try:
            assert link.wait_for_server(5.0)
            assert link.acquire(duration_ms=5000).granted
            yield rig
        finally:
            for sub in subs:
                sub.undeclare()


def _drive_until_offered(rig: Rig, trigger: np.ndarray) -> float:
    """Drive the scripted motion until the service offers ``TASK``; the share driven."""
    for i, q in enumerate(trigger):
        rig.link.step(q, timeout_s=2.0)
        if i % 5 == 0:
            time.sleep(0.06)  # let a few estimates (20 Hz) go out
            last = rig.estimates[-1] if rig.estimates else None
            if last is not None and last.offer and last.label == TASK:
                return i / len(trigger)
    raise AssertionError([(e.label, e.confidence, e.reason) for e in rig.estimates[-3:]])


def _ask(rig: Rig, action: str, seq: int, task: str = "") -> AssistReply:
    req = AssistRequest(
        robot=rig.keys.robot, seq=seq, stamp_ns=now_ns(), client=OPERATOR, action=action, task=task
    )
    rep = [
        decode(r.ok.payload.to_bytes(), AssistReply)
        for r in rig.session.get(rig.keys.assist, payload=encode(req), timeout=3.0)
        if r.ok
    ]
    assert len(rep) == 1, rep
    return rep[0]


def _accept(rig: Rig) -> AssistReply:
    """Give the lease up and accept the offer, as the operator's client does; the run's state
    names who accepted it (what a late-joining operator's loop asks with ``status``)."""
    assert _ask(rig, "status", seq=1).state == "offered"
    rig.link.release()
    rep = _ask(rig, "accept", seq=2, task=TASK)
    assert rep.state == "running" and rep.client == OPERATOR, rep
    status = _ask(rig, "status", seq=3)
    assert (status.state, status.client) in (("running", OPERATOR), ("idle", "")), status
    return rep


def test_service_estimates_offer_and_completes(bus_pair, tmp_path, trained) -> None:
    clf, trigger = trained
    with _rig(bus_pair, tmp_path, clf, speed_scale=0.3) as rig:
        offered_at = _drive_until_offered(rig, trigger)
        assert offered_at < 0.9
        e = rig.estimates[-1]
        assert e.classes == list(clf.classes_) and abs(float(e.proba.sum()) - 1.0) < 1e-4
        # Query the current estimate and the history.
        replies = rig.session.get(f"{rig.keys.intent_query}?history=5", timeout=2.0)
        got = [decode(r.ok.payload.to_bytes(), IntentEstimate) for r in replies if r.ok]
        assert 1 <= len(got) <= 5 and got[-1].label == TASK
        _accept(rig)
        final = rig.final()
        assert final.state == "done", final
        assert final.task == TASK and final.client == OPERATOR
        assert final.success, final.detail
        st = rig.link.state()
        assert st is not None
        assert np.max(np.abs(st.q - trigger[-1])) < 0.2  # ended near the task's goal
        assert not rig.svc.link.holds_lease  # control handed back
        _check_streamed_path(rig, v_max=np.asarray(rig.link.info().v_max) * 0.3)
        _check_trajectory_fields(rig)
    assert (tmp_path / "memory.tsdm").exists()  # the confirmed trajectory was learnt and saved


def _check_trajectory_fields(rig: Rig) -> None:
    """Every estimate names its trajectory, its keyframe count and, when not decided, why;
    one motion is one trajectory whose count grows, and a new attempt is a new one."""
    driven = list(rig.estimates)
    assert {e.trajectory for e in driven} == {driven[0].trajectory} != {""}  # never home
    counts = [e.keyframes for e in driven]
    assert counts == sorted(counts) and counts[-1] > counts[0], counts
    assert all((e.reason == "") == e.decided for e in driven)
    assert {e.reason for e in driven if not e.decided} >= {"threshold"}
    assert any(e.decided for e in driven)
    n = len(rig.estimates)
    assert _ask(rig, "reset", seq=4).state == "idle"
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and rig.estimates[-1].trajectory == driven[0].trajectory:
        time.sleep(0.02)
    new = rig.estimates[-1]
    assert new.trajectory not in ("", driven[0].trajectory) and len(rig.estimates) > n
    assert new.trajectory.split("-")[0] == driven[0].trajectory.split("-")[0]  # this service's
    # Counted again from where the arm is (its state, taken once: the lockstep server only
    # repeats it), and not decided on one keyframe.
    assert new.keyframes <= 1 < counts[-1] and not new.decided and new.reason != "", new


def _check_streamed_path(rig: Rig, v_max: np.ndarray) -> None:
    """What the service sent is its plan: within the speed and acceleration limits from rest
    to rest, one target per period, ending at the memory's last keyframe."""
    plan = rig.svc.last_plan
    assert plan is not None and plan.task == TASK
    sent = np.asarray(rig.service_targets)
    n = len(plan.path)
    assert len(sent) >= n  # the path, then the last target held while the tool settles
    np.testing.assert_allclose(sent[:n], plan.path, atol=1e-6)  # float32 on the wire
    np.testing.assert_allclose(sent[-1], plan.keyframes[-1], atol=1e-6)
    vel = np.diff(np.vstack([plan.q_start, sent, sent[-1:]]), axis=0) / plan.dt_s
    acc = np.diff(np.vstack([np.zeros(6), vel]), axis=0) / plan.dt_s
    assert np.all(np.abs(vel) <= v_max + 1e-4), np.max(np.abs(vel) / v_max)
    a_max = rig.svc.cfg.accel_rad_s2
    assert np.max(np.abs(acc)) <= a_max + 1e-2, np.max(np.abs(acc))


def test_a_third_peers_commands_do_not_end_a_completion(bus_pair, tmp_path, trained) -> None:
    """Only the lease holder commands the arm; a peer publishing targets meanwhile (another
    client, a stale script) is refused by the server and does not stop the completion."""
    clf, trigger = trained
    lease_ms = 700  # not the default 2000: the service asks for what it is configured to
    with (
        _rig(bus_pair, tmp_path, clf, speed_scale=0.3, lease_ms=lease_ms) as rig,
        RobotLink(rig.session, robot=rig.keys.robot, client_id="peer-x") as peer,
    ):
        _drive_until_offered(rig, trigger)
        _accept(rig)
        while not rig.service_targets and not rig.ended.is_set():
            time.sleep(0.01)
        leases = rig.server.leases
        assert leases.holder == rig.svc.link.client_id
        assert 0 < leases.expires_ns - time.monotonic_ns() <= lease_ms * 1_000_000
        for k in range(10):  # far from the completion's path (0.05..0.5 rad away)
            peer.send(trigger[-1] + 0.05 * (k + 1))
            time.sleep(0.02)
        final = rig.final()
        st = rig.link.state()
        assert final.state == "done" and final.success, final
        assert st is not None and np.max(np.abs(st.q - trigger[-1])) < 0.2


def test_moving_the_stylus_takes_control_back(bus_pair, tmp_path, trained) -> None:
    """The operator's teleop loop cancels the completion when its stylus moves more than
    ``takeover_m`` and takes the lease back; the service reports ``cancelled``."""
    from telesdm.client.devices.browser import BrowserStylus, browser_mapping_config
    from telesdm.client.teleop import TeleopConfig, TeleopLoop
    from telesdm.kinematics import StylusMapping

    clf, trigger = trained
    with _rig(bus_pair, tmp_path, clf, speed_scale=0.05) as rig:  # a slow completion
        _drive_until_offered(rig, trigger)
        stylus = BrowserStylus()
        loop = TeleopLoop(
            rig.link,
            stylus,
            config=TeleopConfig(acquire_on_start=False),
            mapping_factory=lambda: StylusMapping(browser_mapping_config()),
        )
        _accept(rig)
        loop.begin()
        try:
            st = rig.link.state()
            assert st is not None
            tool, quat = np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float)
            stylus.set_pose(tool, quat)
            deadline = time.monotonic() + 5.0
            while not rig.service_targets and time.monotonic() < deadline:
                loop.tick()  # a still stylus watches
                time.sleep(0.01)
            assert rig.service_targets, "the completion did not start"
            for _ in range(10):
                loop.tick()
                time.sleep(0.01)
            assert rig.svc.link.holds_lease and not rig.link.holds_lease
            stylus.set_pose(tool + np.array([0.0, 0.0, 2 * loop.config.takeover_m]), quat)
            deadline = time.monotonic() + 5.0
            while not rig.link.holds_lease and time.monotonic() < deadline:
                loop.tick()
                time.sleep(0.01)
            assert rig.link.holds_lease, "the operator did not get the lease back"
            final = rig.final(5.0)
            assert final.state == "cancelled" and OPERATOR in final.detail, final
            assert loop.stats.counters["takeovers"] == 1
            assert not rig.svc.link.holds_lease  # control handed back
        finally:
            loop.stop()
