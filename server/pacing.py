"""The server's pacing: real time (paced by the wall clock) or lockstep (paced by commands).

:class:`Pacer` runs the loop thread and the command tick, which runs on the Zenoh thread that
delivers a command, under the simulation lock. Real time: every control period the physics
advances to the clock and a state is published; a command's state goes out at once and the
physics catches up after it. Lockstep: each accepted command advances exactly one control
period, then its state is published. The loop always sleeps on an event (other components in
the process keep the GIL). How and how fast: ``docs/server.md``.
"""

from __future__ import annotations

import logging
import os
import threading
import time

from telesdm.server.config import ServerConfig
from telesdm.server.control import ArmControl
from telesdm.server.health import Counters, LoopStats
from telesdm.server.reporting import Reporter
from telesdm.server.safety import CommandFilter, Screened
from telesdm.server.sim import ArmSim

__all__ = [
    "CATCH_UP_DELAY_PERIODS",
    "COMMAND_HOLDOFF_PERIODS",
    "INLINE_CATCH_UP_STEPS",
    "Pacer",
]

log = logging.getLogger(__name__)

COMMAND_HOLDOFF_PERIODS = 1.5
"""After a command's state, the next periodic state comes this many control periods later."""

INLINE_CATCH_UP_STEPS = 2
"""A command callback advances the physics itself when at most this many steps are due."""

CATCH_UP_DELAY_PERIODS = 0.25
"""Otherwise the loop thread catches up this many control periods after the command's state
was published (2.5 ms at 100 Hz; by then the state has reached the client, 0.5-1.5 ms on
loopback with ten observers)."""


class Pacer:
    """The loop and the command tick of one server.

    Args:
        cfg: The server's settings (rates, lockstep, priority, health period).
        sim: The simulation; touched only under :attr:`lock`.
        control: Who drives the arm (lease supervision, watchdog).
        commands: Admits a decoded command (lease, order, age, limits).
        reporter: Publishes the states and the health.
        counters: ``overruns`` and ``physics_skipped`` are counted here.
        stats: Per-tick lateness and work time.

    Attributes:
        lock: The lock of the simulation and of the tick state (lock order: this, then the
            lease's).
        wake: Set to make the loop re-plan at once (a command, a lease change, stop).
        stop: Set to end the loop; set by the loop itself when it ends.
        failed: Whether the loop died of an exception.
    """

    def __init__(
        self,
        cfg: ServerConfig,
        *,
        sim: ArmSim,
        control: ArmControl,
        commands: CommandFilter,
        reporter: Reporter,
        counters: Counters,
        stats: LoopStats,
    ) -> None:
        self.cfg = cfg
        self.sim = sim
        self.control = control
        self.commands = commands
        self.reporter = reporter
        self.counters = counters
        self.stats = stats
        self.lock = threading.Lock()
        self.wake = threading.Event()
        self.stop = threading.Event()
        self.failed = False
        self._t0 = time.perf_counter()
        self._steps_done = 0
        self._next_tick = 0.0
        self._catch_up_at = float("inf")  # a physics catch-up the loop thread owes a command

    # -- the command tick (Zenoh thread) -----------------------------------------------------

    def on_command(self, screened: Screened) -> None:
        """Admit and apply one screened command, and publish the state reflecting it.

        Runs on the thread that delivered the command, under :attr:`lock`: no hand-over to
        the loop thread between a command and its state. Admission and application happen
        under the lease's lock too: a lease that is revoked, released or expires cannot end
        between the check and the arm's motion.
        """
        with self.lock:
            if self.stop.is_set():
                return
            now = time.perf_counter()
            with self.control.leases.lock:
                self.control.supervise(now, watchdog=False)
                verdict = self.commands.admit(screened)
                if verdict.command is None:
                    return
                self.control.apply(verdict.command, now)
            if self.cfg.lockstep:
                self.sim.step(self.cfg.steps_per_period)
                self.reporter.publish_state()
            else:
                self.reporter.publish_state()  # reflects the command (cmd_seq, q_cmd) at once
                # Then the physics catches up with the clock: a step or two right here; a
                # longer catch-up a little later on the loop thread, so that it does not
                # compete for the CPU with the delivery of this state.
                if self._steps_due(now) <= INLINE_CATCH_UP_STEPS:
                    self._catch_up(now)
                    self.sim.read()  # the next command's state is read off its path
                else:
                    self._catch_up_at = now + CATCH_UP_DELAY_PERIODS / self.cfg.rate_hz
                # Commands at about the state rate drive the stream; the periodic tick only
                # fills in 1.5 periods after the last one (never colliding with it).
                self._next_tick = now + COMMAND_HOLDOFF_PERIODS / self.cfg.rate_hz
        self.wake.set()

    # -- the loop (its own thread) -----------------------------------------------------------

    def run(self) -> None:
        """The loop thread's body: runs until :attr:`stop`; a failure sets :attr:`failed`."""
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
            self.stop.set()

    def _run_lockstep(self) -> None:
        # Commands are stepped by on_command. Here: lease supervision, a heartbeat state when
        # no command came for a period (so late joiners see the arm), health.
        period = 1.0 / self.cfg.rate_hz
        next_health = time.perf_counter() + self.cfg.health_period_s
        with self.lock:
            self.reporter.publish_state()
        self.stats.reset(self.counters.get("states_published"))
        while not self.stop.is_set():
            commanded = self.wake.wait(period)
            self.wake.clear()
            with self.lock:
                changed = self.control.supervise(time.perf_counter(), watchdog=False)
                if changed or not commanded:
                    self.reporter.publish_state()
            if time.perf_counter() >= next_health:
                next_health += self.cfg.health_period_s
                self.reporter.publish_health()

    def _run_realtime(self) -> None:
        cfg = self.cfg
        period = 1.0 / cfg.rate_hz
        with self.lock:
            self.reporter.publish_state()  # the clock starts after it (first calls are slow)
            self._t0 = time.perf_counter()
            self._steps_done = 0
            self._next_tick = self._t0 + period
        self.stats.reset(self.counters.get("states_published"))
        next_health = self._t0 + cfg.health_period_s
        while not self.stop.is_set():
            timeout = min(self._next_tick, self._catch_up_at) - time.perf_counter()
            if timeout > 0:
                self.wake.wait(timeout)  # a command callback may move the next tick
            self.wake.clear()
            with self.lock:
                now = time.perf_counter()
                lateness = now - self._next_tick
                periodic = lateness >= 0
                changed = self.control.supervise(now, watchdog=True)
                if periodic or changed or now >= self._catch_up_at:
                    self._catch_up_at = float("inf")
                    self._catch_up(now)
                    self.sim.read()  # cached: a command's state is read off its path
                if periodic or changed:
                    self.reporter.publish_state()
                if periodic:
                    self.stats.tick(lateness, time.perf_counter() - now)
                    if lateness > period:
                        self.counters.add("overruns")
                    self._next_tick += period
                    if self._next_tick < now:
                        self._next_tick = now + period
            if now >= next_health:
                next_health += cfg.health_period_s
                self.reporter.publish_health()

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
