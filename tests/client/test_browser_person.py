"""A person's drag in a real browser against the real demo: is the right task offered before the
touch, and never a wrong one?

``telesdm demo`` runs as a subprocess with an empty ``TELESDM_CACHE`` (so its intention service
starts from the shipped memory); Debian chromium opens its page; the test drags the gizmo's
arrows with the mouse as a person does -- slowly, one arrow at a time, a detour first, a pause,
an imprecise move towards the object, a correction, a slow final approach -- towards each task
in turn, pressing *Home* and *Reset view* between them, and *Reset view* whenever a press
missed the arrow and turned the view (``TELESDM_PERSON_TASKS=a,b``: only those, with a
screenshot before every step). It prints each press (taken, or missed: the view turned, or
the tool did not follow) and each step's time and tool position. A second Zenoh session follows the estimates and the arm's
state. The screenshots go to the test's tmp_path, or with ``TELESDM_UPDATE_SCREENSHOT=1``
to docs/img/ (``viewer.png``, the README's picture, is the first offer).
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from telesdm.client.devices.base import quat_to_matrix
from telesdm.client.viewer_scene import Framing, framing
from telesdm.protocol import ArmState, IntentEstimate
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.intent_link import IntentClient
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from tests.client.test_browser import (
    SCREENSHOT,
    UPDATE_SCREENSHOT,
    Camera,
    _chromium,
    _page_wait,
)
from tests.support import free_port

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(
        not os.environ.get("TELESDM_PERSON_TEST"),
        reason="a person's pace, ~6 min a task when loaded: TELESDM_PERSON_TEST=1 runs it",
    ),
]

W, H = 1280, 800
UPDATE_S = 0.5  # the page sends about two pointer updates a second at fixedDpr 0.4 (NOTES.md)
STEP_M = 0.025  # how far the gizmo moves per pointer update while a person drags
ARROW_M = 0.3  # the gizmo's arrows (its scale)
GRIPS = (0.7, 0.55, 0.85, 0.4)  # where along an arrow the mouse tries to take it
NOT_TAKEN_STEPS = 4  # a drag whose tool has not come 5 mm after this many updates missed
IMG = SCREENSHOT.parent
RECORD = os.environ.get("TELESDM_PERSON_RECORD", "")  # a file: the drag's states and estimates
STATE_FIELDS = (
    "q",
    "dq",
    "tool_pos",
    "tool_quat",
    "stamp_ns",
    "cmd_seq",
    "touched",
    "side",
    "mode",
)
EST_FIELDS = {"label": "label", "offer": "offer", "conf": "confidence", "progress": "progress"}
EST_FIELDS |= {"traj": "trajectory", "kf": "keyframes", "reason": "reason"}  # the saved names
TASKS = [t for t in os.environ.get("TELESDM_PERSON_TASKS", "").split(",") if t]  # a subset


@dataclass
class Watch:
    """What the second session sees: every estimate and the first right touch of a task."""

    scene: Scene
    estimates: list[tuple[float, IntentEstimate]] = field(default_factory=list)
    state: ArmState | None = None
    task: str = ""
    touched_at: float | None = None
    states: list[tuple[float, ArmState]] = field(default_factory=list)
    windows: list[tuple[str, float, float | None, float]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_estimate(self, est: IntentEstimate) -> None:
        with self.lock:
            self.estimates.append((time.monotonic(), est))

    def on_state(self, st: ArmState) -> None:
        self.state = st
        if RECORD:
            with self.lock:
                self.states.append((time.monotonic(), st))
        if self.task and self.touched_at is None:
            if self.scene.task_done(self.task, st.touched, st.side):
                self.touched_at = time.monotonic()

    def offers(self, since: float, until: float) -> list[str]:
        """The tasks offered between two times, in order, each once."""
        out: list[str] = []
        with self.lock:
            for t, est in self.estimates:
                if since <= t <= until and est.offer and (not out or out[-1] != est.label):
                    out.append(est.label)
        return out

    def first_offer(self, task: str, since: float) -> float | None:
        with self.lock:
            return next(
                (t for t, e in self.estimates if t >= since and e.offer and e.label == task), None
            )


def _plan(scene: Scene, task: str, start: np.ndarray, rng: np.random.Generator) -> list[Any]:
    """A person's way from ``start`` to the task's touch: waypoints (3,) m and pauses (s).

    A detour (sideways and up, as if looking for the way), a pause, an imprecise move to a
    point 10 cm out from the side to touch (off by up to 3 cm), a pause, the correction, then
    the approach, slowly, to 2 cm past the surface (the arm stops on contact), corrected up to
    twice more if the tool has not touched yet (a person looks and tries again).
    """
    touch, inwards = scene.touch_point(task)
    stand_off = touch - 0.10 * inwards
    detour = start + np.array([0.0, rng.choice([-1.0, 1.0]) * 0.06, 0.05])
    off = stand_off + rng.uniform(-0.03, 0.03, 3)
    past = touch + 0.02 * inwards
    return [detour, 1.5, off, 1.0, stand_off, ("slow", past), ("slow", past), ("slow", past)]


def _close_notice(page: Any) -> None:
    """Close viser's software-rendering notice: until then the gizmo ignores the mouse."""
    page.locator("#webgl-software-rendering .mantine-Notification-closeButton").click(
        timeout=60_000
    )


