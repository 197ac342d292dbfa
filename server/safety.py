"""Command intake: every joint command is validated before it may move the arm.

:class:`CommandFilter` first screens a payload, cheapest check first and before any costly
work -- its size, then its tag (the lease's key: only the holder can make it), then its
decoding as a :class:`~telesdm.protocol.JointCommand` naming this robot -- so that a flood from
anyone but the holder costs a length check and at most one HMAC per message. It then admits
it: from the holder of the same lease, a larger ``seq`` than the last accepted one, not
``stale``. The first check that fails names the rejection, counted; an accepted target is
clamped into the joint limits. Details: "Command intake" in ``docs/server.md``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from telesdm.protocol import MAX_COMMAND_BYTES, JointCommand, ProtocolError, decode
from telesdm.protocol.lease_key import TAG_BYTES
from telesdm.server.health import Counters
from telesdm.server.lease import LeaseManager

__all__ = ["Buffer", "CommandFilter", "Counters", "Screened", "Verdict"]


class Buffer(Protocol):
    """A payload not yet copied into ``bytes`` (a Zenoh ``ZBytes``)."""

    def __len__(self) -> int: ...

    def to_bytes(self) -> bytes: ...


@dataclass(frozen=True)
class Verdict:
    """Outcome of validating one command payload."""

    command: JointCommand | None
    reason: str = ""
    clamped: bool = False

    @property
    def accepted(self) -> bool:
        return self.command is not None


@dataclass(frozen=True)
class Screened:
    """A command whose tag verified with the key of the lease ``epoch``, not yet admitted."""

    command: JointCommand
    epoch: int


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

    def check(self, payload: bytes | Buffer, tag: bytes | Buffer | None) -> Verdict:
        """Screen and admit one command payload (both steps below); counts the outcome."""
        screened = self.screen(payload, tag)
        if isinstance(screened, Verdict):
            return screened
        with self.leases.lock:
            return self.admit(screened)

    def screen(self, payload: bytes | Buffer, tag: bytes | Buffer | None) -> Screened | Verdict:
        """The command in ``payload``, if its tag is the lease's, or the rejection (counted).

        In order: ``too_large`` (over ``MAX_COMMAND_BYTES``: not even copied), ``no_lease``
        (no lease is held, or no tag, or not the tag of the lease's key: not the holder's),
        the decoding reasons, ``wrong_robot``. Needs no lock.

        Args:
            payload: The payload as received: ``bytes``, or anything with ``len`` and
                ``to_bytes()`` (a Zenoh ``ZBytes``), copied only once its size is known.
            tag: The attachment (32 bytes), or ``None``; likewise copied only if its size
                is a tag's.
        """
        if len(payload) > MAX_COMMAND_BYTES:
            return self._reject("too_large")
        epoch, key = self.leases.credentials
        if key is None or tag is None or len(tag) != TAG_BYTES:
            return self._reject("no_lease")  # no lease, or not tagged: not from the holder
        raw = payload if isinstance(payload, bytes) else payload.to_bytes()
        if not key.verify(raw, tag if isinstance(tag, bytes) else tag.to_bytes()):
            return self._reject("no_lease")  # whatever it claims, not from the holder
        try:
            cmd = decode(raw, JointCommand)
        except ProtocolError as exc:
            return self._reject(exc.reason)
        if cmd.robot != self.robot:
            return self._reject("wrong_robot")
        return Screened(cmd, epoch)

    def admit(self, screened: Screened) -> Verdict:
        """Check a screened command against the lease, its order and its age; counts the
        outcome.

        Call it while holding ``leases.lock`` and apply an accepted command before releasing
        it: the verdict is only valid as long as the lease cannot change.
        """
        cmd = screened.command
        with self.leases.lock, self._lock:  # re-entrant; fixes the order lease -> filter
            if not self.leases.is_holder(cmd.client, screened.epoch):
                return self._reject("no_lease")  # the lease ended, or another client's id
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
        verdict = _REJECTIONS.get(reason)
        if verdict is None:  # made once per reason: a flood's rejections allocate nothing
            verdict = _REJECTIONS[reason] = Verdict(None, reason)
            _COUNTER_NAMES[reason] = f"rejected/{reason}"
        self.counters.add(_COUNTER_NAMES[reason])
        return verdict


_REJECTIONS: dict[str, Verdict] = {}
_COUNTER_NAMES: dict[str, str] = {}
