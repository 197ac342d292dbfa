"""The viewer in a real headless browser (Debian chromium driven by playwright).

One page, one robot server (real time) and the viewer on one in-process Zenoh session; the test
plays the intention service: it publishes estimates on ``Keys.intent`` and answers the
``Keys.assist`` queryable, recording what the accept button sends. It drags the gizmo with the
mouse (projecting its handle through the browser's camera), checks the arm moved in the
server's state, and takes a screenshot: into the test's tmp_path, or with
``TELESDM_UPDATE_SCREENSHOT=1`` into docs/img/viewer.png (the one README and docs/client.md use).
"""

from __future__ import annotations

import io
import os
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port

from telesdm.server.bus import BusConfig, open_session
from telesdm.server.protocol import (
    AssistReply,
    AssistRequest,
    IntentEstimate,
    Keys,
    decode,
    encode,
    now_ns,
)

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
SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "img" / "viewer.png"
UPDATE_SCREENSHOT = os.environ.get("TELESDM_UPDATE_SCREENSHOT") == "1"

playwright_api = pytest.importorskip("playwright.sync_api")
if shutil.which(CHROMIUM) is None:
    pytest.skip("Debian chromium is not installed", allow_module_level=True)


def _project(point: np.ndarray, cam: object) -> tuple[float, float]:
    """Pixel of a world point in the page's canvas, from the client's camera (vertical fov)."""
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
    return ((d @ r) / (zc * th * W / H) + 1) / 2 * W, (1 - (d @ u) / (zc * th)) / 2 * H


def _canvas_stats(png: bytes) -> tuple[float, int]:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    colours = len(np.unique((img[::4, ::4] // 8).reshape(-1, 3), axis=0))
    return float(img.std()), colours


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


def test_viewer_in_browser(tmp_path: Path) -> None:
    from telesdm.client.devices.base import quat_to_matrix
    from telesdm.client.viewer import Viewer, ViewerConfig
    from telesdm.server.app import RobotServer, ServerConfig

    session = open_session(BusConfig())
    server = RobotServer(ServerConfig(bus=BusConfig()), session=session).start()
    viewer = None
    intent = None
    demo_dir = tmp_path / "demos"
    shot = SCREENSHOT if UPDATE_SCREENSHOT else tmp_path / "viewer.png"
    try:
        viewer = Viewer(session, ViewerConfig(port=free_port(), demo_dir=demo_dir))
        intent = FakeIntentService(session, viewer.keys, viewer.scene.task_names)
        frames = [0]
        with playwright_api.sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                str(tmp_path / "chromium-profile"),
                executable_path=CHROMIUM,
                headless=True,
                args=ARGS,
                viewport={"width": W, "height": H},
            )
            try:
                page = ctx.new_page()
                page.on(
                    "websocket",
                    lambda ws: ws.on(
                        "framereceived", lambda _f: frames.__setitem__(0, frames[0] + 1)
                    ),
                )
                page.goto(viewer.url, timeout=60_000)
                # The panel appears once the websocket delivered the GUI.
                page.get_by_text("Accept assistance").wait_for(timeout=60_000)
                assert frames[0] > 0, "no websocket frames"
                # The intention panel shows the estimates the service publishes.
                page.get_by_text("p=0.70").first.wait_for(timeout=30_000)
                page.get_by_text("offer").first.wait_for(timeout=30_000)
                deadline = time.monotonic() + 20
                while not viewer.server.get_clients() and time.monotonic() < deadline:
                    time.sleep(0.1)
                client = next(iter(viewer.server.get_clients().values()))
                st0 = viewer.link.state()
                assert st0 is not None
                tool0 = np.asarray(st0.tool_pos, float)
                client.camera.up_direction = (0.0, 0.0, 1.0)
                client.camera.position = tool0 + np.array([-0.9, -0.9, 0.5])
                client.camera.look_at = tool0
                time.sleep(2.0)
                # The robot renders: the canvas is far from blank.
                canvas = page.locator("canvas").first
                std, colours = _canvas_stats(canvas.screenshot(timeout=60_000))
                assert std > 10 and colours > 50, (std, colours)

                # Drag the gizmo's first axis arrow with the mouse.
                rot = quat_to_matrix(np.asarray(viewer.gizmo.wxyz))
                centre = np.asarray(viewer.gizmo.position, float)
                n0 = viewer.stylus.n_updates
                moved_axis = None
                for frac in (0.8, 0.6, 0.95):
                    for axis in range(3):
                        a = np.array(_project(centre + frac * 0.3 * rot[:, axis], client.camera))
                        c = np.array(_project(centre, client.camera))
                        d = (a - c) / np.linalg.norm(a - c)
                        page.mouse.move(*a)
                        page.mouse.down()
                        for k in range(1, 11):
                            page.mouse.move(*(a + d * 6 * k))
                        page.mouse.up()
                        time.sleep(0.5)
                        if viewer.stylus.n_updates > n0:
                            moved_axis = axis
                            break
                    if moved_axis is not None:
                        break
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

                # Screenshot (for README with TELESDM_UPDATE_SCREENSHOT=1; close the
                # software-rendering notice first).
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
                ctx.close()
    finally:
        if intent is not None:
            intent.close()
        if viewer is not None:
            viewer.close()
        server.stop()
        session.close()
