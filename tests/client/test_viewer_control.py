"""The viewer's actions without a browser: Home (a planned way, then a new trajectory), New
attempt, the idle lease, who drives; and the scene's helpers (force arrow, camera, labels).

The viewer runs against an in-process real-time robot server and a real intention service (a
memory of synthetic tasks); the gizmo's drags are its ``on_update`` handler called directly.
"""

from __future__ import annotations

import doctest
import itertools
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import telesdm.client.viewer_control
from telesdm.client.homing import _segment_clear, links_clear, plan_home, tool_clear
from telesdm.client.viewer import Viewer, ViewerConfig
from telesdm.client.viewer_control import who_drives
from telesdm.client.viewer_panel import latency_text
from telesdm.client.viewer_scene import force_arrow_m, frame_camera, task_marks
from telesdm.intent.config import IntentConfig
from telesdm.intent.service import IntentService
from telesdm.kinematics import GradientDescentIK, RobotModel
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from tests.client.test_client_viewer import _Event, _Target, _wait
from tests.support import free_port
from tests.support.client import robot


def test_docstring_examples_run() -> None:
    failures, tests = doctest.testmod(telesdm.client.viewer_control)
    assert tests > 0 and failures == 0


# ------------------------------------------------------------------------------ who drives


@pytest.mark.parametrize(
    ("args", "says"),
    [
        ((1, 1, "viewer-1", "teleop", False), "(tab 1) drives"),
        ((1, 1, "", "idle", False), "drives · the lease is free: drag the gizmo"),
        ((2, None, "", "idle", False), "watches · no tab drives: drag the gizmo to drive"),
        ((2, 1, "viewer-1", "teleop", False), "tab 1 drives: press *Take control* to drive"),
        ((1, 1, "intent-x", "assist", False), "the assistance drives · drag the gizmo"),
        ((2, 1, "intent-x", "assist", False), "press *Take control*, then drag"),
        ((1, 1, "operator-7", "teleop", False), "operator-7 drives the arm · the lease frees"),
        ((1, 1, "viewer-1", "teleop", True), "*Home* is moving the arm"),
    ],
)
def test_each_tab_is_told_who_drives_and_how_to_take_over(args: tuple[Any, ...], says: str) -> None:
    tab, driver, controller, mode, homing = args
    assert says in who_drives(tab, driver, controller, mode, "viewer-1", homing)


def test_latency_is_a_dash_until_measured() -> None:
    assert latency_text(float("nan")) == "—" and latency_text(0.4567) == "0.5 ms"


# --------------------------------------------------------------------------- scene helpers


def test_the_force_arrow_grows_with_the_force_and_stays_in_the_scene() -> None:
    lengths = [force_arrow_m(f, 0.01, 0.15) for f in (0.0, 1.0, 5.0, 20.0, 100.0, 5000.0)]
    assert lengths[0] == 0.0 and abs(lengths[1] - 0.01) < 1e-3  # ~1 cm per N when small
    assert all(a < b for a, b in itertools.pairwise(lengths[:-1]))
    assert max(lengths) <= 0.15 and lengths[-1] > 0.149


def _project(cam: Any, point: np.ndarray, w: int = 1200, h: int = 800) -> np.ndarray:
    pos, look = np.asarray(cam.position), np.asarray(cam.look_at)
    f = (look - pos) / np.linalg.norm(look - pos)
    r = np.cross(f, np.asarray(cam.up))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(point) - pos
    th = np.tan(cam.fov / 2)
    z = float(d @ f)
    return np.array([((d @ r) / (z * th * w / h) + 1) / 2 * w, (1 - (d @ u) / (z * th)) / 2 * h])


def test_the_camera_frames_the_work_cell_and_the_labels_stand_apart() -> None:
    scene = Scene.load()
    cam = SimpleNamespace(fov=np.radians(75.0), position=None, look_at=None, up=None)
    frame_camera(SimpleNamespace(initial_camera=cam), scene)  # type: ignore[arg-type]
    for obj in scene.objects:  # every object inside the picture, not at its edge
        x, y = _project(cam, np.asarray(obj.center))
        assert 60 < x < 1140 and 60 < y < 740, (obj.name, x, y)
    dist = np.linalg.norm(np.asarray(cam.position) - np.asarray(cam.look_at))
    assert dist < 3.0  # close enough that a 10 cm sphere is more than a dot
    marks = task_marks(scene)
    assert [m[0] for m in marks] == scene.task_names  # labelled by task, not by object
    boxes = [_text_box(_project(cam, start), name, anchor) for name, start, _, anchor in marks]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not _overlap(boxes[i], boxes[j]), (marks[i][0], marks[j][0], boxes[i], boxes[j])


