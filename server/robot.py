"""The robot server: the simulated PA10-6C on the Zenoh bus (``telesdm server``).

Usage::

    telesdm server                                   # listens on tcp/127.0.0.1:7447
    telesdm server --listen tcp/0.0.0.0:7447 --rate-hz 1000
    telesdm server --lockstep                        # one control period per command (tests)
    telesdm server --zenoh-config robot.json5        # a copy of docker/zenoh/client*.json5

The server publishes :class:`~telesdm.protocol.ArmState` on ``telesdm/<robot>/state``,
executes :class:`~telesdm.protocol.JointCommand` s of the control-lease holder from
``telesdm/<robot>/command``, answers ``info``, ``lease`` and ``health`` queries, publishes
:class:`~telesdm.protocol.Health` about once a second and declares the liveliness
token ``telesdm/<robot>/alive/server/<id>``. See ``docs/server.md``.

Timing. In real-time mode the loop is paced to the wall clock: every control period
(``1 / rate_hz``) it advances the physics to the current time and publishes the state; an
accepted command is applied at once and a state reflecting it (``cmd_seq``) is published
immediately, restarting the period; the physics catches up with the clock after that state
(longer catch-ups a quarter period later on the loop thread, off the round trip). In lockstep
mode the server advances exactly one control period (``physics_hz / rate_hz`` physics steps)
per accepted command and then publishes the state: deterministic and as fast as the client drives it. The loop always waits by sleeping
on an event, so other components in the same process keep the GIL.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from types import TracebackType
from typing import Any

import numpy as np

from telesdm.errors import ConfigError
from telesdm.protocol import (
    ArmState,
    Headers,
    Health,
    JointCommand,
    Keys,
    RobotInfo,
    encode,
)
from telesdm.protocol.bus import (
    DEFAULT_ENDPOINT,
    REALTIME_TUNING,
    new_client_id,
    open_session,
    zenoh,
)
from telesdm.protocol.scene import Scene
from telesdm.server.config import ServerConfig
from telesdm.server.health import Counters, LoopStats
from telesdm.server.lease import LeaseManager, answer_lease_request
from telesdm.server.safety import CommandFilter
from telesdm.server.sim import ArmSim

__all__ = ["RobotServer"]

log = logging.getLogger(__name__)

COMMAND_HOLDOFF_PERIODS = 1.5
"""After a command's state, the next periodic state comes this many control periods later."""

INLINE_CATCH_UP_STEPS = 2
"""A command callback advances the physics itself when at most this many steps are due."""

CATCH_UP_DELAY_PERIODS = 0.25
"""Otherwise the loop thread catches up this many control periods after the command's state
was published (2.5 ms at 100 Hz; by then the state has reached the client, 0.5-1.5 ms on
loopback with ten observers)."""

OTHER_SERVER_TIMEOUT_S = 2.0
"""How long one query for another server's liveliness token may take (it returns as soon as
the bus has answered: at once, normally)."""

OTHER_SERVER_WAIT_S = 1.0
"""A server that joins a bus (connect endpoints, a Zenoh file) asks again for this long."""

