"""The browser viewer (viser): the arm, its commanded ghost, the scene, and the operator's panel.

``Viewer(session, cfg)`` joins the robot's key space on an open Zenoh session and serves a page
(default ``http://127.0.0.1:8080``) that shows

- the **actual arm** from the server's :class:`~telesdm.server.protocol.ArmState` and the
  **commanded arm** as a translucent ghost (``q_cmd``), the scene's fixtures and objects, the
  **tool trail** and the contact **force vector**;
- a **transform gizmo**, the browser stylus: the tab that drags it drives the arm through
  the normal teleop loop (:class:`~telesdm.client.teleop.TeleopLoop` with a
  :class:`~telesdm.client.devices.browser.BrowserStylus`). Any number of tabs may watch; the
  first tab to drag becomes the driver until it closes or another tab presses *Take control*.
  While the loop does not hold the lease (e.g. assistance runs) the gizmo follows the tool;
- a **panel**: connection, lease, mode, controller and latency; live **intention bars** per
  task (probability as the bar; belief and confidence in the label) from ``Keys.intent``; an
  **Accept assistance** button, enabled while the estimate's ``offer`` is true, that sends
  ``accept`` through :class:`~telesdm.memory.intent_client.IntentClient` and, once the service
  answers ``running``, yields the driving loop's lease (the gizmo's, or a haptic device's loop
  passed as ``loop=``);
  **record / label / teach**: record a demonstration, label it with a known task or a new
  task's name, and save it (see :mod:`telesdm.client.teach`).
"""

from __future__ import annotations

import logging
import tempfile
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.client.devices.browser import BrowserStylus, browser_mapping_config
from telesdm.client.teach import DemoRecorder
from telesdm.client.teleop import TeleopConfig, TeleopLoop
from telesdm.server.bus import new_client_id, zenoh
from telesdm.server.protocol import ArmState, AssistReply, IntentEstimate, Keys
from telesdm.server.scene import Scene