def _text_box(at: np.ndarray, text: str, anchor: str) -> tuple[float, float, float, float]:
    """The pixels (x0, y0, x1, y1) a label of ``text`` covers at ``at`` with ``anchor``
    (about 8 px a character, 20 px high)."""
    w, h = 8.0 * len(text), 20.0
    vertical, horizontal = anchor.split("-")
    x0 = {"left": at[0], "center": at[0] - w / 2, "right": at[0] - w}[horizontal]
    y0 = {"top": at[1], "center": at[1] - h / 2, "bottom": at[1] - h}[vertical]
    return x0, y0, x0 + w, y0 + h


def _overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


# ------------------------------------------------------------------------------- the way home


@pytest.fixture(scope="module")
def planner() -> SimpleNamespace:
    model = RobotModel.pa10()
    return SimpleNamespace(model=model, ik=GradientDescentIK(model))


@pytest.mark.parametrize("tool", ["along the approach", "down"])
@pytest.mark.parametrize("task", Scene.load().task_names)
def test_the_way_home_from_each_touch_keeps_the_tool_clear(
    planner: SimpleNamespace, task: str, tool: str
) -> None:
    """From the arm touching each task's object -- the tool pointing into it (a scripted
    operator), or straight down as the translation-only gizmo leaves it (a person) -- every
    move after backing off keeps the tool 3 cm from the scene, and the way ends at home."""
    scene, model = Scene.load(), planner.model
    point, inwards = scene.touch_point(task)
    if tool == "down":
        rot = model.fk(model.q_home)[1]
    else:
        z = inwards / np.linalg.norm(inwards)  # the tool points into the object
        x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        rot = np.column_stack([x, np.cross(z, x), z])
    res = planner.ik.solve(point, rot, q_init=model.q_home)
    if res.pos_err_m > 0.01:
        res = planner.ik.solve(point, None, q_init=model.q_home)  # position only, as the loop
    assert res.pos_err_m < 0.01, task
    way = plan_home(planner, scene, res.q, model.q_home)  # type: ignore[arg-type]
    np.testing.assert_array_equal(way[-1], model.q_home)
    pos, rot_back = model.fk(way[0])
    assert np.linalg.norm(pos - point) > 0.1  # backed off first
    assert tool_clear(scene, pos, rot_back, 0.0)
    for a, b in itertools.pairwise(way):
        assert _segment_clear(model, scene, a, b, 0.03), task


def test_the_way_home_goes_round_an_object_the_forearm_lies_on(planner: SimpleNamespace) -> None:
    """Where a person's drag left the arm once: stretched up, its forearm on the top object.
    Straight home the elbow would sweep the forearm through it (the arm stuck there); the
    plan leans back first."""
    scene, model = Scene.load(), planner.model
    q = np.array([0.0, 0.524, 0.429, 0.0, 1.047, 0.0])
    assert not links_clear(model, scene, q, 0.0)
    assert not _segment_clear(model, scene, q, model.q_home, 0.03, leaving=True)
    way = plan_home(planner, scene, q, model.q_home)  # type: ignore[arg-type]
    assert len(way) == 3  # backed off, a via point, home
    assert _segment_clear(model, scene, way[0], way[1], 0.03, leaving=True)
    assert _segment_clear(model, scene, way[1], way[2], 0.03)


def test_the_tool_check_sees_the_table() -> None:
    scene = Scene.load()
    inside = np.asarray(scene.fixtures[0].center)  # the table's centre
    assert not tool_clear(scene, inside, np.eye(3), 0.0)
    assert tool_clear(scene, np.array([0.3, 0.0, 0.6]), np.eye(3), 0.03)


# --------------------------------------------------------------- Home, New attempt, the lease


@pytest.fixture
def rig(tmp_path: Path, synthetic_classifier: Any) -> Iterator[tuple[Viewer, Any, IntentService]]:
    """A real-time server, the intention service and a viewer that gives the lease up after
    0.5 s without a drag, on one in-process session."""
    bus = BusConfig()
    with robot(lockstep=False, bus=bus) as (session, _server):
        cfg = IntentConfig(memory=tmp_path / "m.tsdm", demos=tmp_path / "demos")
        with IntentService(cfg, session, classifier=synthetic_classifier) as svc:
            vcfg = ViewerConfig(port=free_port(), demo_dir=tmp_path / "teach", release_s=0.5)
            with Viewer(session, vcfg) as viewer:
                yield viewer, session, svc


