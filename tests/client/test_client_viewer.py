"""The viewer without a browser: one tab drives, the teach recorder, accept without a service."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from client_fixtures import robot
from conftest import free_port

from telesdm.client.dataset import load_dataset
from telesdm.client.viewer import Viewer, ViewerConfig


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
            # No intention service: accepting gives the lease away and gets no reply.
            assert viewer.accept_assistance("top_object", timeout_s=0.5) is None
            assert not viewer.link.holds_lease
        finally:
            viewer.close()
