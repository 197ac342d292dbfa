"""The robot server: the simulated PA10-6C on the Zenoh bus (``telesdm server``).

:class:`RobotServer` declares the server's Zenoh entities -- the state and health publishers,
the command subscriber, the ``lease``, ``info`` and ``health`` queryables, its liveliness token
-- and runs the :class:`~telesdm.server.pacing.Pacer` loop in a background thread. Its
callbacks only decode and hand over. How it works and how fast: ``docs/server.md``.
"""

from __future__ import annotations

import logging
import sys
import threading
from types import TracebackType

import numpy as np

from telesdm.protocol import Keys, encode
from telesdm.protocol.bus import (
    DEFAULT_ENDPOINT,
    REALTIME_TUNING,
    BusScope,
    new_client_id,
    zenoh,
)
from telesdm.protocol.lease_key import TAG_BYTES
from telesdm.protocol.scene import Scene
from telesdm.server.config import ServerConfig
from telesdm.server.control import ArmControl
from telesdm.server.health import Counters, LoopStats
from telesdm.server.lease import LeaseManager, answer_lease_request
from telesdm.server.pacing import Pacer
from telesdm.server.presence import note_presence, refuse_second_server
from telesdm.server.reporting import Reporter
from telesdm.server.safety import CommandFilter, Screened
from telesdm.server.sim import ArmSim

__all__ = ["RobotServer"]

log = logging.getLogger(__name__)


