"""The browser viewer (viser): the arm and its scene, the operator's panel, the browser stylus.

``Viewer(session, cfg)`` joins the robot's key space on an open Zenoh session and serves a page
(default ``http://127.0.0.1:8080``) with the scene (:mod:`.viewer_scene`), the panel
(:mod:`.viewer_panel`), its actions (:mod:`.viewer_control`: *Home*, *New attempt*, the idle
lease) and a transform gizmo, the browser stylus, that drives the arm through a
:class:`~telesdm.client.teleop.TeleopLoop`. The first tab to drag drives until it closes or
another presses *Take control*; the others watch. ``docs/client.md`` has every rule.
"""

from __future__ import annotations

import logging
import socket
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import viser

from telesdm.client.devices.browser import BrowserStylus, browser_mapping_config
from telesdm.client.teach import DemoRecorder
from telesdm.client.teleop import ServerNotFoundError, TeleopConfig, TeleopLoop
from telesdm.client.viewer_control import ViewerControl, ViewerIntent
from telesdm.client.viewer_panel import Panel
from telesdm.client.viewer_scene import SceneView, frame_camera, reset_view
from telesdm.errors import ConfigError
from telesdm.kinematics import RobotModel, StylusMapping
from telesdm.protocol import ArmState, AssistReply, IntentEstimate, Keys
from telesdm.protocol.bus import new_client_id, zenoh
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene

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
    trail_s: float = field(
        default=8.0, metadata={"help": "the tool trail shows the last this many seconds"}
    )
    force_scale_m_per_n: float = field(
        default=0.01, metadata={"help": "force arrow length per newton, for small forces"}
    )
    force_max_m: float = field(
        default=0.15, metadata={"help": "the force arrow's length for a very large force"}
    )
    release_s: float = field(
        default=5.0,
        metadata={"help": "give the lease up this long after the last drag (0: keep it), s"},
    )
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
        for name in ("force_scale_m_per_n", "force_max_m", "release_s"):
            value = getattr(self, name)
            if not value >= 0:
                raise ConfigError(name, value, "must be >= 0")


def _check_host(host: str) -> None:
    """Raise :class:`ConfigError` unless the viewer can listen on ``host`` (viser would hang)."""
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.bind((host, 0))
    except (OSError, UnicodeError) as exc:
        raise ConfigError("host", host, f"cannot listen there: {exc}") from exc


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
        framing: The camera every tab starts with and *Reset view* returns to.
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
        self.view = SceneView(
            self.server,
            self._urdf_file,
            self.scene,
            self.cfg.trail_s,
            self.cfg.force_scale_m_per_n,
            self.cfg.force_max_m,
        )
        self.framing = frame_camera(self.server, self.scene)
        self.assist_replies: list[AssistReply] = []
        self._driver: int | None = None
        self.stylus = BrowserStylus()
        self.stylus.set_enabled(False)  # no tab drives yet: the first drag holds enable
        self.recorder = DemoRecorder(self.cfg.demo_dir)
        self.intent = ViewerIntent(self.session, self.cfg.robot, client_id=self.client_id)
        self._teardown.append(("intention client", lambda: self.intent.close()))
        self.loop = loop
        if loop is not None:
            loop.acts_for(self.client_id)  # its Accept button accepts for that loop's operator
        self._gizmo_drives = loop is None and self.cfg.drive
        self.control = ViewerControl(self, self.cfg.release_s)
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
        self._teardown.append(("Home", lambda: self.control.join(timeout_s=5.0)))
        self._thread = threading.Thread(target=self._refresh_loop, name="viewer", daemon=True)
        self._thread.start()
        self._teardown.append(("refresh thread", lambda: self._thread.join(timeout=2.0)))

    @property
    def gizmo_drives(self) -> bool:
        """Whether the gizmo drives the arm (else another device's loop, or nobody, does)."""
        return self._gizmo_drives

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

    def _add_gizmo(self) -> None:
        st = self.link.state()
        pos = np.asarray(st.tool_pos, float) if st is not None else np.zeros(3)
        quat = np.asarray(st.tool_quat, float) if st is not None else np.array([1.0, 0, 0, 0])
        self.gizmo = self.server.scene.add_transform_controls(
            "/stylus",
            scale=0.3,
            line_width=4.0,
            position=pos,
            wxyz=quat,
            disable_rotations=True,
            depth_test=False,  # drawn over the arm: always there to take
        )
        self.gizmo.on_update(self.on_gizmo)
        self.server.on_client_disconnect(self._on_disconnect)

    def reset_view(self, client: Any) -> None:
        """Put the camera of one tab (``client``, a viser client) back on the work cell, where
        every tab starts (:attr:`framing`); the other tabs keep their views."""
        if client is not None:
            reset_view(client, self.framing)

    def set_rotation(self, enabled: bool) -> None:
        """Show the gizmo's rotation rings (turn the tool) or hide them (move it only: the
        default, so a drag cannot catch a ring and flip the wrist)."""
        self.gizmo.disable_rotations = not enabled

    def _on_disconnect(self, client: Any) -> None:
        if client.client_id == self._driver:
            log.info("driving tab %s closed", self._driver)
            self._driver = None
            self.stylus.set_enabled(False)  # commands stop; the watchdog holds the arm

    # -- the browser stylus ------------------------------------------------------------------
    def on_gizmo(self, event: Any) -> None:
        """The gizmo's ``on_update`` handler (a test may call it with a stand-in event)."""
        if not self._gizmo_drives or self.control.homing:
            return  # another device drives (or nobody, or Home): the gizmo only shows the tool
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
        self.control.release_if_idle()
        self.panel.update(st)

    def stylus_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The driving device's stylus pose ``(pos (3,), quat (4,))``: the gizmo's when it
        drives, else the last sample of :attr:`loop` (a haptic device); ``None`` without."""
        if self._gizmo_drives:
            return self.stylus.pose
        sample = self.loop.last_sample if self.loop is not None else None
        return None if sample is None else (sample.pos.copy(), sample.quat.copy())

    def _show_state(self, st: ArmState) -> None:
        with self.server.atomic():
            self.view.show(st)
            driving = (
                self._gizmo_drives
                and self.loop is not None
                and self.loop.link.holds_lease
                and self._driver is not None
                and not self.control.homing
            )
            if not driving:
                # The gizmo follows the tool (server-side writes do not fire on_update).
                self.gizmo.position = np.asarray(st.tool_pos, float)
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