COUNTS = {"presses": 0, "missed": 0, "resets": 0}  # the current task's presses, for the report


def _reset_view(page: Any, cam: Camera, view: Framing) -> None:
    """Press *Reset view* (a person who turned the view by mistake) and wait until the page
    reports the framed camera and has stopped moving it."""
    page.get_by_role("button", name="Reset view").click(timeout=30_000)
    assert _page_wait(page, lambda: cam.framed(view) and cam.quiet(0.3), 30), cam.off(view)
    COUNTS["resets"] += 1


def _framed(page: Any, cam: Camera, view: Framing) -> None:
    """Before a press: the camera on the framing, and no camera line on its way (a line that
    came in during the press would read as a miss)."""
    _page_wait(page, lambda: cam.quiet(0.3), 10)
    if not cam.framed(view):
        _reset_view(page, cam, view)


def _drag(
    page: Any,
    cam: Camera,
    view: Framing,
    watch: Watch,
    axis: np.ndarray,
    dist: float,
    step: float,
) -> bool:
    """Drag the gizmo's arrow ``axis`` (a unit vector, world frame) by ``dist`` metres, one
    pointer update at a time, as a person does. The gizmo sits at the tool (within the 1-2 cm
    the arm lags behind it); a press that turns the view instead (the page reports a camera
    change: it missed the arrow) or moves nothing (the tool has not come 5 mm after
    :data:`NOT_TAKEN_STEPS` updates, nor half-way 3 s after the drag: it took something else)
    is let go, the view reset (*Reset view*) and the arrow tried further along. Whether the
    arrow was taken."""
    assert watch.state is not None
    centre = np.asarray(watch.state.tool_pos, float)
    n = max(1, math.ceil(abs(dist) / step))
    for frac in GRIPS:
        _framed(page, cam, view)
        grip = centre + frac * ARROW_M * axis
        a, b = cam.pixel(grip), cam.pixel(grip + 0.05 * axis)
        if np.linalg.norm(b - a) < 8:  # the arrow points at the camera: not this one
            return False
        seen = cam.seen
        start = np.asarray(watch.state.tool_pos, float)
        COUNTS["presses"] += 1
        page.mouse.move(*a)
        page.mouse.down()
        why = ""
        try:
            page.mouse.move(*(a + 3 * (b - a) / np.linalg.norm(b - a)))
            page.wait_for_timeout(2000 * UPDATE_S)  # lets the page's camera lines in
            for k in range(1, n + 1):
                if cam.seen != seen:
                    why = "the view turned"
                elif k > NOT_TAKEN_STEPS and _along(watch, start, axis, dist) < 0.005:
                    why = "the tool did not follow"  # the press took something else (a label)
                if why or watch.touched_at is not None:
                    break
                page.mouse.move(*cam.pixel(grip + axis * dist * k / n), steps=2)
                page.wait_for_timeout(1000 * UPDATE_S)
        finally:
            page.mouse.up()
        if not why and watch.touched_at is None:  # a short drag: the tool catches up, or not
            if not _page_wait(page, partial(_caught_up, watch, start, axis, dist), 3.0):
                why = "the tool did not follow"
        if cam.seen != seen:
            why = "the view turned"
        print(
            f"  press at {frac:.2f} of the arrow {np.round(axis, 2)} ({dist:+.3f} m):"
            f" {'missed, ' + why if why else 'took'};"
            f" moved {_along(watch, start, axis, dist):+.3f} m"
        )
        if not why:
            return True
        COUNTS["missed"] += 1
    _framed(page, cam, view)
    return False


