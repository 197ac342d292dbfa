"""The mobile base on the Zenoh bus (``telesdm server --scene office``, thesis Ch. 8).

:class:`MobileBaseServer` builds the office floor (:class:`~telesdm.mobile.world.OfficeWorld`)
for one day, drives the base along a scripted :class:`~telesdm.mobile.tour.Tour` in real time
and, at its own rate, takes a laser scan and an omni panorama and publishes
:class:`~telesdm.protocol.mobile.EdgeSlices`, :class:`~telesdm.protocol.mobile.LaserScan` and
:class:`~telesdm.protocol.mobile.BaseState` with one ``seq``. A capture that overruns its
period is not made up for: the next one is taken at the next period. See ``docs/mobile.md``.
"""

from __future__ import annotations

import logging
import threading
import time
from types import TracebackType
from typing import Any

import numpy as np

from telesdm.errors import ConfigError
from telesdm.mobile.layout import ROOMS, Room, place_of
from telesdm.mobile.tour import Tour
from telesdm.mobile.visits import Sensing, capture
from telesdm.mobile.world import OfficeWorld
from telesdm.protocol import Headers, encode
from telesdm.protocol.bus import DEFAULT_ENDPOINT, BusScope, new_client_id, zenoh
from telesdm.protocol.mobile import BaseState, EdgeSlices, LaserScan, MobileKeys
from telesdm.server.config import ServerConfig

__all__ = ["MobileBaseServer", "tour_rooms"]

log = logging.getLogger(__name__)


def tour_rooms(names: tuple[str, ...]) -> list[Room]:
    """The rooms of a tour: ``names`` in order, or (empty) all 18 from west to east.

    Raises:
        ConfigError: A name is not a room of the office.
    """
    by_name = {r.name: r for r in ROOMS}
    for name in names:
        if name not in by_name:
            raise ConfigError("office.rooms", name, f"not a room; have {sorted(by_name)}")
    if names:
        return [by_name[n] for n in names]
    return sorted(ROOMS, key=lambda r: Tour.entry(r)[0])


class MobileBaseServer:
    """The base's server: a context manager; :meth:`start` runs the tour in a thread.

    Args:
        cfg: Settings (``cfg.office`` the scene's; ``cfg.bus`` the bus).
        session: An open Zenoh session to use (left open on :meth:`stop`); ``None`` opens one
            from ``cfg.bus`` (listening on ``tcp/127.0.0.1:7447`` without endpoints).
    """

    def __init__(self, cfg: ServerConfig, session: zenoh.Session | None = None) -> None:
        office = cfg.office
        self.cfg = cfg
        self.keys = MobileKeys(cfg.bus.robot)
        self.server_id = new_client_id("base")
        self.tour = Tour(
            tour_rooms(office.rooms),
            speed_m_s=office.speed_m_s,
            turn_deg_s=office.turn_deg_s,
            spin_deg=office.spin_deg,
        )
        self.sensing = Sensing()
        self.world = OfficeWorld(seed=office.seed)
        self.world.set_day(office.day)
        self.world.clear_people()
        for room in ROOMS:  # the tour drives through every door
            self.world.set_door(room.name, True)
        self.headers = Headers(cfg.bus.robot)
        self.captures = 0
        self.overruns = 0
        self.failed = False
        self._stop = threading.Event()
        self._bus = BusScope(session)
        self._pubs: dict[str, Any] = {}
        self._thread: threading.Thread | None = None

    # -- life cycle ------------------------------------------------------------------------
    def __enter__(self) -> MobileBaseServer:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        """Whether the tour thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> MobileBaseServer:
        """Declare the publishers and the liveliness token; run the tour in a thread."""
        if self.running:
            return self
        s, k = self._bus.open(self.cfg.bus.or_default(listen=(DEFAULT_ENDPOINT,))), self.keys
        try:
            self._refuse_second_base()
            self._pubs = {
                "state": s.declare_publisher(k.state),
                "scan": s.declare_publisher(k.scan),
                "edges": s.declare_publisher(k.edges),
            }
            self._bus.add(
                *self._pubs.values(), s.liveliness().declare_token(k.alive("base", self.server_id))
            )
        except BaseException:
            self._close_bus()
            raise
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mobile-base", daemon=True)
        self._thread.start()
        log.info(
            "mobile base %s up: robot=%s office seed %d, day %d, tour of %d rooms (%.0f s), "
            "%g captures/s",
            self.server_id,
            self.cfg.bus.robot,
            self.cfg.office.seed,
            self.cfg.office.day,
            len(self.tour.rooms),
            self.tour.duration_s,
            self.cfg.office.rate_hz,
        )
        return self

    def _refuse_second_base(self) -> None:
        assert self._bus.session is not None
        replies = self._bus.session.liveliness().get(self.keys.alive("base", "*"), timeout=2.0)
        others = [str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None]
        if others:
            raise ConfigError(
                "robot", self.keys.robot, f"a mobile base for this robot is on the bus: {others[0]}"
            )

    def serve_forever(self) -> None:
        """Start (if needed) and block until :meth:`request_stop` or the tour thread dies."""
        self.start()
        while not self._stop.wait(0.2):
            if not self.running:
                break

    def request_stop(self) -> None:
        """Ask :meth:`serve_forever` to return (safe from a signal handler: sets a flag)."""
        self._stop.set()

    def stop(self) -> None:
        """Stop the tour, undeclare everything, close the session if it is ours."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close_bus()
        self.world.close()
        log.info(
            "mobile base %s stopped: %d captures, %d overruns",
            self.server_id,
            self.captures,
            self.overruns,
        )

    def _close_bus(self) -> None:
        self._bus.close()
        self._pubs = {}

    # -- the tour ----------------------------------------------------------------------------
    def _run(self) -> None:
        office = self.cfg.office
        period_s = 1.0 / office.rate_hz
        rng = np.random.default_rng([office.seed, office.day, 7])
        t0 = time.monotonic()
        tick = t0
        try:
            while not self._stop.is_set():
                self.capture_once((time.monotonic() - t0) * office.time_scale, rng)
                tick += period_s
                late = time.monotonic() - tick
                if late > 0:  # overran: the next capture at the next period, none made up
                    self.overruns += 1
                    tick += np.ceil(late / period_s) * period_s
                self._stop.wait(max(0.0, tick - time.monotonic()))
        except Exception:
            self.failed = True
            log.exception("mobile base loop failed")
            self._stop.set()

    def capture_once(self, t_tour_s: float, rng: np.random.Generator) -> int:
        """Move to the tour's pose at ``t_tour_s``, sense, publish; returns the ``seq``."""
        pose = self.tour.pose_at(t_tour_s)
        cap = capture(self.world, self.sensing, pose, rng)
        head = self.headers.next()
        edges = EdgeSlices(
            **head,
            counts=cap.slices.astype(np.float32),
            heading_deg=cap.heading_deg,
            tau_deg=self.sensing.tau_deg,
        )
        scan = LaserScan(
            **head,
            ranges=cap.ranges.astype(np.float32),
            heading_deg=cap.heading_deg,
            max_range_m=self.sensing.laser.max_range_m,
            mount_m=self.sensing.laser.mount_m,
        )
        state = BaseState(
            **head,
            x_m=pose.x_m,
            y_m=pose.y_m,
            heading_deg=pose.heading_deg,
            room=place_of(pose.x_m, pose.y_m),
            day=self.cfg.office.day,
        )
        pubs = self._pubs
        if pubs:
            pubs["edges"].put(encode(edges))
            pubs["scan"].put(encode(scan))
            pubs["state"].put(encode(state))
        self.captures += 1
        return head["seq"]