__all__ = ["Viewer", "ViewerConfig"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class ViewerConfig:
    """Settings of the viewer."""

    robot: str = field(default="pa10", metadata={"help": "robot id"})
    host: str = field(default="127.0.0.1", metadata={"help": "viewer HTTP host"})
    port: int = field(default=8080, metadata={"help": "viewer HTTP port (0: any free port)"})
    drive: bool = field(default=True, metadata={"help": "let the browser gizmo drive the arm"})
    update_hz: float = field(default=30.0, metadata={"help": "viewer refresh rate"})
    trail_s: float = field(default=8.0, metadata={"help": "length of the tool trail"})
    force_scale_m_per_n: float = field(default=0.03, metadata={"help": "force arrow length"})
    demo_dir: Path | None = field(
        default=None, metadata={"help": "where taught demonstrations go (default: cache)"}
    )
    server_timeout_s: float = field(default=10.0, metadata={"help": "wait for the server"})


class Viewer:
    """The viser viewer of one robot. A context manager; :meth:`close` stops it.

    Args:
        session: An open Zenoh session (left open by :meth:`close`).
        cfg: Settings.
        teleop: Teleop settings of the browser-stylus loop (``drive=True`` without ``loop``).
        loop: A teleop loop that drives the arm from another device (a haptic stylus). The
            viewer then does not drive from the gizmo; *Accept assistance* yields this loop's
            lease. The caller starts and stops it.

    Attributes:
        url: The page's address, e.g. ``http://127.0.0.1:8080``.
        stylus: The browser stylus device the gizmo feeds.
        loop: The teleop loop whose lease *Accept* yields: the gizmo's (``drive=True``), the
            one passed in, or ``None``.
        intent: The viewer's client of the intention service.
        assist_replies: Replies received for accept requests (newest last).
    """

    def __init__(
        self,
        session: zenoh.Session,
        cfg: ViewerConfig | None = None,
        teleop: TeleopConfig | None = None,
        loop: TeleopLoop | None = None,
    ) -> None:
        from telesdm.server.link import RobotLink

        self.cfg = cfg or ViewerConfig()
        self.session = session
        self.keys = Keys(self.cfg.robot)
        self.client_id = new_client_id("viewer")
        self._closed = threading.Event()
        # What close() undoes, in reverse order; filled as each part comes up, so a failure
        # half-way through the construction tears down exactly what exists.
        self._teardown: list[tuple[str, Callable[[], None]]] = []
        self.link = RobotLink(session, robot=self.cfg.robot, client_id=self.client_id)
        self._teardown.append(("link", lambda: self.link.close()))
        try:
            self._build(teleop, loop)
        except BaseException:
            self._close_parts()
            raise
        log.info("viewer at %s", self.url)

    def _build(self, teleop: TeleopConfig | None, loop: TeleopLoop | None) -> None:
        import viser
        import yourdfpy
        from viser.extras import ViserUrdf

        from telesdm.client.viewer_panel import Panel
        from telesdm.kinematics import StylusMapping
        from telesdm.memory.intent_client import IntentClient

        if not self.link.wait_for_server(self.cfg.server_timeout_s):
            raise ConnectionError(f"no robot server {self.cfg.robot!r}")
        self.info = self.link.info(timeout_s=self.cfg.server_timeout_s)
        self.scene = Scene.from_dict(self.info.scene) if self.info.scene else Scene.load()
        self._urdf_file = self._write_urdf(self.info.urdf)
        self.server = viser.ViserServer(host=self.cfg.host, port=self.cfg.port, verbose=False)
        self._teardown.append(("viser server", lambda: self.server.stop()))
        self.url = f"http://{self.cfg.host}:{self.server.get_port()}"
        urdf = yourdfpy.URDF.load(str(self._urdf_file))
        ghost = yourdfpy.URDF.load(str(self._urdf_file))
        self.arm = ViserUrdf(self.server, urdf, root_node_name="/arm")
        self.ghost = ViserUrdf(
            self.server, ghost, root_node_name="/ghost", mesh_color_override=(0.3, 0.6, 1.0, 0.3)
        )
        self._add_scene()
        self.assist_replies: list[AssistReply] = []
        self._trail: deque[np.ndarray] = deque(maxlen=max(2, int(self.cfg.trail_s * 10)))
        self._driver: int | None = None
        self.stylus = BrowserStylus()
        self.stylus.set_enabled(False)  # no tab drives yet: the first drag holds enable
        self.recorder = DemoRecorder(self.cfg.demo_dir)
        self.intent = IntentClient(self.session, self.cfg.robot, client_id=self.client_id)
        self._teardown.append(("intention client", lambda: self.intent.close()))
        self.loop = loop
        self._gizmo_drives = loop is None and self.cfg.drive
        self.panel = Panel(self)
        self._add_gizmo()
        if self._gizmo_drives:
            mcfg = browser_mapping_config()
            own = TeleopLoop(
                self.link,
                self.stylus,
                config=teleop or TeleopConfig(acquire_on_start=False),
                mapping_factory=lambda: StylusMapping(mcfg),
            )
            st = self.link.state() or self.link.wait_state(timeout_s=2.0)
            if st is not None:
                self.stylus.set_pose(
                    np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float)
                )
            self._teardown.append(("teleop loop", lambda: own.stop()))
            own.start()
            self.loop = own
        self._thread = threading.Thread(target=self._refresh_loop, name="viewer", daemon=True)
        self._thread.start()
        self._teardown.append(("refresh thread", lambda: self._thread.join(timeout=2.0)))

    @property
    def estimate(self) -> IntentEstimate | None:
        """The latest intention estimate, or ``None``."""
        return self.intent.latest

    @property
    def assist_status(self) -> AssistReply | None:
        """The latest completion status on ``Keys.assist_status``, or ``None``."""
        return self.intent.status

    # -- setup -------------------------------------------------------------------------------
    def _write_urdf(self, text: str) -> Path:
        if not text:
            from telesdm.kinematics import RobotModel

            return RobotModel.pa10().urdf_path
        self._tmpdir = tempfile.TemporaryDirectory(prefix="telesdm-viewer-")
        self._teardown.append(("URDF copy", self._tmpdir.cleanup))
        path = Path(self._tmpdir.name) / "robot.urdf"
        path.write_text(text)
        return path

    def _add_scene(self) -> None:
        sc = self.server.scene
        sc.add_grid("/floor", width=3.0, height=3.0, position=(0.5, 0.0, self.scene.floor_z))
        for fx in self.scene.fixtures:
            sc.add_box(
                f"/scene/{fx.name}",
                color=_rgb(fx.rgba),
                dimensions=fx.size,
                position=fx.center,
            )
        for obj in self.scene.objects:
            sc.add_icosphere(
                f"/scene/{obj.name}",
                radius=obj.radius,
                color=_rgb(obj.rgba),
                position=obj.center,
            )
            sc.add_label(
                f"/scene/{obj.name}/label", obj.name, position=(0.0, 0.0, obj.radius + 0.03)
            )

    def _add_gizmo(self) -> None:
        st = self.link.state()
        pos = np.asarray(st.tool_pos, float) if st is not None else np.zeros(3)
        quat = np.asarray(st.tool_quat, float) if st is not None else np.array([1.0, 0, 0, 0])
        self.gizmo = self.server.scene.add_transform_controls(
            "/stylus", scale=0.3, line_width=4.0, position=pos, wxyz=quat
        )
        self.gizmo.on_update(self.on_gizmo)
        self.server.on_client_disconnect(self._on_disconnect)

    def _on_disconnect(self, client: Any) -> None:
        if client.client_id == self._driver:
            log.info("driving tab %s closed", self._driver)
            self._driver = None
            self.stylus.set_enabled(False)  # commands stop; the watchdog holds the arm

    # -- the browser stylus ------------------------------------------------------------------
    def on_gizmo(self, event: Any) -> None:
        """The gizmo's ``on_update`` handler (a test may call it with a stand-in event)."""
        if not self._gizmo_drives:
            return  # another device drives (or nobody): the gizmo only shows the tool
        client_id = getattr(event, "client_id", None)
        if self._driver is None:
            self._driver = client_id
        if client_id is not None and client_id != self._driver:
            return  # a watching tab: only the driver moves the arm
        target = event.target
        self.stylus.set_enabled(True)
        self.stylus.set_pose(np.asarray(target.position, float), np.asarray(target.wxyz, float))

    def take_control(self, client_id: int | None) -> None:
        """Make ``client_id``'s tab the driver."""
        self._driver = client_id

    # -- assistance ------------------------------------------------------------------------
    def accept_assistance(
        self, task: str | None = None, timeout_s: float = 2.0
    ) -> AssistReply | None:
        """Accept the offered completion of ``task`` (default: the latest estimate's label).

        Sends ``AssistRequest(action="accept")`` through :attr:`intent` first and yields the
        loop's lease only when the service answers ``running`` (it then waits a few seconds for
        the lease). Without an answer, or with ``failed``, the operator keeps the lease.

        Returns:
            The service's reply, or ``None`` if no service answered within ``timeout_s``.
        """
        if task is None:
            est = self.intent.latest
            task = est.label if est is not None else ""
        rep = self.intent.accept(task, timeout_s=timeout_s)
        if rep is None:
            return None
        self.assist_replies.append(rep)
        if rep.state == "running" and self.loop is not None:
            self.loop.yield_lease()  # the service takes the lease to complete the task
        return rep

    # -- refresh -----------------------------------------------------------------------------
    def _refresh_loop(self) -> None:
        period = 1.0 / self.cfg.update_hz
        while not self._closed.wait(period):
            try:
                self.refresh()
            except Exception:
                log.exception("viewer refresh failed")

    def refresh(self) -> None:
        """Update the scene and the panel from the latest state and estimate."""
        st = self.link.state()
        if st is not None:
            self._show_state(st)
            self.recorder.add(st, self.stylus.pose)
        self.panel.update(st)

    def _show_state(self, st: ArmState) -> None:
        sc = self.server.scene
        tool = np.asarray(st.tool_pos, float)
        with self.server.atomic():
            self.arm.update_cfg(np.asarray(st.q, float))
            self.ghost.update_cfg(np.asarray(st.q_cmd, float))
            if not self._trail or np.linalg.norm(self._trail[-1] - tool) > 0.002:
                self._trail.append(tool)
            if len(self._trail) >= 2:
                pts = np.asarray(self._trail)
                seg = np.stack([pts[:-1], pts[1:]], axis=1)  # (n - 1, 2, 3)
                sc.add_line_segments("/trail", seg, colors=(255, 140, 0), thickness=0.004)
            force = np.asarray(st.force, float)
            tip = tool + self.cfg.force_scale_m_per_n * force
            sc.add_line_segments(
                "/force",
                np.array([[tool, tip]]),
                colors=(220, 30, 30),
                thickness=0.008,
                visible=bool(np.linalg.norm(force) > 1e-3),
            )
            driving = (
                self._gizmo_drives
                and self.loop is not None
                and self.loop.link.holds_lease
                and self._driver is not None
            )
            if not driving:
                # The gizmo follows the tool (server-side writes do not fire on_update).
                self.gizmo.position = tool
                self.gizmo.wxyz = np.asarray(st.tool_quat, float)

    # -- lifecycle ---------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the refresh thread and the viewer's own teleop loop, close the intention
        client, the page and the link. Every part is closed even if another one fails."""
        if self._closed.is_set():
            return
        self._closed.set()
        self._close_parts()

    def _close_parts(self) -> None:
        self._closed.set()
        while self._teardown:
            what, close = self._teardown.pop()
            try:
                close()
            except Exception:
                log.exception("viewer: closing the %s failed", what)

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _rgb(rgba: tuple[float, ...]) -> tuple[int, int, int]:
    return (int(255 * rgba[0]), int(255 * rgba[1]), int(255 * rgba[2]))