def _caught_up(watch: Watch, start: np.ndarray, axis: np.ndarray, dist: float) -> bool:
    """Whether the tool has come half of a drag's ``dist`` from ``start`` along ``axis``."""
    return _along(watch, start, axis, dist) > 0.5 * abs(dist)


def _along(watch: Watch, start: np.ndarray, axis: np.ndarray, dist: float) -> float:
    """How far the tool has come from ``start`` along ``axis`` in the drag's direction, m."""
    assert watch.state is not None
    return float((np.asarray(watch.state.tool_pos, float) - start) @ axis * np.sign(dist))


def _settle(page: Any, watch: Watch, timeout_s: float = 5.0) -> None:
    """Wait until the tool has stopped (a person looks where the arm went)."""
    last, since = None, time.monotonic()
    deadline = since + timeout_s
    while time.monotonic() < deadline:
        st = watch.state
        pos = None if st is None else np.asarray(st.tool_pos, float)
        if last is not None and pos is not None and np.linalg.norm(pos - last) > 2e-3:
            since = time.monotonic()
        last = pos
        if time.monotonic() - since > 0.4:
            return
        page.wait_for_timeout(100)


def _go(
    page: Any, cam: Camera, view: Framing, watch: Watch, target: np.ndarray, step: float
) -> None:
    """Move the tool to ``target`` arrow by arrow (the biggest move first), as seen."""
    assert watch.state is not None
    rot = quat_to_matrix(watch.state.tool_quat)  # the gizmo's axes: the tool's (no rotation)
    moved = target - np.asarray(watch.state.tool_pos, float)
    parts = sorted(range(3), key=lambda a: -abs(moved @ rot[:, a]))
    for a in parts:
        d = float((target - np.asarray(watch.state.tool_pos, float)) @ rot[:, a])
        if abs(d) < 0.008 or watch.touched_at is not None:
            continue
        _drag(page, cam, view, watch, rot[:, a], d, step)
        _settle(page, watch)


