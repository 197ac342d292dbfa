"""The teleop loop against a real robot server (in-process, lockstep or real time)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from telesdm.client.devices import (
    BUTTON_ENABLE,
    DeviceError,
    StylusDevice,
    StylusSample,
    make_device,
)
from telesdm.client.devices.browser import BrowserStylus, browser_mapping_config
from telesdm.client.devices.scripted import ScriptedConfig, ScriptedDevice
from telesdm.client.teleop import TeleopConfig, TeleopLoop
from telesdm.errors import ConfigError
from telesdm.kinematics import StylusMapping
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from telesdm.recording import move_to, record_run
from tests.support import free_port
from tests.support.client import FakeAssist, ListDevice, robot, sample


def _browser_loop(link: RobotLink, dev: StylusDevice, **cfg: object) -> TeleopLoop:
    mcfg = browser_mapping_config()
    return TeleopLoop(
        link, dev, config=TeleopConfig(**cfg), mapping_factory=lambda: StylusMapping(mcfg)
    )  # type: ignore[arg-type]


def test_scripted_operators_touch_every_task_from_its_side() -> None:
    scene = Scene.load()
    # No age check (as `telesdm record`): at load a command can arrive late and be refused as
    # stale, and the lockstep step then waits in vain; ages are not what is tested here.
    with (
        robot(lockstep=True, watchdog_ms=1e6, max_command_age_ms=0) as (session, _server),
        RobotLink(session) as link,
    ):
        loop = TeleopLoop(link, ScriptedDevice(ScriptedConfig()))
        loop.begin()
        home = np.asarray(link.info().q_home, float)
        runs = [(t, "skilled", "A") for t in scene.task_names] + [
            ("middle_object_1b", "unskilled", "B"),
            ("bottom_object", "unskilled", "E"),
        ]
        for task, skill, op in runs:
            move_to(loop, home)
            traj = record_run(loop, scene, task, skill, op, seed=1, rate_hz=10.0)
            assert traj.success, (task, skill, set(zip(traj.touched, traj.side, strict=True)))
            assert (
                traj.touched[-1] == scene.task(task).object
                and traj.side[-1] == scene.task(task).side
            )
            assert np.allclose(np.diff(traj.t), 0.1, atol=1e-9)
        assert loop.stats.counters.get("ik_rejected", 0) == 0
        assert np.median(loop.stats.ik_ms) < 5.0


def test_nan_sample_is_ignored_with_its_reason() -> None:
    with robot(lockstep=True) as (session, _s), RobotLink(session) as link:
        bad = sample([np.nan, 0.0, 0.0])
        dev = ListDevice([sample([0.0, 0.0, 0.0]), bad, sample([0.001, 0.0, 0.0])])
        loop = TeleopLoop(link, dev)
        loop.begin()
        assert loop.tick(lockstep=True) is not None
        sent = loop.stats.counters["sent"]
        q_before = loop.q_cmd.copy()  # type: ignore[union-attr]
        assert loop.tick(lockstep=True) is None
        assert loop.stats.counters["sent"] == sent and loop.stats.counters["invalid_sample"] == 1
        assert "not finite" in loop.stats.last_invalid
        assert np.array_equal(loop.q_cmd, q_before)
        assert loop.tick(lockstep=True) is not None  # the next good sample is used again


def test_unreachable_target_keeps_the_last_good_command() -> None:
    with robot(lockstep=True) as (session, _s), RobotLink(session) as link:
        dev = BrowserStylus()
        loop = _browser_loop(link, dev)
        loop.begin()
        st = link.state()
        assert st is not None
        tool = np.asarray(st.tool_pos, float)
        dev.set_pose(tool + np.array([0.0, 0.0, 0.02]), st.tool_quat)
        loop.tick(lockstep=True)
        good = loop.q_cmd.copy()  # type: ignore[union-attr]
        dev.set_pose(tool + np.array([3.0, 0.0, 0.0]), st.tool_quat)  # 3 m away: out of reach
        loop.tick(lockstep=True)
        assert loop.stats.counters.get("ik_rejected", 0) >= 1
        assert np.array_equal(loop.q_cmd, good)
        st2 = link.step(good)
        assert np.allclose(st2.q_cmd, good, atol=1e-5)


def test_deadman_and_a_stopped_device_let_the_watchdog_hold() -> None:
    with robot(lockstep=False, watchdog_ms=200) as (session, _s), RobotLink(session) as link:
        dev = BrowserStylus(make_device("browser", stale_s=1.0).config)
        loop = _browser_loop(link, dev)
        st = link.wait_state(timeout_s=5)
        assert st is not None
        dev.set_pose(np.asarray(st.tool_pos), np.asarray(st.tool_quat))
        loop.start()
        try:
            time.sleep(0.3)
            assert link.state().mode == "teleop"  # type: ignore[union-attr]
            assert loop.stats.latency_ms, "no command -> state latency measured"
            assert loop.stats.latency_p50_ms() < 50.0
            dev.set_pose(np.asarray(st.tool_pos), np.asarray(st.tool_quat))
            dev.set_enabled(False)  # let go of the deadman button
            time.sleep(0.5)
            assert link.state().mode == "hold"  # type: ignore[union-attr]
            assert loop.stats.counters["deadman"] > 0
            dev.set_enabled(True)
            dev.set_pose(np.asarray(st.tool_pos), np.asarray(st.tool_quat))
            time.sleep(0.15)
            assert link.state().mode == "teleop"  # type: ignore[union-attr]
            time.sleep(1.4)  # no gizmo update for stale_s: the device stopped
            assert loop.device_stopped and link.state().mode == "hold"  # type: ignore[union-attr]
        finally:
            loop.stop()


def test_force_feedback_reaches_the_device_clamped() -> None:
    with robot(lockstep=True) as (session, _s), RobotLink(session) as link:
        dev = make_device("fake-haptic", fake_amplitude_m=0.05)
        loop = TeleopLoop(link, dev)
        loop.begin()
        forces = []
        for _ in range(150):
            loop.tick(lockstep=True)
            forces.append(np.linalg.norm(dev.last_force))
        assert max(forces) > 0.0 and max(forces) <= 7.9 + 1e-9


def test_a_second_controller_only_watches() -> None:
    with (
        robot(lockstep=True) as (session, _s),
        RobotLink(session, client_id="op-1") as l1,
        RobotLink(session, client_id="op-2") as l2,
    ):
        TeleopLoop(l1, ListDevice([])).begin()
        dev = ListDevice([sample([0.0, 0.0, 0.0]), sample([0.001, 0, 0])])
        loop2 = TeleopLoop(l2, dev)
        loop2.begin()
        loop2.tick(lockstep=True)
        loop2.tick(lockstep=True)
        assert loop2.stats.counters.get("sent", 0) == 0 and loop2.stats.counters["no_lease"] >= 1
        assert l2.state().controller == "op-1"  # type: ignore[union-attr]


def test_reconnects_after_a_server_restart() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    server_bus = BusConfig(listen=(endpoint,))
    with (
        open_session(BusConfig(connect=(endpoint,))) as session,
        RobotLink(session, client_id="op-r") as link,
    ):
        dev = BrowserStylus()
        loop = _browser_loop(link, dev)
        with robot(lockstep=False, bus=server_bus):
            st = link.wait_state(timeout_s=10)
            assert st is not None
            dev.set_pose(np.asarray(st.tool_pos), np.asarray(st.tool_quat))
            loop.start()
            time.sleep(0.3)
            assert link.state().controller == "op-r"  # type: ignore[union-attr]
        time.sleep(0.8)
        assert not loop.stats.connected
        try:
            with robot(lockstep=False, bus=server_bus):
                deadline = time.monotonic() + 15
                while time.monotonic() < deadline:
                    s = link.state()
                    if (
                        s is not None
                        and s.controller == "op-r"
                        and loop.stats.counters.get("reconnects")
                    ):
                        break
                    time.sleep(0.1)
                s = link.state()
                assert s is not None and s.controller == "op-r", s
                assert loop.stats.counters.get("reconnects", 0) >= 1 and loop.stats.connected
        finally:
            loop.stop()


@pytest.mark.parametrize("buttons", [0])
def test_nothing_is_sent_without_the_enable_button(buttons: int) -> None:
    with robot(lockstep=True) as (session, _s), RobotLink(session) as link:
        dev = ListDevice(
            [sample([0.0, 0.0, 0.0], buttons=buttons)] * 3
            + [sample([0, 0, 0], buttons=BUTTON_ENABLE)]
        )
        loop = TeleopLoop(link, dev)
        loop.begin()
        for _ in range(3):
            assert loop.tick(lockstep=True) is None
        assert loop.stats.counters.get("sent", 0) == 0 and loop.stats.counters["deadman"] == 3
        assert loop.tick(lockstep=True) is not None


def test_moving_the_stylus_cancels_the_assistance_and_takes_the_lease_back() -> None:
    with (
        robot(lockstep=False) as (session, _s),
        FakeAssist(session, accepted_by="op-t") as assist,  # op-t accepted, then restarted
        RobotLink(session, client_id="op-t") as link,
    ):
        assert assist.take_lease()  # a completion runs
        dev = BrowserStylus()
        loop = _browser_loop(link, dev)
        st = link.wait_state(timeout_s=5)
        assert st is not None
        tool, quat = np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float)
        dev.set_pose(tool, quat)
        try:
            loop.begin()
            assert not link.holds_lease  # refused: the loop watches
            for _ in range(20):  # a still stylus does not take over
                loop.tick()
                time.sleep(0.01)
            assert not assist.requests and assist.holder.holds_lease
            assert loop.stats.counters.get("sent", 0) == 0
            dev.set_pose(tool + np.array([0.0, 0.0, 0.02]), quat)  # 2 cm > takeover_m
            deadline = time.monotonic() + 5
            while not link.holds_lease and time.monotonic() < deadline:
                loop.tick()
                time.sleep(0.01)
            assert link.holds_lease, "the loop did not take the lease back"
            assert assist.requests and {r.action for r in assist.requests} == {"cancel"}
            assert all(r.client == "op-t" for r in assist.requests)
            seqs = [r.seq for r in assist.requests]
            assert seqs == sorted(set(seqs))  # one IntentClient numbers the requests
            assert loop.stats.counters["takeovers"] == 1 and not assist.holder.holds_lease
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                loop.tick()
                s = link.state()
                if s is not None and s.controller == "op-t" and s.mode == "teleop":
                    break
                time.sleep(0.01)
            assert s is not None and (s.controller, s.mode) == ("op-t", "teleop")
        finally:
            loop.stop()


def test_a_still_gizmo_stops_the_commands_but_keeps_the_lease() -> None:
    """Default stale_s: the gizmo stops sending -> the watchdog holds; no lease flapping."""
    with robot(lockstep=False, watchdog_ms=200) as (session, _s), RobotLink(session) as link:
        dev = BrowserStylus()  # default BrowserConfig: stale after 1 s
        loop = _browser_loop(link, dev)
        st = link.wait_state(timeout_s=5)
        assert st is not None
        tool, quat = np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float)
        dev.set_pose(tool, quat)
        loop.start()
        try:
            for k in range(1, 6):  # drag 2.5 cm up
                dev.set_pose(tool + np.array([0.0, 0.0, 0.005 * k]), quat)
                time.sleep(0.05)
            time.sleep(0.3)
            assert link.state().mode == "teleop"  # type: ignore[union-attr]
            time.sleep(1.2)  # the tab stopped dragging: stale
            held = link.state()
            assert held is not None and held.mode == "hold" and loop.device_stopped
            sent = loop.stats.counters["sent"]
            time.sleep(0.5)
            now = link.state()
            assert now is not None and now.mode == "hold"
            assert loop.stats.counters["sent"] == sent  # no old target re-sent
            assert np.allclose(now.tool_pos, held.tool_pos, atol=1e-3)  # the arm stays
            assert link.holds_lease and now.controller == link.client_id
            assert loop.stats.counters.get("no_lease", 0) == 0
            assert loop.stats.counters.get("takeovers", 0) == 0
            # The next drag resumes from the gizmo's pose without a jump.
            dev.set_pose(tool + np.array([0.0, 0.0, 0.03]), quat)
            time.sleep(0.3)
            s = link.state()
            assert s is not None and s.mode == "teleop"
            assert abs(s.tool_pos[2] - (tool[2] + 0.03)) < 0.01
        finally:
            loop.stop()


def test_latency_counts_only_states_of_this_clients_commands() -> None:
    with robot(lockstep=True) as (session, _s), RobotLink(session, client_id="op-l") as link:
        loop = TeleopLoop(link, ListDevice([]))
        loop.begin()
        st = link.state()
        assert st is not None
        q = np.asarray(st.q, float)
        loop._send(q, lockstep=False)  # one command in flight, seq = link's last
        seq = loop._latency.last_sent
        other = dataclasses.replace(st, controller="someone-else", cmd_seq=seq)
        loop._on_state(other)  # the same cmd_seq from another client's commands
        assert not loop.stats.latency_ms
        loop._on_state(dataclasses.replace(st, controller="op-l", cmd_seq=seq))
        assert len(loop.stats.latency_ms) == 1
        loop._on_state(dataclasses.replace(st, controller="op-l", cmd_seq=seq))
        assert len(loop.stats.latency_ms) == 1  # counted once
        loop.stop()


def _force_after(loop: TeleopLoop, dev: ListDevice) -> float:
    loop.tick(lockstep=True)
    return float(np.linalg.norm(dev.last_force))


def test_the_force_is_zeroed_whenever_the_arm_does_not_follow() -> None:
    """Deadman up, clutch, an invalid sample, an IK rejection, no sample, no lease: 0 N."""
    enable, clutch = BUTTON_ENABLE, BUTTON_ENABLE | 2
    jump = [0.05, 0.0, 0.0]  # 5 cm of stylus: a large commanded - actual error
    with robot(lockstep=True) as (session, _s), RobotLink(session, client_id="op-f") as link:
        cases = {
            "deadman": sample(jump, buttons=0),
            "clutch": sample([0.06, 0.0, 0.0], buttons=clutch),
            "invalid": sample([np.nan, 0.0, 0.0]),
            "ik_rejected": sample([3.0, 0.0, 0.0]),  # 3 m: out of reach
            "no_sample": None,
        }
        for name, stop in cases.items():  # each: anchor, jump (a force), then the case
            dev = ListDevice([sample([0.0, 0.0, 0.0]), sample(jump, buttons=enable), stop])
            # The browser's mapping does not clamp to a workspace: 3 m stays out of reach.
            loop = _browser_loop(link, dev)
            loop.begin()
            try:
                loop.tick(lockstep=True)  # anchors
                assert _force_after(loop, dev) > 1.0, name  # the jump pushes back
                assert _force_after(loop, dev) == 0.0, name
                assert np.array_equal(dev.forces[-1], np.zeros(3)) and not loop.force.any()
            finally:
                loop.stop()
        # The lease goes (the assistance or another operator takes it): 0 N too.
        dev = ListDevice([sample([0.0, 0.0, 0.0]), sample(jump), sample([0.051, 0.0, 0.0])])
        loop = TeleopLoop(link, dev)
        loop.begin()
        try:
            loop.tick(lockstep=True)
            assert _force_after(loop, dev) > 1.0
            link.release()
            assert _force_after(loop, dev) == 0.0 and loop.stats.counters["no_lease"] == 1
        finally:
            loop.stop()


class _FailingDevice(ListDevice):
    """Reads a still stylus, then fails as a haptic driver can."""

    def _read(self) -> StylusSample | None:
        if self.i >= 20:
            raise DeviceError("list", "the driver went away")
        self.i += 1
        return sample([0.0005 * self.i, 0.0, 0.0])


def test_a_dying_loop_releases_the_lease_and_zeroes_the_force() -> None:
    with (
        robot(lockstep=False) as (session, _s),
        RobotLink(session, client_id="op-d") as link,
        RobotLink(session, client_id="op-next") as other,
    ):
        dev = _FailingDevice([])
        loop = TeleopLoop(link, dev)
        dev.last_force = np.array([3.0, 0.0, 0.0])  # as if a force were rendered
        loop.start()
        try:
            deadline = time.monotonic() + 5
            while loop.running and time.monotonic() < deadline:
                time.sleep(0.02)
            assert not loop.running
            assert isinstance(loop.error, DeviceError) and "went away" in str(loop.error)
            assert not link.holds_lease and not loop.stats.connected
            assert not dev.last_force.any() and np.array_equal(dev.forces[-1], np.zeros(3))
            assert other.acquire(timeout_s=2.0).granted  # another client may drive now
        finally:
            loop.stop()


@pytest.mark.parametrize(
    "bad",
    [
        {"force_gain_n_per_m": -1.0},
        {"max_force_n": -1.0},
        {"takeover_m": -0.01},
        {"takeover_m": 0.0},
        {"takeover_retry_s": 0.0},
        {"lease_ms": 0},
        {"reconnect_gap_s": 0.0},
        {"step_timeout_s": float("nan")},
        {"rate_hz": 0.0},
    ],
)
def test_bad_teleop_settings_are_refused(bad: dict[str, float]) -> None:
    (name,) = bad
    with pytest.raises(ConfigError, match=name):
        TeleopConfig(**bad)  # type: ignore[arg-type]


def _drive_then_accept(
    op1: TeleopLoop, dev1: BrowserStylus, assist: FakeAssist, tool: np.ndarray, quat: np.ndarray
) -> None:
    """Operator 1 drives a little, then its completion (the assistance) takes the lease."""
    for k in range(1, 6):
        dev1.set_pose(tool + np.array([0.0, 0.0, 0.002 * k]), quat)
        op1.tick()
        time.sleep(0.02)
    assert op1.link.holds_lease
    op1.yield_lease()  # Accept: the service takes over
    assert assist.take_lease()
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline:  # the completion streams: mode "assist"
        st = op1.link.state()
        if st is not None and st.mode == "assist":
            break
        time.sleep(0.02)


def test_a_watching_second_operator_never_cancels_the_first_ones_assistance() -> None:
    with (
        robot(lockstep=False) as (session, _s),
        FakeAssist(session) as assist,
        RobotLink(session, client_id="op-1") as l1,
        RobotLink(session, client_id="op-2") as l2,
    ):
        st = l1.wait_state(timeout_s=5)
        assert st is not None
        tool, quat = np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float)
        dev1, dev2 = BrowserStylus(), BrowserStylus()
        dev1.set_pose(tool, quat)
        dev2.set_pose(tool, quat)
        op1, op2 = _browser_loop(l1, dev1), _browser_loop(l2, dev2)
        op1.begin()
        op2.begin()  # refused: op-1 drives, op-2 watches
        try:
            assert l1.holds_lease and not l2.holds_lease
            _drive_then_accept(op1, dev1, assist, tool, quat)
            for k in range(40):  # operator 2 moves its stylus 8 cm
                dev2.set_pose(tool + np.array([0.002 * k, 0.0, 0.0]), quat)
                op1.tick()  # operator 1 holds still
                op2.tick()
                time.sleep(0.01)
            assert not assist.cancels, [r.client for r in assist.cancels]
            assert assist.holder.holds_lease and not l2.holds_lease
            assert op2.stats.counters.get("takeover_tries", 0) == 0
            # Operator 1 moves: its assistance, its take-over.
            dev1.set_pose(tool + np.array([0.0, 0.03, 0.0]), quat)
            deadline = time.monotonic() + 5
            while not l1.holds_lease and time.monotonic() < deadline:
                op1.tick()
                time.sleep(0.01)
            assert l1.holds_lease and {r.client for r in assist.cancels} == {"op-1"}
        finally:
            op2.stop()
            op1.stop()


def test_an_operator_who_joins_during_an_assistance_takes_back_only_its_own() -> None:
    """A loop that starts while a completion runs has seen nobody drive: it asks the service
    who accepted; another client's completion is left alone, its own client's is taken back."""
    for accepted_by, expect_cancel in (("op-1", False), ("op-late", True)):
        with (
            robot(lockstep=False) as (session, _s),
            FakeAssist(session, accepted_by=accepted_by) as assist,
            RobotLink(session, client_id="op-late") as link,
        ):
            assert assist.take_lease()  # a completion runs, accepted by `accepted_by`
            st = link.wait_state(timeout_s=5)
            assert st is not None
            tool, quat = np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float)
            dev = BrowserStylus()
            dev.set_pose(tool, quat)
            loop = _browser_loop(link, dev)
            loop.begin()  # refused: the assistance holds the lease
            try:
                for _ in range(30):  # wait until the holder is seen in mode assist
                    loop.tick()
                    time.sleep(0.01)
                for k in range(60):  # then move the stylus 6 cm
                    dev.set_pose(tool + np.array([0.001 * k, 0.0, 0.0]), quat)
                    loop.tick()
                    time.sleep(0.01)
                assert bool(assist.cancels) is expect_cancel, (accepted_by, assist.requests)
                assert len(assist.status_requests) == 1  # asked once for this assistance
            finally:
                loop.stop()


def test_take_over_attempts_are_rate_limited() -> None:
    """A completion that ignores ``cancel``: the loop retries every ``takeover_retry_s``."""
    with (
        robot(lockstep=False) as (session, _s),
        FakeAssist(session, obey_cancel=False) as assist,
        RobotLink(session, client_id="op-r") as link,
    ):
        st = link.wait_state(timeout_s=5)
        assert st is not None
        tool, quat = np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float)
        dev = BrowserStylus()
        dev.set_pose(tool, quat)
        loop = _browser_loop(link, dev, takeover_retry_s=0.25)
        loop.begin()
        try:
            _drive_then_accept(loop, dev, assist, tool, quat)
            for _ in range(5):
                loop.tick()
                time.sleep(0.01)
            dev.set_pose(tool + np.array([0.0, 0.03, 0.0]), quat)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.0:  # 100 Hz for 1 s
                loop.tick()
                time.sleep(0.01)
            n = len(assist.cancels)
            assert 2 <= n <= 5, n
            assert loop.stats.counters["takeover_tries"] == n and not link.holds_lease
        finally:
            loop.stop()