class RobotServer:
    """The robot server. A context manager; :meth:`start` runs it in a background thread.

    Args:
        cfg: Settings.
        session: An open Zenoh session to use (it is left open on :meth:`stop`); ``None``
            opens one from ``cfg.bus`` and closes it on :meth:`stop`.

    Example::

        with RobotServer(ServerConfig(lockstep=True), session) as server:
            ...   # clients talk to it over the bus
    """

    def __init__(self, cfg: ServerConfig, session: zenoh.Session | None = None) -> None:
        self.cfg = cfg
        self.keys = Keys(cfg.bus.robot)
        self.server_id = new_client_id("server")
        self.scene = Scene.load(cfg.scene)
        self.sim = ArmSim(
            self.scene, physics_hz=cfg.physics_hz, urdf_path=cfg.urdf, q_home=cfg.q_home
        )
        lim = self.sim.limits
        self.counters = Counters()
        self.leases = LeaseManager(max_ms=cfg.lease_max_ms)
        self.filter = CommandFilter(
            robot=cfg.bus.robot,
            leases=self.leases,
            q_min=lim.q_min,
            q_max=lim.q_max,
            counters=self.counters,
            max_age_ms=cfg.max_command_age_ms,
        )
        self.stats = LoopStats()
        self.control = ArmControl(self.sim, self.leases, self.counters, watchdog_ms=cfg.watchdog_ms)
        self.reporter = Reporter(
            cfg.bus.robot,
            sim=self.sim,
            scene=self.scene,
            control=self.control,
            counters=self.counters,
            stats=self.stats,
            state_rate_hz=cfg.rate_hz,
        )
        self.pacer = Pacer(
            cfg,
            sim=self.sim,
            control=self.control,
            commands=self.filter,
            reporter=self.reporter,
            counters=self.counters,
            stats=self.stats,
        )
        self._bus = BusScope(session)
        self._thread: threading.Thread | None = None
        self._saved_switch_interval_s: float | None = None

    # -- life cycle --------------------------------------------------------------------------

    def __enter__(self) -> RobotServer:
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
        """Whether the loop thread runs."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def failed(self) -> bool:
        """Whether the loop died of an exception (``main`` then exits with 1)."""
        return self.pacer.failed

    @property
    def mode(self) -> str:
        """``idle``, ``teleop``, ``assist`` or ``hold``."""
        return self.control.mode

    def start(self) -> RobotServer:
        """Declare the Zenoh entities and run the loop in a background thread."""
        if self.running:
            return self
        if self._bus.session is None:
            # No endpoint and no Zenoh file: listen on the default (a file's endpoints stay).
            bus = self.cfg.bus.or_default(listen=(DEFAULT_ENDPOINT,))
            self._bus.open(bus, REALTIME_TUNING if bus.zenoh_config is None else None)
        try:
            self.check_bus()
            self._declare()
        except BaseException:  # ConfigError, or Ctrl-C during start: leave nothing open
            self._bus.close()
            raise
        if self.cfg.switch_interval_ms > 0:
            self._saved_switch_interval_s = sys.getswitchinterval()
            sys.setswitchinterval(self.cfg.switch_interval_ms * 1e-3)
        self.pacer.stop.clear()
        self._thread = threading.Thread(target=self.pacer.run, name="robot-server", daemon=True)
        self._thread.start()
        log.info(
            "robot server %s up: robot=%s rate=%g Hz physics=%g Hz %s",
            self.server_id,
            self.cfg.bus.robot,
            self.cfg.rate_hz,
            self.cfg.physics_hz,
            "lockstep" if self.cfg.lockstep else "real-time",
        )
        return self

    def check_bus(self) -> None:
        """Raise :class:`~telesdm.errors.ConfigError` if another server for this robot is on
        the bus: two would interleave their states and grant leases independently.

        :meth:`start` calls it; with a session given, it can be called earlier (the demo does,
        before its first run records for minutes).
        """
        if self._bus.session is None:
            return  # start() opens the session and checks then
        bus = self.cfg.bus
        joining = bool(bus.connect) or bus.zenoh_config is not None
        refuse_second_server(self._bus.session, self.keys, joining=joining)

    def _declare(self) -> None:
        s, k = self._bus.session, self.keys
        assert s is not None
        congestion = (
            zenoh.CongestionControl.BLOCK
            if self.cfg.state_congestion == "block" or self.cfg.lockstep
            else zenoh.CongestionControl.DROP
        )
        state_pub = s.declare_publisher(
            k.state, express=True, congestion_control=congestion, priority=zenoh.Priority.REAL_TIME
        )
        health_pub = s.declare_publisher(k.health)
        self.reporter.bind(state_pub, health_pub)
        self._bus.add(
            state_pub,
            health_pub,
            s.liveliness().declare_subscriber(k.alive_all, self._on_alive, history=True),
            s.declare_subscriber(k.command, self._on_command),
            s.declare_queryable(k.lease, self._on_lease),
            s.declare_queryable(k.info, self._on_info),
            s.declare_queryable(k.health, self._on_health_query),
            s.liveliness().declare_token(k.alive("server", self.server_id)),
        )

    def serve_forever(self) -> None:
        """Start (if needed) and block until :meth:`stop` is called or the loop dies."""
        self.start()
        while not self.pacer.stop.wait(0.2):
            if not self.running:
                break

    def request_stop(self) -> None:
        """Ask :meth:`serve_forever` to return (safe from a signal handler: it only sets a
        flag; :meth:`stop` does the shutdown)."""
        self.pacer.stop.set()

    def stop(self) -> None:
        """Stop the loop, undeclare everything, close the session if it is ours."""
        self.pacer.stop.set()
        self.pacer.wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._bus.close()
        with self.pacer.lock:
            self.sim.close()
        if self._saved_switch_interval_s is not None:
            sys.setswitchinterval(self._saved_switch_interval_s)
            self._saved_switch_interval_s = None
        log.info("robot server %s stopped: %s", self.server_id, self.counters.snapshot())

    # -- Zenoh callbacks (Zenoh threads) -----------------------------------------------------

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if note_presence(sample, self.keys, self.leases):
            self.pacer.wake.set()  # the holder left: the arm holds at once

    def _on_command(self, sample: zenoh.Sample) -> None:
        # Size, tag, then decoding, before any lock: a flood costs a length check and at most
        # one HMAC per message (payload and attachment are not even copied when too large).
        try:
            screened = self.filter.screen(sample.payload, sample.attachment)
            if isinstance(screened, Screened):
                self.pacer.on_command(screened)
        except Exception:  # a callback must never die silently
            log.exception("command callback failed")

    def _on_lease(self, query: zenoh.Query) -> None:
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            att = query.attachment
            reply, tag = answer_lease_request(
                payload,
                att.to_bytes() if att is not None and len(att) == TAG_BYTES else None,
                replies=self.reporter.replies,
                leases=self.leases,
                counters=self.counters,
            )
            query.reply(query.key_expr, reply, attachment=tag)
            self.pacer.wake.set()  # the loop notices a new or departed holder at once
        except Exception:
            log.exception("lease query failed")

    def _on_info(self, query: zenoh.Query) -> None:
        try:
            query.reply(query.key_expr, self.reporter.info_payload)
        except Exception:
            log.exception("info query failed")

    def _on_health_query(self, query: zenoh.Query) -> None:
        try:
            query.reply(query.key_expr, encode(self.reporter.health(figures={})))
        except Exception:
            log.exception("health query failed")

    # -- direct access (same process) -------------------------------------------------------

    def joint_positions(self) -> np.ndarray:
        """The goal the arm tracks, shape (6,) (for tests in the same process)."""
        with self.pacer.lock:
            return self.sim.goal

    def reset(self, q: np.ndarray | None = None) -> None:
        """Teleport the arm to ``q`` (default: home), at rest, and publish the state.

        For in-process users such as the data-set recorder, which start every run from the
        same pose; not reachable over the bus. Thread-safe.
        """
        with self.pacer.lock:
            self.sim.reset(q)
            if self.reporter.bound and not self.pacer.stop.is_set():
                self.reporter.publish_state()
