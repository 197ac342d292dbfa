"""The viewer without a browser: one tab drives, the teach recorder, accept (no service, a
failing one, one that runs), a haptic device's loop, and teardown on failure."""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from telesdm.client import viewer_panel
from telesdm.client.devices import BUTTON_ENABLE, make_device
from telesdm.client.teleop import TeleopLoop
from telesdm.client.viewer import Viewer, ViewerConfig
from telesdm.client.viewer_scene import ToolTrail
from telesdm.errors import ConfigError, TelesdmError
from telesdm.intent.tracker import REASONS
from telesdm.protocol import Keys
from telesdm.protocol.dataset import load_dataset
from telesdm.protocol.robot_link import RobotLink
from tests.support import free_port
from tests.support.client import FakeAssist, robot


@dataclass
class _Target:
    position: np.ndarray
    wxyz: np.ndarray


@dataclass
class _Event:
    """What viser passes to the gizmo's on_update: the tab's id and the gizmo."""

    client_id: int
    target: _Target


def _wait(cond, timeout_s: float = 5.0) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_one_tab_drives_others_watch_and_teach_saves(tmp_path: Path) -> None:
    with robot(lockstep=False) as (session, _server):
        viewer = Viewer(session, ViewerConfig(port=free_port(), demo_dir=tmp_path))
        try:
            assert viewer.url.startswith("http://127.0.0.1:")
            st = viewer.link.wait_state(timeout_s=5)
            assert st is not None
            tool, quat = np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float)
            viewer.recorder.start()
            # Tab 1 drags the gizmo 5 cm up: it becomes the driver and the arm follows.
            for k in range(1, 11):
                viewer.on_gizmo(_Event(1, _Target(tool + np.array([0, 0, 0.005 * k]), quat)))
                time.sleep(0.02)
            assert _wait(lambda: viewer.link.state().tool_pos[2] > tool[2] + 0.03)  # type: ignore[union-attr]
            # Tab 2 drags too: ignored while tab 1 drives.
            viewer.on_gizmo(_Event(2, _Target(tool + np.array([0, 0.2, 0]), quat)))
            assert viewer.stylus.pose is not None
            assert abs(viewer.stylus.pose[0][1] - tool[1]) < 1e-9
            time.sleep(0.3)
            assert viewer.recorder.stop() >= 2
            path = viewer.recorder.save("lift_up")
            demo = load_dataset(path.parent)
            assert [t.task for t in demo] == ["lift_up"] and demo[0].operator == "viewer"
            assert demo[0].tool_pos[-1, 2] > demo[0].tool_pos[0, 2] + 0.03
            # No intention service: no reply, and the operator keeps the lease.
            assert viewer.link.holds_lease
            assert viewer.accept_assistance("top_object", timeout_s=0.5) is None
            assert viewer.link.holds_lease
            # A service that answers "failed": the lease is kept too.
            with FakeAssist(session, accept_state="failed") as assist:
                rep = viewer.accept_assistance("top_object", timeout_s=1.0)
                assert rep is not None and rep.state == "failed"
                assert not assist.granted.wait(0.5) and viewer.link.holds_lease
            # A service that answers "running": the lease is yielded and the service takes it.
            with FakeAssist(session) as assist:
                rep = viewer.accept_assistance("top_object", timeout_s=1.0)
                assert rep is not None and rep.state == "running"
                assert assist.granted.wait(4.0), "the viewer kept the lease"
                assert not viewer.link.holds_lease
                req = assist.requests[-1]
                assert (req.action, req.task, req.client) == (
                    "accept",
                    "top_object",
                    viewer.client_id,
                )
                assert viewer.assist_replies[-1].state == "running"
        finally:
            viewer.close()


def test_accept_yields_the_lease_of_a_haptic_devices_loop() -> None:
    """``telesdm client --device fake-haptic``: the device's loop drives; Accept yields it."""
    with (
        robot(lockstep=False) as (session, _server),
        RobotLink(session, client_id="haptic-op") as link,
    ):
        loop = TeleopLoop(link, make_device("fake-haptic"))
        loop.start()
        viewer = None
        try:
            assert _wait(lambda: link.holds_lease)
            viewer = Viewer(session, ViewerConfig(port=free_port(), drive=False), loop=loop)
            assert viewer.loop is loop
            assert _wait(lambda: getattr(link.state(), "controller", "") == "haptic-op")
            # Teaching records the haptic stylus (the gizmo does not drive).
            viewer.recorder.start()
            time.sleep(0.6)
            viewer.recorder.stop()
            demo = viewer.recorder.trajectory("circle")
            assert len(demo) >= 3 and np.abs(demo.stylus_pos).max() > 1e-3
            assert not np.allclose(demo.stylus_pos[0], demo.stylus_pos[-1])  # the hand circles
            with FakeAssist(session) as assist:
                rep = viewer.accept_assistance("top_object", timeout_s=1.0)
                assert rep is not None and rep.state == "running"
                assert assist.granted.wait(4.0), "the haptic loop kept the lease"
                # The simulated hand keeps circling (3 cm) with enable held: that is no
                # request to take control back, the completion goes on.
                assert _wait(lambda: getattr(link.state(), "mode", "") == "assist")
                time.sleep(1.0)
                assert not assist.cancels and assist.holder.holds_lease
                # A fresh press of the enable button is: the loop cancels and takes over.
                backend = loop.device.backend  # type: ignore[attr-defined]
                backend.buttons = 0
                time.sleep(0.1)
                backend.buttons = BUTTON_ENABLE
                assert _wait(lambda: link.holds_lease), "the press did not take control back"
                assert {r.client for r in assist.cancels} == {"haptic-op"}
                assert loop.stats.counters["takeovers"] == 1
            assert loop.stats.counters.get("sent", 0) > 0
        finally:
            if viewer is not None:
                viewer.close()
            loop.stop()
        assert loop._clock._thread is None  # the caller's loop is stopped by the caller, once


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _viewer_tokens(session: Any) -> list[str]:
    key = Keys("pa10").alive("client", "*")
    replies = session.liveliness().get(key, timeout=1.0)
    keys = [str(r.ok.key_expr) for r in replies if r.ok is not None]
    return [k for k in keys if k.rsplit("/", 1)[-1].startswith("viewer-")]


