"""The viewer in a real headless browser (Debian chromium driven by playwright).

One robot server (real time) and the viewer on one in-process Zenoh session.
``test_viewer_in_browser`` (one page) plays the intention service: it publishes estimates on
``Keys.intent`` and answers the ``Keys.assist`` queryable, recording what the accept button
sends. It drags the gizmo with the mouse (projecting its handle through the browser's camera),
checks the arm moved in the server's state, and takes a screenshot into the test's tmp_path
(README's picture comes from the real demo: ``test_browser_person.py``).
``test_two_tabs_one_driver`` opens two tabs of one browser (two viser clients) and checks who
drives: the first to drag, then the one that presses *Take control*, and nobody once the
driving tab closed.
"""

from __future__ import annotations

import io
import os
import re
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from telesdm.protocol import (
    AssistReply,
    AssistRequest,
    IntentEstimate,
    Keys,
    decode,
    encode,
    now_ns,
)
from tests.support import free_port
from tests.support.client import robot

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-quic",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
]
W, H = 1200, 800
TAB_W, TAB_H = 640, 400  # the two-tab test: two tabs render in software, keep them small
SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "img" / "viewer.png"
UPDATE_SCREENSHOT = os.environ.get("TELESDM_UPDATE_SCREENSHOT") == "1"

playwright_api = pytest.importorskip("playwright.sync_api")
if shutil.which(CHROMIUM) is None:
    pytest.skip("Debian chromium is not installed", allow_module_level=True)


def _project(point: np.ndarray, cam: object, w: int = W, h: int = H) -> tuple[float, float]:
    """Pixel of a world point in a ``w`` x ``h`` canvas, from the client's camera (vertical
    fov)."""
    pos = np.asarray(cam.position)  # type: ignore[attr-defined]
    look = np.asarray(cam.look_at)  # type: ignore[attr-defined]
    up = np.asarray(cam.up_direction)  # type: ignore[attr-defined]
    f = (look - pos) / np.linalg.norm(look - pos)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(point) - pos
    th = np.tan(cam.fov / 2)  # type: ignore[attr-defined]
    zc = float(d @ f)
    return ((d @ r) / (zc * th * w / h) + 1) / 2 * w, (1 - (d @ u) / (zc * th)) / 2 * h


