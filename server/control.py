"""Who drives the arm and in which mode: the lease holder's commands, the watchdog, hold.

:class:`ArmControl` applies admitted commands, makes the arm hold when the lease ends or when
the holder's commands stop for ``watchdog_ms``, and names the ``mode`` of every state
(``idle``, ``teleop``, ``assist``, ``hold``). No bus; the caller holds the simulation lock.
"""

from __future__ import annotations

import logging

from telesdm.protocol import JointCommand
from telesdm.server.health import Counters
from telesdm.server.lease import LeaseManager
from telesdm.server.sim import ArmSim

__all__ = ["ArmControl"]

log = logging.getLogger(__name__)


class ArmControl:
    """The arm's controller and mode, following the lease and the watchdog.

    Args:
        sim: The simulation whose goal the commands set.
        leases: The lease manager naming the holder.
        counters: ``watchdog_trips`` are counted here.
        watchdog_ms: Hold the arm when the holder's commands stop this long, ms.

    Attributes:
        holder: Id of the lease holder as last supervised (``""``: none).
        held: Whether the watchdog holds the arm.
        cmd_seq: ``seq`` of the last command applied (``-1`` before the first).
    """

    def __init__(
        self, sim: ArmSim, leases: LeaseManager, counters: Counters, *, watchdog_ms: float
    ) -> None:
        self.sim = sim
        self.leases = leases
        self.counters = counters
        self.watchdog_ms = watchdog_ms
        self.holder = ""
        self.held = False
        self.cmd_seq = -1
        self._last_cmd_t = 0.0
        self._epoch = -1

    @property
    def mode(self) -> str:
        """``idle``, ``teleop``, ``assist`` or ``hold``."""
        if not self.holder:
            return "idle"
        if self.held:
            return "hold"
        return self.leases.role or "teleop"

    def apply(self, cmd: JointCommand, now: float) -> None:
        """Make an admitted command the arm's goal (``now``: ``time.perf_counter``, s)."""
        self.sim.set_goal(cmd.q)
        self.cmd_seq = cmd.seq
        self._last_cmd_t = now
        if self.held:
            log.info("commands resumed: watchdog released")
        self.held = False

    def supervise(self, now: float, *, watchdog: bool) -> bool:
        """Follow the lease (expiry, a new holder) and, if ``watchdog``, trip the watchdog.

        Args:
            now: ``time.perf_counter()``, s.
            watchdog: Whether to hold the arm when the holder's commands stopped (off in
                lockstep, where simulated time advances only with commands).

        Returns:
            True when the mode or the controller changed (a state should say so).
        """
        holder = self.leases.check()
        changed = False
        if holder != self.holder or self.leases.epoch != self._epoch:
            if self.holder and not holder:
                log.info("lease of %s ended: holding the arm", self.holder)
                self.sim.hold()
            self.holder, self._epoch = holder, self.leases.epoch
            self._last_cmd_t = now
            self.held = False
            changed = True
        if watchdog and holder and not self.held:
            if now - self._last_cmd_t > self.watchdog_ms * 1e-3:
                self.sim.hold()
                self.held = True
                self.counters.add("watchdog_trips")
                log.warning("no command from %s for %.0f ms: holding", holder, self.watchdog_ms)
                changed = True
        return changed