HEALTH_LOG_PERIOD_S = 10.0
"""Health figures are published every ``health_period_s`` and logged at INFO this often."""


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
        self._session = session
        self._own_session = session is None
        self._entities: list[Any] = []
        self._publisher: Any = None
        self._health_pub: Any = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self.failed = False
        """Set when the loop died of an exception (``main`` then exits with 1)."""
        self._sim_lock = threading.Lock()  # the simulation and the tick state below
        self._t0 = time.perf_counter()
        self._steps_done = 0
        self._next_tick = 0.0
        self._catch_up_at = float("inf")  # a physics catch-up the loop thread owes a command
        self._thread: threading.Thread | None = None
        self._saved_switch_interval_s: float | None = None
        self._cmd_seq = -1
        self._holder = ""
        self._held = False
        self._last_cmd_t = 0.0
        self._epoch = -1
        self._next_health_log = 0.0
        self._states = Headers(cfg.bus.robot)
        self._replies = Headers(cfg.bus.robot)
        self._info_payload = encode(
            RobotInfo(
                **self._replies.at(0),
                joint_names=list(self.sim.joint_names),
                q_min=lim.q_min,
                q_max=lim.q_max,
                v_max=lim.v_max,
                q_home=self.sim.q_home,
                urdf=self.sim.urdf_path.read_text(),
                scene=self.scene.to_dict(),
                state_rate_hz=cfg.rate_hz,
            )
        )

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

    def start(self) -> RobotServer:
        """Declare the Zenoh entities and run the loop in a background thread."""
        if self.running:
            return self
        if self._session is None:
            # No endpoint and no Zenoh file: listen on the default (a file's endpoints stay).
            bus = self.cfg.bus.or_default(listen=(DEFAULT_ENDPOINT,))
            tuning = REALTIME_TUNING if bus.zenoh_config is None else None
            self._session = open_session(bus, tuning)
        try:
            self.check_bus()
            self._declare()
        except BaseException:  # ConfigError, or Ctrl-C during start: leave nothing open
            self._undeclare()
            if self._own_session and self._session is not None:
                self._session.close()
                self._session = None
            raise
        if self.cfg.switch_interval_ms > 0:
            self._saved_switch_interval_s = sys.getswitchinterval()
            sys.setswitchinterval(self.cfg.switch_interval_ms * 1e-3)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="robot-server", daemon=True)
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
        """Raise :class:`ConfigError` if another server for this robot is on the bus: two would
        interleave their states and grant leases independently (two arbiters of one arm).

        :meth:`start` calls it; with a session given, it can be called earlier (the demo does,
        before its first run records for minutes).
        """
        session = self._session
        if session is None:
            return  # start() opens the session and checks then
        key = self.keys.alive("server", "*")
        # Joining a bus (connect endpoints or a Zenoh file): the other side's tokens may arrive
        # a little after the session opened (seen on a loaded machine), so ask for a while.
        bus = self.cfg.bus
        joining = bool(bus.connect) or bus.zenoh_config is not None
        deadline = time.monotonic() + (OTHER_SERVER_WAIT_S if joining else 0.0)
        while True:
            replies = session.liveliness().get(key, timeout=OTHER_SERVER_TIMEOUT_S)
            others = [str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None]
            if others:
                raise ConfigError(
                    "robot",
                    self.keys.robot,
                    f"a robot server for this robot is already on this bus: {others[0]}; "
                    "stop it, or give this one another --robot id",
                )
            if time.monotonic() >= deadline:
                return
            time.sleep(0.1)

    def _declare(self) -> None:
        s, k = self._session, self.keys
        assert s is not None
        congestion = (
            zenoh.CongestionControl.BLOCK
            if self.cfg.state_congestion == "block" or self.cfg.lockstep
            else zenoh.CongestionControl.DROP
        )
        self._publisher = s.declare_publisher(
            k.state, express=True, congestion_control=congestion, priority=zenoh.Priority.REAL_TIME
        )
        self._health_pub = s.declare_publisher(k.health)
        self._entities = [
            self._publisher,
            self._health_pub,
            s.liveliness().declare_subscriber(k.alive_all, self._on_alive, history=True),
            s.declare_subscriber(k.command, self._on_command),
            s.declare_queryable(k.lease, self._on_lease),
            s.declare_queryable(k.info, self._on_info),
            s.declare_queryable(k.health, self._on_health_query),
            s.liveliness().declare_token(k.alive("server", self.server_id)),
        ]

    def serve_forever(self) -> None:
        """Start (if needed) and block until :meth:`stop` is called or the loop dies."""
        self.start()
        while not self._stop.wait(0.2):
            if not self.running:
                break

    def request_stop(self) -> None:
        """Ask :meth:`serve_forever` to return (safe from a signal handler: it only sets a
        flag; :meth:`stop` does the shutdown)."""
        self._stop.set()

    def stop(self) -> None:
        """Stop the loop, undeclare everything, close the session if it is ours."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._undeclare()
        if self._own_session and self._session is not None:
            self._session.close()
            self._session = None
        with self._sim_lock:
            self.sim.close()
        if self._saved_switch_interval_s is not None:
            sys.setswitchinterval(self._saved_switch_interval_s)
            self._saved_switch_interval_s = None
        log.info("robot server %s stopped: %s", self.server_id, self.counters.snapshot())

    def _undeclare(self) -> None:
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:  # already closed with its session
                pass
        self._entities = []

    # -- Zenoh callbacks (Zenoh threads) -----------------------------------------------------

    def _on_alive(self, sample: zenoh.Sample) -> None:
        prefix = f"{self.keys.base}/alive/"  # the token is <prefix><role>/<id>
        role, _, ident = str(sample.key_expr).removeprefix(prefix).partition("/")
        if not ident:
            return
        if sample.kind == zenoh.SampleKind.DELETE:
            if self.leases.client_gone(ident, role):
                log.warning("lease holder %s vanished: lease revoked", ident)
                self._wake.set()
        else:
            self.leases.client_alive(ident, role)

    def _on_command(self, sample: zenoh.Sample) -> None:
        # The command tick runs right here, on the Zenoh thread, under the simulation lock:
        # no hand-over to the loop thread between a command and the state reflecting it.
        # Admission and application happen under the lease's lock too: a lease that is
        # revoked, released or expires cannot end between the check and the arm's motion.
        try:
            cmd = self.filter.decode(sample.payload.to_bytes())
            if not isinstance(cmd, JointCommand):
                return
            with self._sim_lock:
                if self._stop.is_set():
                    return
                now = time.perf_counter()
                with self.leases.lock:
                    self._supervise(now, watchdog=False)
                    if not self.filter.admit(cmd).accepted:
                        return
                    self._apply(cmd, now)
                if self.cfg.lockstep:
                    self.sim.step(self.cfg.steps_per_period)
                    self._publish()
                else:
                    self._publish()  # reflects the command (cmd_seq, q_cmd) at once
                    # Then the physics catches up with the clock: a step or two right here;
                    # a longer catch-up a little later on the loop thread, so that it does
                    # not compete for the CPU with the delivery of this state.
                    if self._steps_due(now) <= INLINE_CATCH_UP_STEPS:
                        self._catch_up(now)
                        self.sim.read()  # the next command's state is read off its path
                    else:
                        self._catch_up_at = now + CATCH_UP_DELAY_PERIODS / self.cfg.rate_hz
                    # Commands at about the state rate drive the stream; the periodic tick
                    # only fills in 1.5 periods after the last one (never colliding with it).
                    self._next_tick = now + COMMAND_HOLDOFF_PERIODS / self.cfg.rate_hz
            self._wake.set()
        except Exception:  # a callback must never die silently
            log.exception("command callback failed")

    def _on_lease(self, query: zenoh.Query) -> None:
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = answer_lease_request(
                payload, replies=self._replies, leases=self.leases, counters=self.counters
            )
            query.reply(query.key_expr, encode(reply))
            self._wake.set()  # the loop notices a new or departed holder at once
        except Exception:
            log.exception("lease query failed")

    def _on_info(self, query: zenoh.Query) -> None:
        try:
            query.reply(query.key_expr, self._info_payload)
        except Exception:
            log.exception("info query failed")

    def _on_health_query(self, query: zenoh.Query) -> None:
        try:
            query.reply(query.key_expr, encode(self._health(figures={})))
        except Exception:
            log.exception("health query failed")

    # -- the loop (its own thread; the only user of the simulation) --------------------------

    def _run(self) -> None:
        if self.cfg.realtime_priority:
            try:  # Linux: pid 0 is the calling thread
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.cfg.realtime_priority))
                log.info("loop thread runs SCHED_FIFO %d", self.cfg.realtime_priority)
            except (OSError, AttributeError) as exc:
                log.warning("cannot set real-time priority (%s): normal scheduling", exc)
        try:
            if self.cfg.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
        except Exception:
            self.failed = True
            log.exception("robot server loop died")
        finally:
            self._stop.set()

    def _run_lockstep(self) -> None:
        # Commands are stepped by _on_command. Here: lease supervision, a heartbeat state when
        # no command came for a period (so late joiners see the arm), health.
        period = 1.0 / self.cfg.rate_hz
        next_health = time.perf_counter() + self.cfg.health_period_s
        with self._sim_lock:
            self._publish()
        self.stats.reset(self.counters.get("states_published"))
        while not self._stop.is_set():
            commanded = self._wake.wait(period)
            self._wake.clear()
            with self._sim_lock:
                changed = self._supervise(time.perf_counter(), watchdog=False)
                if changed or not commanded:
                    self._publish()
            if time.perf_counter() >= next_health:
                next_health += self.cfg.health_period_s
                self._publish_health()

    def _run_realtime(self) -> None:
        cfg = self.cfg
        period = 1.0 / cfg.rate_hz
        with self._sim_lock:
            self._publish()  # the first state; the clock starts after it (first calls are slow)
            self._t0 = time.perf_counter()
            self._steps_done = 0
            self._next_tick = self._t0 + period
        self.stats.reset(self.counters.get("states_published"))
        next_health = self._t0 + cfg.health_period_s
        while not self._stop.is_set():
            timeout = min(self._next_tick, self._catch_up_at) - time.perf_counter()
            if timeout > 0:
                self._wake.wait(timeout)  # a command callback may move the next tick
            self._wake.clear()
            with self._sim_lock:
                now = time.perf_counter()
                lateness = now - self._next_tick
                periodic = lateness >= 0
                changed = self._supervise(now, watchdog=True)
                if periodic or changed or now >= self._catch_up_at:
                    self._catch_up_at = float("inf")
                    self._catch_up(now)
                    self.sim.read()  # cached: a command's state is read off its path
                if periodic or changed:
                    self._publish()
                if periodic:
                    self.stats.tick(lateness, time.perf_counter() - now)
                    if lateness > period:
                        self.counters.add("overruns")
                    self._next_tick += period
                    if self._next_tick < now:
                        self._next_tick = now + period
            if now >= next_health:
                next_health += cfg.health_period_s
                self._publish_health()

    def _steps_due(self, now: float) -> int:
        """Physics steps behind wall-clock time ``now``."""
        return int((now - self._t0) * self.cfg.physics_hz) - self._steps_done

    def _catch_up(self, now: float) -> None:
        """Advance the physics to wall-clock time ``now`` (at most four control periods)."""
        due = self._steps_due(now)
        cap = 4 * self.cfg.steps_per_period
        if due > cap:
            self.counters.add("physics_skipped", due - cap)
            self._steps_done += due - cap
            due = cap
        if due > 0:
            self.sim.step(due)
            self._steps_done += due

    def _apply(self, cmd: JointCommand, now: float) -> None:
        self.sim.set_goal(cmd.q)
        self._cmd_seq = cmd.seq
        self._last_cmd_t = now
        if self._held:
            log.info("commands resumed: watchdog released")
        self._held = False

    def _supervise(self, now: float, *, watchdog: bool) -> bool:
        """Lease expiry and watchdog; returns True when the mode changed."""
        holder = self.leases.check()
        changed = False
        if holder != self._holder or self.leases.epoch != self._epoch:
            if self._holder and not holder:
                log.info("lease of %s ended: holding the arm", self._holder)
                self.sim.hold()
            self._holder, self._epoch = holder, self.leases.epoch
            self._last_cmd_t = now
            self._held = False
            changed = True
        if watchdog and holder and not self._held:
            if now - self._last_cmd_t > self.cfg.watchdog_ms * 1e-3:
                self.sim.hold()
                self._held = True
                self.counters.add("watchdog_trips")
                log.warning("no command from %s for %.0f ms: holding", holder, self.cfg.watchdog_ms)
                changed = True
        return changed

    @property
    def mode(self) -> str:
        """``idle``, ``teleop``, ``assist`` or ``hold``."""
        if not self._holder:
            return "idle"
        if self._held:
            return "hold"
        return self.leases.role or "teleop"

    def _publish(self) -> None:
        r = self.sim.read()
        msg = ArmState(
            **self._states.next(),
            q=r.q,
            dq=r.dq,
            tau=r.tau,
            q_cmd=self.sim.goal,
            tool_pos=r.tool_pos,
            tool_quat=r.tool_quat,
            force=r.force,
            touched=r.touched,
            side=r.side,
            mode=self.mode,
            controller=self._holder,
            cmd_seq=self._cmd_seq,
        )
        self._publisher.put(encode(msg))
        self.counters.add("states_published")
        if r.touched:
            self.counters.add(f"touched/{r.touched}/{r.side or '-'}")

    def _health(self, figures: dict[str, float]) -> Health:
        return Health(
            **self._states.at(self._states.seq),  # names the last state
            source="server",
            counters=self.counters.snapshot(),
            figures=figures,
        )

    def _publish_health(self) -> None:
        figures = self.stats.figures(self.counters.get("states_published"))
        figures["sim_time_s"] = self.sim.steps * self.sim.dt
        msg = self._health(figures)
        self._health_pub.put(encode(msg))
        now = time.monotonic()
        if now >= self._next_health_log:
            self._next_health_log = now + HEALTH_LOG_PERIOD_S
            c = msg.counters
            log.info(
                "health: mode=%s states=%d (%.0f/s) accepted=%d rejected=%s overruns=%d "
                "jitter p99=%.3f ms loop cpu=%.0f%%",
                self.mode,
                c.get("states_published", 0),
                figures.get("state_rate_hz", 0.0),
                c.get("accepted", 0),
                self.counters.rejected() or "{}",
                c.get("overruns", 0),
                figures.get("publish_jitter_p99_ms", 0.0),
                figures.get("loop_cpu_percent", 0.0),
            )
        else:
            log.debug("health %s %s", msg.counters, figures)

    # -- direct access (same process) -------------------------------------------------------

    def joint_positions(self) -> np.ndarray:
        """The goal the arm tracks, shape (6,) (for tests in the same process)."""
        with self._sim_lock:
            return self.sim.goal

    def reset(self, q: np.ndarray | None = None) -> None:
        """Teleport the arm to ``q`` (default: home), at rest, and publish the state.

        For in-process users such as the data-set recorder, which start every run from the
        same pose; not reachable over the bus. Thread-safe.
        """
        with self._sim_lock:
            self.sim.reset(q)
            if self._publisher is not None and not self._stop.is_set():
                self._publish()