def _canvas_stats(png: bytes) -> tuple[float, int]:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    colours = len(np.unique((img[::4, ::4] // 8).reshape(-1, 3), axis=0))
    return float(img.std()), colours


class Camera:
    """A tab's camera, as the page itself reports it (viser's ``?logCamera``: a console line
    on every change, so a drag that turns the view is followed). ``page.on("console",
    cam.on_console)`` feeds it; ``w`` x ``h`` is the page's viewport."""

    PATTERN = re.compile(
        r"initialCameraPosition=([-\d.]+),([-\d.]+),([-\d.]+)"
        r"&initialCameraLookAt=([-\d.]+),([-\d.]+),([-\d.]+)"
        r"&initialCameraUp=([-\d.]+),([-\d.]+),([-\d.]+)&initialCameraFov=([-\d.]+)"
    )

    def __init__(self, w: int = W, h: int = H) -> None:
        self.w, self.h = w, h
        self.seen = 0  # how many camera lines so far
        self.last_at = 0.0  # when the last one came (time.monotonic)
        self.position = self.look_at = self.up = np.zeros(3)
        self.fov = 1.0

    def on_console(self, msg: Any) -> None:
        m = self.PATTERN.search(msg.text)
        if m is None:
            return
        v = [float(x) for x in m.groups()]
        self.position, self.look_at, self.up = np.array(v[0:3]), np.array(v[3:6]), np.array(v[6:9])
        self.fov = v[9]
        self.seen += 1
        self.last_at = time.monotonic()

    def pixel(self, point: np.ndarray) -> np.ndarray:
        """The viewport pixel of a world point."""
        f = (self.look_at - self.position) / np.linalg.norm(self.look_at - self.position)
        r = np.cross(f, self.up)
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        d = np.asarray(point) - self.position
        th = np.tan(self.fov / 2)
        z = float(d @ f)
        return np.array(
            [
                ((d @ r) / (z * th * self.w / self.h) + 1) / 2 * self.w,
                (1 - (d @ u) / (z * th)) / 2 * self.h,
            ]
        )

    def off(self, framing: Any) -> float:
        """How far the camera is from ``framing`` (a :class:`Framing`): the largest of the
        position's and the look-at's distances (m), the up direction's (unit) and the fov's
        (rad)."""
        return max(
            float(np.linalg.norm(self.position - np.asarray(framing.position))),
            float(np.linalg.norm(self.look_at - np.asarray(framing.look_at))),
            float(np.linalg.norm(self.up / np.linalg.norm(self.up) - np.asarray(framing.up))),
            abs(self.fov - framing.fov),
        )

    def framed(self, framing: Any, tol: float = 0.01) -> bool:
        """Whether the page reported a camera within ``tol`` of ``framing`` (:meth:`off`)."""
        return self.seen > 0 and self.off(framing) < tol

    def quiet(self, s: float) -> bool:
        """Whether the camera has not changed for ``s`` seconds (a turn's damping is over)."""
        return self.seen > 0 and time.monotonic() - self.last_at > s


class FakeIntentService:
    """Publishes estimates with an offer and records the AssistRequests it receives."""

    def __init__(self, session: object, keys: Keys, classes: list[str]) -> None:
        self.requests: list[AssistRequest] = []
        self.keys = keys
        self.classes = classes
        self._stop = threading.Event()
        self._pub = session.declare_publisher(keys.intent)  # type: ignore[attr-defined]
        self._q = session.declare_queryable(keys.assist, self._on_query)  # type: ignore[attr-defined]
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_query(self, query: object) -> None:
        req = decode(query.payload.to_bytes(), AssistRequest)  # type: ignore[attr-defined]
        self.requests.append(req)
        rep = AssistReply(
            robot=req.robot, seq=req.seq, stamp_ns=now_ns(), state="running", task=req.task
        )
        query.reply(self.keys.assist, encode(rep))  # type: ignore[attr-defined]

    def _run(self) -> None:
        n = len(self.classes)
        proba = np.full(n, 0.3 / (n - 1), np.float32)
        proba[0] = 0.7
        theta = np.where(np.arange(n) == 0, 0.2, 1.0)  # Eq. 7.1 errors; the belief of Eq. 8.5:
        belief = ((theta.sum() - theta) / ((n - 1) * theta.sum())).astype(np.float32)
        seq = 0
        while not self._stop.wait(0.1):
            seq += 1
            est = IntentEstimate(
                robot=self.keys.robot,
                seq=seq,
                stamp_ns=now_ns(),
                classes=self.classes,
                proba=proba,
                belief=belief,
                label=self.classes[0],
                confidence=0.7,
                progress=0.4,
                decided=True,
                offer=True,
            )
            self._pub.put(encode(est))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._q.undeclare()
        self._pub.undeclare()


def _retry(fn, attempts: int = 3) -> None:  # type: ignore[no-untyped-def]
    for i in range(attempts):
        try:
            fn()
            return
        except Exception:
            if i == attempts - 1:
                raise
            time.sleep(2.0)


def _wait(
    cond: Callable[[], bool], timeout_s: float, pause: Callable[[], None] | None = None
) -> bool:
    """Poll ``cond`` every 50 ms (``pause``, default a sleep) until it holds (True) or
    ``timeout_s`` passed (False)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if cond():
            return True
        if time.monotonic() > deadline:
            return False
        if pause is None:
            time.sleep(0.05)
        else:
            pause()


def _page_wait(page: Any, cond: Callable[[], bool], timeout_s: float) -> bool:
    """:func:`_wait` that lets ``page``'s events in while it waits: playwright's sync API
    calls its handlers (``page.on("console", ...)``: :class:`Camera`) only inside its own
    calls, never during a ``time.sleep``."""
    return _wait(cond, timeout_s, lambda: page.wait_for_timeout(50))


@contextmanager
def _chromium(profile: Path, w: int = W, h: int = H) -> Iterator[Any]:
    """A headless Debian chromium (a persistent context: its pages are tabs of one browser)
    with ``w`` x ``h`` pages."""
    with playwright_api.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(profile),
            executable_path=CHROMIUM,
            headless=True,
            args=ARGS,
            viewport={"width": w, "height": h},
        )
        try:
            yield ctx
        finally:
            ctx.close()


def _open_tabs(
    ctx: Any, viewer: Any, n: int = 1, frames: list[int] | None = None
) -> list[tuple[Any, Any]]:
    """``n`` new tabs on the viewer, loaded side by side: ``(page, its viser client)`` each,
    once its panel is there (the tab's own line names its client). With ``frames`` the pages
    count the websocket frames they receive in ``frames[0]``."""
    pages = [ctx.new_page() for _ in range(n)]
    for page in pages:
        if frames is not None:
            page.on(
                "websocket",
                lambda ws: ws.on("framereceived", lambda _f: frames.__setitem__(0, frames[0] + 1)),
            )
        page.goto(viewer.url, timeout=60_000)
    tabs = []
    for page in pages:
        # The panel appears once the websocket delivered the GUI.
        line = page.get_by_text(re.compile(r"this tab \(tab \d+\)")).first
        line.wait_for(timeout=60_000)
        m = re.search(r"\(tab (\d+)\)", line.inner_text())
        assert m is not None
        tabs.append((page, viewer.server.get_clients()[int(m.group(1))]))
    return tabs


def _aim_camera(client: Any, target: np.ndarray) -> None:
    """Look at ``target`` from the front left, above (the gizmo's arrows well apart)."""
    client.camera.up_direction = (0.0, 0.0, 1.0)
    client.camera.position = target + np.array([-0.9, -0.9, 0.5])
    client.camera.look_at = target


def _drag_gizmo(
    page: Any, viewer: Any, client: Any, reached: Callable[[], bool], sign: float = 1.0
) -> int | None:
    """Drag one of the gizmo's axis arrows with the mouse (outwards, or towards the centre
    with ``sign=-1``; about 8 cm), trying arrows and grip points until ``reached()``: the
    axis dragged, or ``None``. The arrows' pixels come from the tab's camera."""
    from telesdm.client.devices.base import quat_to_matrix

    page.bring_to_front()
    size = page.viewport_size
    for frac in (0.8, 0.6, 0.95):
        for axis in range(3):
            rot = quat_to_matrix(np.asarray(viewer.gizmo.wxyz))
            centre = np.asarray(viewer.gizmo.position, float)
            tip = centre + frac * 0.3 * rot[:, axis]
            a = np.array(_project(tip, client.camera, size["width"], size["height"]))
            c = np.array(_project(centre, client.camera, size["width"], size["height"]))
            step = sign * 0.1 * (a - c)  # 4 steps: 40 % of the grip's distance to the centre
            page.mouse.move(*a)
            page.mouse.down()
            for k in range(1, 5):
                page.mouse.move(*(a + step * k))
            page.mouse.up()
            if _wait(reached, 1.0):
                return axis
    return None


def test_viewer_in_browser(tmp_path: Path) -> None:
    from telesdm.client.viewer import Viewer, ViewerConfig

    viewer = None
    intent = None
    demo_dir = tmp_path / "demos"
    shot = tmp_path / "viewer.png"
    with robot(lockstep=False) as (session, _server):
        try:
            viewer = Viewer(session, ViewerConfig(port=free_port(), demo_dir=demo_dir))
            intent = FakeIntentService(session, viewer.keys, viewer.scene.task_names)
            frames = [0]
            with _chromium(tmp_path / "chromium-profile") as ctx:
                ((page, client),) = _open_tabs(ctx, viewer, 1, frames)
                assert frames[0] > 0, "no websocket frames"
                # The intention panel shows the estimates the service publishes.
                page.get_by_text("p=0.70").first.wait_for(timeout=30_000)
                page.get_by_text("offer").first.wait_for(timeout=30_000)
                st0 = viewer.link.state()
                assert st0 is not None
                tool0 = np.asarray(st0.tool_pos, float)
                _aim_camera(client, tool0)
                time.sleep(2.0)
                # The robot renders: the canvas is far from blank.
                # (A page shot clipped to the canvas: an element shot waits for the canvas,
                # redrawn every frame, to be "stable", which a loaded machine can take seconds.)
                box = page.locator("canvas").first.bounding_box(timeout=60_000)
                assert box is not None, "no canvas on the page"
                std, colours = _canvas_stats(page.screenshot(clip=box, timeout=60_000))
                assert std > 10 and colours > 50, (std, colours)

                # Drag the gizmo's first axis arrow with the mouse.
                n0 = viewer.stylus.n_updates
                moved_axis = _drag_gizmo(page, viewer, client, lambda: viewer.stylus.n_updates > n0)
                assert moved_axis is not None, "no drag reached the gizmo's on_update"
                # ... and the arm follows in the server's state.
                deadline = time.monotonic() + 10
                moved = 0.0
                while time.monotonic() < deadline and moved < 0.02:
                    time.sleep(0.1)
                    st = viewer.link.state()
                    assert st is not None
                    moved = float(np.linalg.norm(np.asarray(st.tool_pos) - tool0))
                assert moved >= 0.02, f"the arm moved {moved:.4f} m"
                assert viewer.loop is not None and viewer.loop.stats.counters.get("sent", 0) > 0

                # The accept button reaches the assist queryable.
                button = page.get_by_role("button", name="Accept assistance")
                _retry(lambda: button.click(timeout=30_000))
                deadline = time.monotonic() + 15
                while not intent.requests and time.monotonic() < deadline:
                    time.sleep(0.1)
                assert intent.requests, "the accept request did not reach Keys.assist"
                req = intent.requests[-1]
                assert req.action == "accept" and req.task == viewer.scene.task_names[0]
                page.get_by_text("running").first.wait_for(timeout=30_000)

                # Screenshot (close the software-rendering notice first).
                notice = page.locator("div", has_text="Software WebGL rendering detected")
                try:
                    notice.locator("button").last.click(timeout=5_000)
                except Exception:
                    page.evaluate(
                        """() => document.querySelectorAll('[class*="Notification"]')
                               .forEach(el => { el.style.display = 'none'; })"""
                    )
                client.camera.position = (1.7, -1.5, 1.1)  # a view of the whole scene
                client.camera.look_at = (0.45, 0.0, 0.2)
                time.sleep(2.0)
                shot.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(shot), timeout=60_000)
                assert shot.stat().st_size > 10_000
        finally:
            if intent is not None:
                intent.close()
            if viewer is not None:
                viewer.close()


class GizmoEvents:
    """What the viewer's gizmo reports, seen through a second ``on_update`` handler: the tab
    (viser client id), the phase (``start``, ``update``, ``end``) and the gizmo's position."""

    def __init__(self, gizmo: Any) -> None:
        self.events: list[tuple[int, str, np.ndarray]] = []
        gizmo.on_update(self._on_update)

    def _on_update(self, ev: Any) -> None:
        pos = np.asarray(ev.target.position, float).copy()
        self.events.append((ev.client_id, ev.phase, pos))

    def dragged(self, client_id: int, since: int) -> bool:
        """Whether the tab's drag (updates and its end) reached the viewer after ``since``."""
        phases = {ph for c, ph, _ in self.events[since:] if c == client_id}
        return {"update", "end"} <= phases

    def positions(self, client_id: int, since: int) -> np.ndarray:
        """Where the tab's updates after ``since`` put the gizmo, (n, 3)."""
        pts = [pos for c, ph, pos in self.events[since:] if c == client_id and ph == "update"]
        return np.asarray(pts).reshape(-1, 3)


def _commands_stop(viewer: Any, timeout_s: float = 15.0) -> Any:
    """Wait until no command has reached the server for 0.5 s (the browser stylus goes stale
    1 s after the last drag); the state then."""
    last, since = None, time.monotonic()
    deadline = since + timeout_s
    while time.monotonic() < deadline:
        st = viewer.link.state()
        if st is not None and st.cmd_seq == last:
            if time.monotonic() - since >= 0.5:
                return st
        elif st is not None:
            last, since = st.cmd_seq, time.monotonic()
        time.sleep(0.05)
    raise AssertionError(f"commands still flow after {timeout_s} s")


def _drives(viewer: Any, tab: tuple[Any, Any], gizmo: GizmoEvents, sign: float) -> None:
    """The tab's drag moves the arm: the tab is (or becomes) the driver, the viewer keeps the
    lease, and the joints and the tool follow the gizmo in the server's state."""
    page, client = tab
    st0, pose0 = viewer.link.state(), viewer.stylus.pose
    k = len(gizmo.events)
    reached = lambda: gizmo.dragged(client.client_id, k)  # noqa: E731
    assert _drag_gizmo(page, viewer, client, reached, sign) is not None, "no drag reached it"
    assert _wait(lambda: viewer.driver == client.client_id, 5.0), viewer.driver

    def followed() -> bool:
        st = viewer.link.state()
        moved = np.asarray(st.tool_pos) - st0.tool_pos
        dragged = viewer.stylus.pose[0] - pose0[0]  # where the drag took the gizmo
        return (
            np.abs(np.asarray(st.q) - st0.q).max() > 0.01
            and np.linalg.norm(moved) > 0.015
            and moved @ dragged > 0.8 * np.linalg.norm(moved) * np.linalg.norm(dragged)
        )

    assert _wait(followed, 10.0), (
        "the arm did not follow the driving tab",
        viewer.stylus.pose[0] - pose0[0],
        np.asarray(viewer.link.state().tool_pos) - st0.tool_pos,
    )
    assert viewer.link.state().controller == viewer.client_id


def _watches(viewer: Any, tab: tuple[Any, Any], gizmo: GizmoEvents, sign: float) -> None:
    """The tab's drag does not move the arm: no command reaches the server, the stylus keeps
    the driver's pose, and once the drag ends the gizmo is back at it (for every tab)."""
    page, client = tab
    st0 = _commands_stop(viewer)
    pose0, n0 = viewer.stylus.pose, viewer.stylus.n_updates
    k = len(gizmo.events)
    reached = lambda: gizmo.dragged(client.client_id, k)  # noqa: E731
    assert _drag_gizmo(page, viewer, client, reached, sign) is not None, "no drag reached it"
    assert viewer.driver != client.client_id
    away = np.linalg.norm(gizmo.positions(client.client_id, k) - pose0[0], axis=1).max()
    assert away > 0.02, f"the watching tab moved the gizmo {away:.3f} m only"
    back = lambda: np.allclose(viewer.gizmo.position, pose0[0], atol=1e-6)  # noqa: E731
    assert _wait(back, 5.0), (viewer.gizmo.position, pose0[0])
    deadline = time.monotonic() + 1.0  # a following arm gets commands within a few periods
    while time.monotonic() < deadline:
        st = viewer.link.state()
        assert st.cmd_seq == st0.cmd_seq, "a watching tab's drag sent commands"
        assert np.abs(np.asarray(st.q) - st0.q).max() < 2e-3
        time.sleep(0.05)
    assert viewer.stylus.n_updates == n0 and np.allclose(viewer.stylus.pose[0], pose0[0])
    assert viewer.link.holds_lease


def test_two_tabs_one_driver(tmp_path: Path) -> None:
    """Two tabs of one browser: A drags first and drives, B only watches (its drag leaves the
    arm alone) until it presses *Take control*; once the driving tab closes nobody drives and
    the next tab to drag does. Each tab's panel says whether it drives."""
    from telesdm.client.viewer import Viewer, ViewerConfig

    # Two tabs render in software on a shared machine: a lighter stream (10 Hz) keeps them
    # (and their panels) up to date.
    # The lease stays while nobody drags (release_s=0): this test is about who drives.
    cfg = ViewerConfig(port=free_port(), demo_dir=tmp_path / "demos", update_hz=10.0, release_s=0.0)
    with (
        robot(lockstep=False) as (session, _server),
        Viewer(session, cfg) as viewer,
        _chromium(tmp_path / "chromium-profile", TAB_W, TAB_H) as ctx,
    ):
        gizmo = GizmoEvents(viewer.gizmo)
        st = viewer.link.wait_state(timeout_s=5.0)
        assert st is not None
        tab_a, tab_b = _open_tabs(ctx, viewer, 2)
        (page_a, a), (page_b, b) = tab_a, tab_b
        _aim_camera(a, np.asarray(st.tool_pos, float))
        _aim_camera(b, np.asarray(st.tool_pos, float))
        ida, idb = a.client_id, b.client_id
        page_b.get_by_text(f"(tab {idb}) watches · no tab drives").wait_for(timeout=15_000)
        assert viewer.driver is None

        # A drags first: A drives; B's panel says so.
        _drives(viewer, tab_a, gizmo, sign=1.0)
        page_a.get_by_text(f"(tab {ida}) drives").wait_for(timeout=15_000)
        page_b.get_by_text(f"(tab {idb}) watches · tab {ida} drives").wait_for(timeout=15_000)
        page_b.get_by_text(f"driver tab {ida}").wait_for(timeout=15_000)
        # B's drag is ignored.
        _watches(viewer, tab_b, gizmo, sign=1.0)

        # B presses Take control: now B's drag drives and A's is ignored.
        take = page_b.get_by_role("button", name="Take control")
        _retry(lambda: take.click(timeout=30_000))
        assert _wait(lambda: viewer.driver == idb, 15.0), "Take control did not make B drive"
        page_b.get_by_text(f"(tab {idb}) drives").wait_for(timeout=15_000)
        page_a.get_by_text(f"(tab {ida}) watches · tab {idb} drives").wait_for(timeout=15_000)
        _drives(viewer, tab_b, gizmo, sign=-1.0)
        _watches(viewer, tab_a, gizmo, sign=-1.0)

        # The driving tab closes: nobody drives, the lease stays; A's next drag drives.
        page_b.close()
        assert _wait(lambda: viewer.driver is None, 15.0), "the closed tab still drives"
        page_a.get_by_text(f"(tab {ida}) watches · no tab drives").wait_for(timeout=15_000)
        page_a.get_by_text("driver none").wait_for(timeout=15_000)
        assert viewer.link.state().controller == viewer.client_id
        _drives(viewer, tab_a, gizmo, sign=1.0)
        page_a.get_by_text(f"(tab {ida}) drives").wait_for(timeout=15_000)


def test_reset_view_puts_the_tab_camera_back_on_the_work_cell(tmp_path: Path) -> None:
    """A drag on empty space turns the view (viser keeps it turned); *Reset view* puts this
    tab's camera back where every tab starts, on the work cell (``Viewer.framing``), as the
    page itself reports its camera (``?logCamera``)."""
    from telesdm.client.viewer import Viewer, ViewerConfig
    from telesdm.client.viewer_scene import framing

    cfg = ViewerConfig(port=free_port(), demo_dir=tmp_path / "demos", update_hz=10.0)
    cam = Camera()
    with (
        robot(lockstep=False) as (session, _server),
        Viewer(session, cfg) as viewer,
        _chromium(tmp_path / "chromium-profile") as ctx,
    ):
        assert viewer.framing == framing(viewer.scene)  # the one computation of the framing
        page = ctx.new_page()
        page.on("console", cam.on_console)
        page.goto(viewer.url + "/?logCamera", timeout=60_000)
        page.get_by_text(re.compile(r"this tab \(tab \d+\)")).first.wait_for(timeout=60_000)
        # Until viser's software-rendering notice is closed the canvas ignores the mouse.
        page.locator("#webgl-software-rendering .mantine-Notification-closeButton").click(
            timeout=60_000
        )
        assert _page_wait(page, lambda: cam.framed(viewer.framing), 60), (
            "not framed at first",
            cam.off(viewer.framing),
        )
        st = viewer.link.state()
        assert st is not None
        # Empty space: the upper left of the canvas, far from the gizmo at the tool.
        a = np.array([0.12 * W, 0.12 * H])
        assert np.linalg.norm(a - cam.pixel(np.asarray(st.tool_pos, float))) > 250
        seen = cam.seen
        page.mouse.move(*a)
        page.mouse.down()
        for k in range(1, 11):
            page.mouse.move(*(a + k * np.array([25.0, 8.0])))
        page.mouse.up()
        assert _page_wait(page, lambda: cam.seen > seen and cam.quiet(0.5), 30), (
            "the drag did not turn the view"
        )
        turned = cam.off(viewer.framing)
        assert turned > 0.1, f"the drag turned the view by {turned:.3f} only"
        button = page.get_by_role("button", name="Reset view")
        _retry(lambda: button.click(timeout=30_000))
        assert _page_wait(page, lambda: cam.framed(viewer.framing), 30), (
            f"not back: off by {cam.off(viewer.framing):.3f} (turned {turned:.3f})"
        )