def _save(watch: Watch, path: Path) -> None:
    """The states and estimates the second session saw, and each task's window, as ``.npz``
    (for replaying a person's drag through the classifier offline)."""
    with watch.lock:
        states, ests = list(watch.states), list(watch.estimates)
    np.savez_compressed(
        path,
        t=np.array([t for t, _ in states]),
        **{f: np.array([getattr(s, f) for _, s in states]) for f in STATE_FIELDS},
        est_t=np.array([t for t, _ in ests]),
        **{f"est_{k}": np.array([getattr(e, f) for _, e in ests]) for k, f in EST_FIELDS.items()},
        windows=np.array(
            [(w[0], w[1], -1.0 if w[2] is None else w[2], w[3]) for w in watch.windows],
            dtype=object,
        ),
    )


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    """``telesdm demo`` with an empty cache: its URL and its bus endpoint."""
    cache = tmp_path_factory.mktemp("empty-cache")
    ep = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "TELESDM_CACHE": str(cache)}
    argv = [sys.executable, "-m", "telesdm", "demo", "--listen", ep, "--port", str(free_port())]
    log = (cache / "demo.log").open("w")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=log, text=True, env=env)
    url: list[str] = []
    got = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            m = re.match(r"viewer: (http://\S+)", line)
            if m:
                url.append(m.group(1))
                got.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        assert got.wait(120), (cache / "demo.log").read_text()[-3000:]
        yield url[0], ep
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def test_a_persons_drag_is_offered_the_right_task_before_the_touch(
    demo: tuple[str, str], tmp_path: Path
) -> None:
    url, ep = demo
    scene = Scene.load()
    cam = Camera(W, H)
    view = framing(scene)  # the viewer's first camera, and where Reset view goes back to
    watch = Watch(scene)
    rng = np.random.default_rng(14)
    out = IMG if UPDATE_SCREENSHOT else tmp_path
    results: dict[str, tuple[bool, list[str]]] = {}
    timing: dict[str, dict[str, float | None]] = {}
    with (
        open_session(BusConfig(connect=(ep,))) as session,
        IntentClient(session) as intent,
        RobotLink(session, client_id="watcher") as link,
        _chromium(tmp_path / "chromium-profile", W, H) as ctx,
    ):
        intent.on_estimate(watch.on_estimate)
        link.on_state(watch.on_state)
        page = ctx.new_page()
        page.on("console", cam.on_console)
        page.goto(url + "/?fixedDpr=0.4&logCamera", timeout=120_000)
        page.get_by_text(re.compile(r"this tab \(tab \d+\)")).first.wait_for(timeout=120_000)
        _close_notice(page)
        assert _page_wait(page, lambda: watch.state is not None and cam.seen > 0, 60)
        assert _page_wait(page, lambda: cam.framed(view), 60), cam.off(view)  # the framing
        shot_taken = False
        for task in TASKS or scene.task_names:
            watch.task, watch.touched_at = task, None
            _reset_view(page, cam, view)  # a person starts again from the first view
            COUNTS.update(presses=0, missed=0, resets=0)
            t0 = time.monotonic()
            start = np.asarray(watch.state.tool_pos, float)  # type: ignore[union-attr]
            for k, step in enumerate(_plan(scene, task, start, rng)):
                if watch.touched_at is not None:
                    break
                if TASKS:  # a subset is a look at what goes wrong: a picture of every step
                    page.screenshot(path=str(out / f"person_{task}_{k}.png"), timeout=60_000)
                tool = np.round(np.asarray(watch.state.tool_pos, float), 3)  # type: ignore[union-attr]
                print(f"{task} step {k} at {time.monotonic() - t0:.1f} s, tool at {tool}")
                if isinstance(step, float):
                    page.wait_for_timeout(1000 * step)  # a person's pause
                elif isinstance(step, tuple):
                    _go(page, cam, view, watch, step[1], STEP_M / 2.5)
                else:
                    _go(page, cam, view, watch, step, STEP_M)
                offered = watch.first_offer(task, t0)
                if offered is not None and not shot_taken and UPDATE_SCREENSHOT:
                    page.screenshot(path=str(out / "viewer.png"), timeout=60_000)
                    shot_taken = True
            touched = watch.touched_at
            t_end = touched if touched is not None else time.monotonic()
            first = watch.first_offer(task, t0)
            before = first is not None and touched is not None and first < touched
            results[task] = (before, watch.offers(t0, t_end))
            timing[task] = {
                "touched_s": None if touched is None else round(touched - t0, 1),
                "offered_s": None if first is None else round(first - t0, 1),
                "took_s": round(time.monotonic() - t0, 1),
                **COUNTS,
            }
            watch.windows.append((task, t0, touched, t_end))
            page.screenshot(path=str(out / f"person_{task}.png"), timeout=60_000)
            page.get_by_role("button", name="Home").click(timeout=30_000)
            page.get_by_text("Home: at home").first.wait_for(timeout=60_000)
            _settle(page, watch)
    if RECORD:
        _save(watch, Path(RECORD))
    right = [t for t, (ok, _) in results.items() if ok]
    wrong = {t: [o for o in offers if o != t] for t, (_, offers) in results.items()}
    wrong = {t: o for t, o in wrong.items() if o}
    summary = {t: ("offered before the touch" if ok else "no offer before the touch", offers)
               for t, (ok, offers) in results.items()}  # fmt: skip
    print("person's drag:", summary, timing)
    assert not wrong, f"wrong offers: {wrong}; all: {summary}; {timing}"
    assert len(right) >= (4 if not TASKS else len(TASKS)), (
        f"right offers before the touch for {len(right)} of {len(results)}: {summary}; {timing}"
    )
