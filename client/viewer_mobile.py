"""The browser view of the mobile base (``telesdm client --scene office``): base, scan, belief.

:class:`MobileViewer` follows ``telesdm/<robot>/base/`` (:mod:`telesdm.protocol.mobile`) and
draws, in a viser page, the base as a box with its heading, its trail, the latest laser scan
as points in the world (each beam from its scanner, at the pose of the scan's ``seq``; the
last few in grey) and a panel with the room belief of Eq. 8.5: the best room, its confidence, the true room the
simulator reports and a bar per room. Callbacks only decode and keep the newest message; a
refresh thread draws at ``refresh_hz``. It watches only: the base drives its own tour.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from typing import Any

import numpy as np
import viser

from telesdm.protocol import decode
from telesdm.protocol.bus import zenoh
from telesdm.protocol.mobile import (
    BaseState,
    LaserScan,
    MobileKeys,
    RoomBelief,
    beam_angles_deg,
)

__all__ = ["MobileViewer", "belief_markdown", "scan_points"]

log = logging.getLogger(__name__)

BASE_SIZE_M = (0.42, 0.42, 1.0)
SCAN_HEIGHT_M = 0.3
TRAIL = 600
MAP_SCANS = 30
"""Earlier scans kept, in grey, under the newest: the walls the base has seen lately."""
SCAN_RGB = (230, 30, 30)
MAP_RGB = (150, 150, 150)


def scan_points(scan: LaserScan, pose: BaseState) -> np.ndarray:
    """The world points the beams hit, shape (n_hits, 3); beams that hit nothing are left out.

    Each beam starts at its scanner (front: ``+mount_m`` on the robot's axis, back:
    ``-mount_m``) and its angle is taken from the true heading of ``pose``.
    """
    angles = np.radians(beam_angles_deg() + pose.heading_deg)  # (722,) world frame
    h = math.radians(pose.heading_deg)
    side = np.where(np.arange(len(angles)) < len(angles) // 2, 1.0, -1.0)
    x0 = pose.x_m + side * scan.mount_m * math.cos(h)
    y0 = pose.y_m + side * scan.mount_m * math.sin(h)
    hit = scan.ranges < scan.max_range_m - 1e-3
    r = scan.ranges[hit]
    pts = np.stack(
        [
            x0[hit] + r * np.cos(angles[hit]),
            y0[hit] + r * np.sin(angles[hit]),
            np.full(len(r), SCAN_HEIGHT_M),
        ],
        axis=1,
    )
    return pts.astype(np.float32)


def belief_markdown(belief: RoomBelief | None, truth: str, n_bars: int = 8) -> str:
    """The panel's text: best room, confidence, the truth, and the top rooms' bars.

    >>> b = RoomBelief(robot="b", seq=1, stamp_ns=0, scan_seq=1, rooms=["Lab 1", "Office 1"],
    ...                belief=np.array([0.4, 0.6]), theta=np.array([3.0, 2.0]),
    ...                best="Office 1", confidence=0.33)
    >>> print(belief_markdown(b, "Office 1").splitlines()[0])
    **room** Office 1 (confidence 0.33) -- true room: Office 1 (right)
    """
    if belief is None:
        return "**room** no belief yet (is `telesdm localise` running?)"
    verdict = "" if not truth else (" (right)" if truth == belief.best else " (wrong)")
    lines = [
        f"**room** {belief.best} (confidence {belief.confidence:.2f}) -- "
        f"true room: {truth or 'between places'}{verdict}",
        "",
    ]
    values = np.asarray(belief.belief, dtype=np.float64)
    uniform = 1.0 / max(len(values), 1)
    order = np.argsort(-values, kind="stable")[:n_bars]
    for k in order:
        # Eq. 8.5 is flat (a clear winner scores ~1.04 x uniform): bars show the lead over it
        lead = max(0.0, values[k] / uniform - 1.0)
        bar = "#" * min(20, round(lead * 200))
        lines.append(f"`{belief.rooms[k]:<10} {values[k]:.4f} {bar}`  ")
    return "\n".join(lines)


class MobileViewer:
    """The mobile base's page (see the module docstring). Close it with :meth:`close`.

    Args:
        session: An open Zenoh session (left open).
        robot: Robot id of the base.
        host, port: Where to serve the page (port 0: any free port).
        refresh_hz: How often the page is redrawn.
    """

    def __init__(
        self,
        session: zenoh.Session,
        robot: str,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        refresh_hz: float = 10.0,
    ) -> None:
        self.keys = MobileKeys(robot)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.url = f"http://{host}:{self.server.get_port()}"
        self._lock = threading.Lock()
        self._states: deque[BaseState] = deque(maxlen=64)
        self._scan: LaserScan | None = None
        self._belief: RoomBelief | None = None
        self._dirty = False
        self.drawn = 0
        self._trail: deque[tuple[float, float]] = deque(maxlen=TRAIL)
        self._map: deque[np.ndarray] = deque(maxlen=MAP_SCANS)
        self._last_scan_seq = -1
        scene = self.server.scene
        scene.add_grid("/floor", width=44.0, height=20.0, position=(20.0, 0.0, 0.0))
        self.base = scene.add_box("/base", color=(60, 60, 70), dimensions=BASE_SIZE_M)
        self.heading = scene.add_frame("/base/heading", axes_length=0.6, axes_radius=0.02)
        self.map = scene.add_point_cloud(
            "/map", np.zeros((1, 3), np.float32), MAP_RGB, point_size=0.06
        )
        self.scan = scene.add_point_cloud(
            "/scan", np.zeros((1, 3), np.float32), SCAN_RGB, point_size=0.12
        )
        self.trail = scene.add_point_cloud(
            "/trail", np.zeros((1, 3), np.float32), (60, 120, 220), point_size=0.04
        )
        self.panel = self.server.gui.add_markdown(belief_markdown(None, ""))
        self.server.initial_camera.position = (20.0, -14.0, 22.0)
        self.server.initial_camera.look_at = (20.0, 0.0, 0.0)
        self.server.on_client_connect(self._frame_client)
        self._subs = [
            session.declare_subscriber(self.keys.state, self._on_state),
            session.declare_subscriber(self.keys.scan, self._on_scan),
            session.declare_subscriber(self.keys.belief, self._on_belief),
        ]
        self._stop = threading.Event()
        self._period_s = 1.0 / refresh_hz
        self._thread = threading.Thread(target=self._refresh, name="mobile-viewer", daemon=True)
        self._thread.start()

    # -- callbacks: decode, keep the newest ----------------------------------------------------
    def _take(self, sample: zenoh.Sample) -> Any:
        try:
            return decode(sample.payload.to_bytes())
        except Exception as exc:  # a callback must never die silently
            log.warning("refused a message on %s: %s", sample.key_expr, exc)
            return None

    def _on_state(self, sample: zenoh.Sample) -> None:
        msg = self._take(sample)
        if isinstance(msg, BaseState):
            with self._lock:
                self._states.append(msg)
                self._dirty = True

    def _on_scan(self, sample: zenoh.Sample) -> None:
        msg = self._take(sample)
        if isinstance(msg, LaserScan):
            with self._lock:
                self._scan, self._dirty = msg, True

    def _on_belief(self, sample: zenoh.Sample) -> None:
        msg = self._take(sample)
        if isinstance(msg, RoomBelief):
            with self._lock:
                self._belief, self._dirty = msg, True

    # -- drawing --------------------------------------------------------------------------------
    def _frame_client(self, client: Any) -> None:
        """Point a new tab's camera at the base, from behind and above (the floor is 40 m)."""
        with self._lock:
            state = self._states[-1] if self._states else None
        x, y = (state.x_m, state.y_m) if state is not None else (20.0, 0.0)
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = (x - 4.0, y - 7.0, 9.0)
        client.camera.look_at = (x, y, 0.0)

    def _refresh(self) -> None:
        while not self._stop.wait(self._period_s):
            try:
                self.draw()
            except Exception:
                log.exception("mobile viewer refresh failed")

    def draw(self) -> bool:
        """Draw what arrived since the last draw; returns whether anything was drawn."""
        with self._lock:
            if not self._dirty or not self._states:
                return False
            self._dirty = False
            state = self._states[-1]
            scan, belief = self._scan, self._belief
            by_seq = {s.seq: s for s in self._states}
        h = math.radians(state.heading_deg)
        wxyz = (math.cos(h / 2), 0.0, 0.0, math.sin(h / 2))
        self._trail.append((state.x_m, state.y_m))
        trail = np.array([(x, y, 0.02) for x, y in self._trail], np.float32)
        truth = state.room
        if belief is not None:  # the truth of the capture the belief is about
            about = by_seq.get(belief.scan_seq)
            truth = about.room if about is not None else truth
        with self.server.atomic():
            self.base.position = (state.x_m, state.y_m, BASE_SIZE_M[2] / 2)
            self.base.wxyz = wxyz
            self.trail.points = trail
            self.trail.colors = np.tile(np.array([60, 120, 220], np.uint8), (len(trail), 1))
            if scan is not None and scan.seq != self._last_scan_seq:
                self._last_scan_seq = scan.seq
                pts = scan_points(scan, by_seq.get(scan.seq, state))
                if len(pts):
                    self.scan.points = pts
                    self.scan.colors = np.tile(np.array(SCAN_RGB, np.uint8), (len(pts), 1))
                    self._map.append(pts)
                    seen = np.concatenate(self._map)
                    self.map.points = seen
                    self.map.colors = np.tile(np.array(MAP_RGB, np.uint8), (len(seen), 1))
            self.panel.content = belief_markdown(belief, truth)
        self.drawn += 1
        return True

    def close(self) -> None:
        """Stop drawing, undeclare the subscribers, stop the page (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=5.0)
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # closed with its session already
                pass
        self.server.stop()

    def __enter__(self) -> MobileViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