def test_a_failed_construction_closes_the_page_and_the_link(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def broken_panel(self: object, viewer: object) -> None:
        raise RuntimeError("the panel broke")

    monkeypatch.setattr(viewer_panel.Panel, "__init__", broken_panel)
    port = free_port()
    with robot(lockstep=False) as (session, _server):
        with pytest.raises(RuntimeError, match="the panel broke"):
            Viewer(session, ViewerConfig(port=port))
        assert _wait(lambda: _port_free(port)), "the viser server was left running"
        assert _wait(lambda: not _viewer_tokens(session)), "the viewer's link was left open"


def test_close_closes_every_part_when_one_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    port = free_port()
    with robot(lockstep=False) as (session, _server):
        viewer = Viewer(session, ViewerConfig(port=port))
        assert _viewer_tokens(session) and not _port_free(port)

        def broken_close() -> None:
            raise RuntimeError("undeclare failed")

        monkeypatch.setattr(viewer.intent, "close", broken_close)
        viewer.close()
        assert _wait(lambda: _port_free(port)), "the viser server was left running"
        assert _wait(lambda: not _viewer_tokens(session)), "the viewer's link was left open"
        assert viewer.loop is not None and viewer.loop._clock._thread is None


def test_no_server_is_a_telesdm_error_naming_the_robot() -> None:
    from telesdm.client.teleop import ServerNotFoundError
    from telesdm.protocol.bus import BusConfig, open_session

    with open_session(BusConfig(listen=(f"tcp/127.0.0.1:{free_port()}",))) as session:
        t0 = time.monotonic()
        with pytest.raises(ServerNotFoundError, match=r"'pa10' within 0\.5 s") as err:
            Viewer(session, ViewerConfig(port=free_port(), server_timeout_s=0.5))
        assert isinstance(err.value, TelesdmError) and err.value.timeout_s == 0.5
        assert time.monotonic() - t0 < 5.0


@pytest.mark.parametrize(
    "bad",
    [{"update_hz": 0.0}, {"port": 99999}, {"port": -1}, {"trail_s": 0.0}, {"server_timeout_s": 0}],
)
def test_bad_viewer_settings_are_refused(bad: dict[str, float]) -> None:
    (name,) = bad
    with pytest.raises(ConfigError, match=name):
        ViewerConfig(**bad)  # type: ignore[arg-type]


def test_the_trail_covers_the_last_trail_s_seconds() -> None:
    trail = ToolTrail(span_s=2.0, min_step_m=0.002)
    for k in range(50):  # 10 s of motion at 1 cm/s, offered at 5 Hz
        trail.add(0.2 * k, np.array([0.002 * k, 0.0, 0.0]))
    pts = trail.points
    assert pts.shape[1] == 3 and 9 <= len(pts) <= 11  # 2 s, not a number of points
    assert pts[-1][0] == pytest.approx(0.098)
    assert not trail.add(9.8, pts[-1] + 0.001)  # within min_step_m, nothing too old
    assert trail.add(20.0, pts[-1])  # the arm stood still: only the newest point remains
    assert len(trail) == 1


def test_the_recorder_skips_a_state_it_already_has() -> None:
    from telesdm.client.teach import DemoRecorder

    with robot(lockstep=True) as (session, _s), RobotLink(session) as link:
        assert link.acquire().granted
        q = np.asarray(link.info().q_home, float)
        rec = DemoRecorder(rate_hz=1000.0)
        rec.start()
        st1 = link.step(q)
        rec.add(st1, None)
        time.sleep(0.01)
        rec.add(st1, None)  # the server paused: the same state again
        time.sleep(0.01)
        rec.add(link.step(q), None)
        assert rec.n_samples == 2


def test_the_panel_has_words_for_every_reason_not_to_decide() -> None:
    """Each reason the tracker gives (``IntentEstimate.reason``) reads as words in the panel."""
    assert set(viewer_panel.REASON_WORDS) == set(REASONS) - {""}
    for reason, words in viewer_panel.REASON_WORDS.items():
        assert viewer_panel.undecided_text(reason) == f"not decided: {words}"
