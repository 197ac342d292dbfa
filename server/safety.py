"""Command intake: every joint command is validated before it may move the arm.

The checks, in order (the first that fails names the rejection reason):

* the payload decodes as a :class:`~telesdm.protocol.JointCommand` (size, msgpack,
  version, type, fields, shape (6,), finite values) -- reasons from :class:`ProtocolError`;
* ``robot`` is this server's robot id (``wrong_robot``);
* the sender holds the control lease (``no_lease``);
* its sequence number is larger than the last accepted one of this lease (``seq_not_increasing``);
* it arrives no more than ``max_age_ms`` later than the holder's fastest message of this
  lease (``stale``): the lateness of :meth:`LeaseManager.lateness_ns
  <telesdm.server.lease.LeaseManager.lateness_ns>`, which cancels the offset between the
  holder's clock and the server's (see :mod:`telesdm.server.clock`). The first command of a
  lease is judged against the stamp of the lease request that granted it; a lease granted
  without a stamp (tests) starts its floor with its first command, which then counts as on time.

An accepted target is clamped into the joint limits (counted as ``clamped``, not a rejection);
the simulation then approaches it under the joint velocity limits. Rejected commands never
reach the arm. :class:`Counters` counts accepted commands and rejections by reason.

Checking and applying are one step: :meth:`CommandFilter.decode` runs without locks, and the
caller holds :attr:`LeaseManager.lock <telesdm.server.lease.LeaseManager.lock>` around
:meth:`CommandFilter.admit` and the application of the admitted command, so a lease that is
revoked, released or expires cannot end between the check and the arm's motion.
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
