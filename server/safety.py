"""Command intake: every joint command is validated before it may move the arm.

:class:`CommandFilter` checks, in order, that a payload decodes as a
:class:`~telesdm.protocol.JointCommand`, names this robot, comes from the lease holder with
its token, has a larger ``seq`` than the last accepted one and is not ``stale``; the first
check that fails names the rejection, counted. An accepted target is clamped into the joint
limits. The caller holds the lease's lock around :meth:`CommandFilter.admit` and applying the
command. Details: "Command intake" in ``docs/server.md``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from telesdm.protocol import JointCommand, ProtocolError, decode
from telesdm.server.health import Counters
from telesdm.server.lease import LeaseManager

__all__ = ["CommandFilter", "Counters", "Verdict"]


@dataclass(frozen=True)
class Verdict:
    """Outcome of validating one command payload."""

    command: JointCommand | None
    reason: str = ""
    clamped: bool = False

    @property
    def accepted(self) -> bool:
        return self.command is not None


class CommandFilter:
    """Validates command payloads against the lease, order, age and joint limits.

    Args:
        robot: This server's robot id.
        leases: The lease manager deciding who may command.
        q_min, q_max: Joint limits, shape (6,), rad.
        counters: Where accepted and rejected commands are counted.
        max_age_ms: Largest lateness accepted, ms (0 disables the check).
    """

    def __init__(
        self,
        *,
        robot: str,
        leases: LeaseManager,
        q_min: np.ndarray,
        q_max: np.ndarray,
        counters: Counters,
        max_age_ms: float = 500.0,
    ) -> None:
        self.robot = robot
        self.leases = leases
        self.q_min = np.asarray(q_min, dtype=float)
        self.q_max = np.asarray(q_max, dtype=float)
        self.counters = counters
        self.max_age_ns = int(max_age_ms * 1e6)
        self._lock = threading.Lock()
        self._last_seq = -1
        self._epoch = -1

    def check(self, payload: bytes) -> Verdict:
        """Decode and admit one command payload (both steps below); counts the outcome."""
        cmd = self.decode(payload)
        if isinstance(cmd, Verdict):
            return cmd
        with self.leases.lock:
            return self.admit(cmd)

    def decode(self, payload: bytes) -> JointCommand | Verdict:
        """The command in ``payload``, or the rejection (counted) if it does not decode or
        names another robot. Needs no lock."""
        try:
            cmd = decode(payload, JointCommand)
        except ProtocolError as exc:
            return self._reject(exc.reason)
        if cmd.robot != self.robot:
            return self._reject("wrong_robot")
        return cmd

    def admit(self, cmd: JointCommand) -> Verdict:
        """Check a decoded command against the lease, its order and its age; counts the outcome.

        Call it while holding ``leases.lock`` and apply an accepted command before releasing
        it: the verdict is only valid as long as the lease cannot change.
        """
        with self.leases.lock, self._lock:  # re-entrant; fixes the order lease -> filter
            if not self.leases.is_holder(cmd.client, cmd.token):
                return self._reject("no_lease")
            if self.leases.epoch != self._epoch:
                self._epoch, self._last_seq = self.leases.epoch, -1
            if cmd.seq <= self._last_seq:
                return self._reject("seq_not_increasing")
            late_ns = self.leases.lateness_ns(cmd.stamp_ns)
            if self.max_age_ns and late_ns > self.max_age_ns:
                return self._reject("stale")
            self._last_seq = cmd.seq
        q = np.clip(cmd.q, self.q_min, self.q_max)
        clamped = not np.array_equal(q, cmd.q)
        if clamped:
            self.counters.add("clamped")
            cmd.q = q
        self.counters.add("accepted")
        return Verdict(cmd, clamped=clamped)

    def _reject(self, reason: str) -> Verdict:
        self.counters.add(f"rejected/{reason}")
        return Verdict(None, reason)