def _drag(viewer: Viewer, offset: np.ndarray, steps: int = 10, tab: int = 1) -> None:
    st = viewer.link.state()
    assert st is not None
    pos, quat = np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float)
    for k in range(1, steps + 1):
        viewer.on_gizmo(_Event(tab, _Target(pos + offset * k / steps, quat)))
        time.sleep(0.03)


def test_home_brings_the_arm_home_and_starts_a_new_trajectory(
    rig: tuple[Viewer, Any, IntentService],
) -> None:
    viewer, _session, svc = rig
    q_home = np.asarray(viewer.info.q_home, float)
    _drag(viewer, np.array([0.0, 0.15, -0.1]), steps=15)
    assert _wait(lambda: np.abs(np.asarray(viewer.link.state().q) - q_home).max() > 0.1, 10.0)
    assert svc.live is not None and len(svc.live.trajectory()) > 10
    assert viewer.control.home()
    assert not viewer.control.home()  # one Home at a time
    viewer.on_gizmo(_Event(1, _Target(np.zeros(3), np.array([1.0, 0, 0, 0]))))  # ignored
    viewer.control.join(30.0)
    assert viewer.control.message == "*Home*: at home", viewer.control.message
    st = viewer.link.state()
    assert np.abs(np.asarray(st.q) - q_home).max() < 0.01
    assert _wait(lambda: len(svc.live.trajectory()) < 200, 10.0)  # reset: a new trajectory, at home
    pose = viewer.stylus.pose
    assert pose is not None and np.linalg.norm(pose[0] - np.asarray(st.tool_pos)) < 0.01


def test_new_attempt_resets_the_estimate_where_the_arm_is(
    rig: tuple[Viewer, Any, IntentService],
) -> None:
    viewer, _session, svc = rig
    _drag(viewer, np.array([0.1, 0.0, 0.0]))
    assert svc.live is not None
    assert _wait(lambda: len(svc.live.trajectory()) > 20, 10.0)
    rep = viewer.control.new_attempt()
    assert rep is not None and rep.state == "idle", rep
    assert "new attempt" in viewer.control.message
    assert len(svc.live.trajectory()) < 20  # started again from the arm's pose


def test_an_idle_tab_gives_the_lease_up_and_another_operator_can_drive(
    rig: tuple[Viewer, Any, IntentService],
) -> None:
    viewer, session, _svc = rig
    _drag(viewer, np.array([0.0, 0.0, 0.05]))
    assert _wait(lambda: viewer.link.state().controller == viewer.client_id, 10.0)
    assert _wait(lambda: viewer.link.state().controller == "", 10.0), "the lease was kept"
    assert viewer.driver == 1  # the tab still drives: its next drag takes the free lease
    with RobotLink(session, client_id="operator-7") as op:
        assert op.acquire(2000, timeout_s=2.0).granted
        assert _wait(lambda: viewer.link.state().controller == "operator-7", 10.0)
        assert "operator-7 drives the arm" in viewer.panel.tab_text(1)
        _drag(viewer, np.array([0.0, 0.05, 0.0]))  # the tab's drag leaves the operator alone
        time.sleep(0.5)
        assert viewer.link.state().controller == "operator-7"
        op.release()
    _drag(viewer, np.array([0.0, -0.05, 0.0]))
    assert _wait(lambda: viewer.link.state().controller == viewer.client_id, 10.0), "not retaken"


def test_the_rotation_rings_are_off_until_asked_for(
    rig: tuple[Viewer, Any, IntentService],
) -> None:
    viewer = rig[0]
    assert viewer.gizmo.disable_rotations
    viewer.set_rotation(True)
    assert not viewer.gizmo.disable_rotations


def test_a_second_session_sees_the_viewer(tmp_path: Path) -> None:
    """The viewer on a bus session of its own reaches the service through its requests."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    with (
        robot(lockstep=False, bus=BusConfig(listen=(ep,))),
        open_session(BusConfig(connect=(ep,))) as session,
    ):
        with Viewer(session, ViewerConfig(port=free_port(), demo_dir=tmp_path)) as viewer:
            assert viewer.intent.reset(timeout_s=0.5) is None  # no service: no answer
            assert viewer.control.new_attempt() is None
            assert viewer.control.message == "*New attempt*: no intention service answered"
