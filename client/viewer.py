"""The browser viewer (viser): the arm, its commanded ghost, the scene, and the operator's panel.

``Viewer(session, cfg)`` joins the robot's key space on an open Zenoh session and serves a page
(default ``http://127.0.0.1:8080``) that shows

- the **actual arm** from the server's :class:`~telesdm.protocol.ArmState` and the
  **commanded arm** as a translucent ghost (``q_cmd``), the scene's fixtures and objects, the
  **tool trail** (where the tool tip was in the last ``trail_s`` seconds) and the contact
  **force vector**;
- a **transform gizmo**, the browser stylus: the tab that drags it drives the arm through
  the normal teleop loop (:class:`~telesdm.client.teleop.TeleopLoop` with a
  :class:`~telesdm.client.devices.browser.BrowserStylus`). Any number of tabs may watch; the
  first tab to drag becomes the driver until it closes or another tab presses *Take control*;
  when a watching tab lets go of the gizmo, it goes back to the driver's pose.
  While the loop does not hold the lease (e.g. assistance runs) the gizmo follows the tool;
- a **panel**: connection, lease, mode, controller, driver and latency, and each tab's own
  line (this tab drives, or watches and which tab drives); live **intention bars** per
  task (probability as the bar; belief and confidence in the label) from ``Keys.intent``; an
  **Accept assistance** button, enabled while the estimate's ``offer`` is true, that sends
  ``accept`` through :class:`~telesdm.protocol.intent_link.IntentClient` and, once the service
  answers ``running``, yields the driving loop's lease (the gizmo's, or a haptic device's loop
  passed as ``loop=``);
  **record / label / teach**: record a demonstration, label it with a known task or a new
  task's name, and save it (see :mod:`telesdm.client.teach`). The stylus channel of a
  demonstration is the driving device's: the gizmo's pose, or the last sample of the loop
  passed as ``loop=``.

Without a robot server within ``server_timeout_s`` the constructor raises
:class:`~telesdm.client.teleop.ServerNotFoundError` (a :class:`~telesdm.errors.TelesdmError`).
"""

from __future__ import annotations

import logging
import socket
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from telesdm.client.devices.browser import BrowserStylus, browser_mapping_config
from telesdm.client.teach import DemoRecorder
from telesdm.client.teleop import ServerNotFoundError, TeleopConfig, TeleopLoop
from telesdm.client.viewer_panel import Panel
from telesdm.errors import ConfigError
from telesdm.kinematics import RobotModel, StylusMapping
from telesdm.protocol import ArmState, AssistReply, IntentEstimate, Keys
from telesdm.protocol.bus import new_client_id, zenoh
from telesdm.protocol.intent_link import IntentClient
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene

__all__ = ["ToolTrail", "Viewer", "ViewerConfig"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class ViewerConfig:
    """Settings of the viewer."""

    robot: str = field(default="pa10", metadata={"help": "robot id"})
    host: str = field(default="127.0.0.1", metadata={"help": "viewer HTTP host"})
    port: int = field(default=8080, metadata={"help": "viewer HTTP port (0: any free port)"})
    drive: bool = field(default=True, metadata={"help": "let the browser gizmo drive the arm"})
    update_hz: float = field(default=30.0, metadata={"help": "viewer refresh rate"})
    trail_s: float = field(
        default=8.0, metadata={"help": "the tool trail shows the last this many seconds"}
    )
    force_scale_m_per_n: float = field(default=0.03, metadata={"help": "force arrow length"})
    demo_dir: Path | None = field(
        default=None, metadata={"help": "where taught demonstrations go (default: cache)"}
    )
    server_timeout_s: float = field(default=10.0, metadata={"help": "wait for the server"})

    def __post_init__(self) -> None:
        for name in ("update_hz", "trail_s", "server_timeout_s"):
            value = getattr(self, name)
            if not value > 0:  # also refuses NaN
                raise ConfigError(name, value, "must be > 0")
        if not 0 <= self.port <= 65535:
            raise ConfigError("port", self.port, "must be in 0..65535 (0: any free port)")
        if not self.force_scale_m_per_n >= 0:
            raise ConfigError("force_scale_m_per_n", self.force_scale_m_per_n, "must be >= 0")


def _check_host(host: str) -> None:
    """Raise :class:`ConfigError` unless the viewer can listen on ``host`` (viser would hang)."""
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.bind((host, 0))
    except (OSError, UnicodeError) as exc:
        raise ConfigError("host", host, f"cannot listen there: {exc}") from exc


class ToolTrail:
    """The tool tip's recent path: points at least ``min_step_m`` apart, none older than
    ``span_s`` (the newest point is always kept).

    Args:
        span_s: How far back the trail reaches, seconds.
        min_step_m: Smallest distance between two points, metres.
        max_points: Bound on the points kept (memory), whatever the motion.

    Example:
        >>> trail = ToolTrail(span_s=1.0)
        >>> trail.add(0.0, np.zeros(3)), trail.add(0.5, np.array([0.01, 0.0, 0.0]))
        (True, True)
        >>> trail.add(2.0, np.array([0.01, 0.0, 0.0])), len(trail)  # the first is too old
        (True, 1)
    """

    def __init__(self, span_s: float, min_step_m: float = 0.002, max_points: int = 10_000):
        self.span_s = span_s
        self.min_step_m = min_step_m
        self._pts: deque[tuple[float, np.ndarray]] = deque(maxlen=max_points)

    def __len__(self) -> int:
        return len(self._pts)

    def add(self, t: float, pos: np.ndarray) -> bool:
        """Offer the tool position ``pos`` (3,), metres, at time ``t``, seconds.

        Returns:
            Whether the trail changed (a point added or one dropped).
        """
        changed = False
        if not self._pts or np.linalg.norm(self._pts[-1][1] - pos) > self.min_step_m:
            self._pts.append((t, np.asarray(pos, float).copy()))
            changed = True
        while len(self._pts) > 1 and self._pts[0][0] < t - self.span_s:
            self._pts.popleft()
            changed = True
        return changed

    @property
    def points(self) -> np.ndarray:
        """The points, oldest first, array of shape (n_points, 3), metres."""
        return np.asarray([p for _, p in self._pts]).reshape(-1, 3)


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

        _check_host(self.cfg.host)  # before waiting for the server: a typo fails at once
        if not self.link.wait_for_server(self.cfg.server_timeout_s):
            raise ServerNotFoundError(self.cfg.robot, self.cfg.server_timeout_s)
        self.info = self.link.info(timeout_s=self.cfg.server_timeout_s)
        self.scene = Scene.from_dict(self.info.scene) if self.info.scene else Scene.load()
        self._urdf_file = self._write_urdf(self.info.urdf)
        self.server = viser.ViserServer(host=self.cfg.host, port=self.cfg.port, verbose=False)
        self._teardown.append(("viser server", lambda: self.server.stop()))
        if self.cfg.port and self.server.get_port() != self.cfg.port:
            log.warning("port %d is in use: serving on %d", self.cfg.port, self.server.get_port())
        self.url = f"http://{self.cfg.host}:{self.server.get_port()}"
        urdf = yourdfpy.URDF.load(str(self._urdf_file))
        ghost = yourdfpy.URDF.load(str(self._urdf_file))
        self.arm = ViserUrdf(self.server, urdf, root_node_name="/arm")
        self.ghost = ViserUrdf(
            self.server, ghost, root_node_name="/ghost", mesh_color_override=(0.3, 0.6, 1.0, 0.3)
        )
        self._add_scene()
        self.assist_replies: list[AssistReply] = []
        self._trail = ToolTrail(self.cfg.trail_s)
        self._driver: int | None = None
        self.stylus = BrowserStylus()
        self.stylus.set_enabled(False)  # no tab drives yet: the first drag holds enable
        self.recorder = DemoRecorder(self.cfg.demo_dir)
        self.intent = IntentClient(self.session, self.cfg.robot, client_id=self.client_id)
        self._teardown.append(("intention client", lambda: self.intent.close()))
        self.loop = loop
        if loop is not None:
            loop.acts_for(self.client_id)  # its Accept button accepts for that loop's operator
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
            # A watching tab: only the driver moves the arm. viser moves the shared gizmo with
            # the watcher's mouse in every tab; when the watcher lets go, put it back at the
            # driver's pose, or the driver's next drag would start there and the arm would
            # jump. (Not on each update: viser's re-broadcast of the update, which skips the
            # watcher, can supersede that write in its send buffer.)
            pose = self.stylus.pose
            if getattr(event, "phase", "end") == "end" and pose is not None:
                self.gizmo.position = pose[0]
                self.gizmo.wxyz = pose[1]
            return
        target = event.target
        self.stylus.set_enabled(True)
        self.stylus.set_pose(np.asarray(target.position, float), np.asarray(target.wxyz, float))

    @property
    def driver(self) -> int | None:
        """The viser client id of the driving tab, or ``None`` while no tab drives."""
        return self._driver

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
            self.recorder.add(st, self.stylus_pose())
        self.panel.update(st)

    def stylus_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The driving device's stylus pose ``(pos (3,), quat (4,))``: the gizmo's when it
        drives, else the last sample of :attr:`loop` (a haptic device); ``None`` without."""
        if self._gizmo_drives:
            return self.stylus.pose
        sample = self.loop.last_sample if self.loop is not None else None
        return None if sample is None else (sample.pos.copy(), sample.quat.copy())

    def _show_state(self, st: ArmState) -> None:
        sc = self.server.scene
        tool = np.asarray(st.tool_pos, float)
        with self.server.atomic():
            self.arm.update_cfg(np.asarray(st.q, float))
            self.ghost.update_cfg(np.asarray(st.q_cmd, float))
            if self._trail.add(time.monotonic(), tool):
                pts = self._trail.points
                if len(pts) >= 2:
                    seg = np.stack([pts[:-1], pts[1:]], axis=1)  # (n - 1, 2, 3)
                    sc.add_line_segments("/trail", seg, colors=(255, 140, 0), thickness=0.004)
                else:  # the arm stood still for trail_s: nothing to draw
                    sc.add_line_segments(
                        "/trail", np.zeros((1, 2, 3)), colors=(255, 140, 0), visible=False
                    )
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
