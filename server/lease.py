"""The control lease: one controller at a time, any number of observers. Pure logic.

:class:`LeaseManager` grants, renews and expires the lease on the server's monotonic clock,
and revokes it at once when the holder's last liveliness token ``alive/<role>/<id>`` vanishes;
it keeps the holder's :class:`~telesdm.server.clock.DelayFloor` for the command filter.
:func:`answer_lease_request` turns one ``lease`` query into its reply. Rules and clocks:
"Lease and watchdog" in ``docs/server.md``.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from telesdm.protocol import Headers, LeaseReply, LeaseRequest, ProtocolError, decode
from telesdm.server.clock import DelayFloor
from telesdm.server.health import Counters

__all__ = ["LEASE_ACTIONS", "LEASE_ROLES", "LeaseDecision", "LeaseManager", "answer_lease_request"]

LEASE_ACTIONS = ("acquire", "renew", "release")
LEASE_ROLES = ("teleop", "assist")


@dataclass(frozen=True)
class LeaseDecision:
    """The outcome of one lease request (mirrors :class:`~telesdm.protocol.LeaseReply`)."""

    granted: bool
    holder: str
    expires_ns: int
    """When the holder's lease ends, on the manager's clock (0: no holder)."""
    reason: str = ""
    token: str = ""
    remaining_ns: int = 0
    """Time left of the holder's lease when decided, ns."""


class LeaseManager:
    """Grants, renews, expires and revokes the one control lease. Thread-safe.

    Args:
        min_ms: Shortest lease granted (shorter requests are lengthened).
        max_ms: Longest lease granted (longer requests are shortened).
        clock_ns: Time source in nanoseconds (default: the monotonic clock; lease expiry and
            the receive times of stamps use it, never a clock of another machine).
        require_alive: Grant only to clients whose liveliness token the server has seen.
        token_factory: Makes the secret of each new lease (default: 128 random bits).

    Example:
        >>> leases = LeaseManager(clock_ns=lambda: 0)
        >>> leases.client_alive("op-1", "client")
        >>> leases.client_alive("op-2", "client")
        >>> leases.handle("op-1", "acquire", 2000, "teleop").granted
        True
        >>> leases.handle("op-2", "acquire", 2000, "teleop").reason
        'held_by_other'
    """

    def __init__(
        self,
        *,
        min_ms: int = 100,
        max_ms: int = 10_000,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        require_alive: bool = True,
        token_factory: Callable[[], str] = lambda: secrets.token_hex(16),
    ) -> None:
        self.min_ms = min_ms
        self.max_ms = max_ms
        self._clock = clock_ns
        self.require_alive = require_alive
        self._lock = threading.RLock()
        self._alive: dict[str, set[str]] = {}  # client id -> roles of its live tokens
        self._new_token = token_factory
        self.holder = ""
        self.role = ""
        self.expires_ns = 0
        self._token = ""
        self._stamps = DelayFloor()  # the holder's clock, from its stamps
        self.epoch = 0
        """Incremented on every change of holder (a new holder starts a new sequence)."""

    @property
    def lock(self) -> threading.RLock:
        """The lock every change of the lease takes (grant, release, expiry, revocation).

        Hold it around a holder check *and* what the check allows (applying a command), so
        that no lease ends in between: once a revocation has returned, no command admitted
        under the revoked lease can still act. Re-entrant, so the methods below can be called
        while it is held.
        """
        return self._lock

    # -- presence ----------------------------------------------------------------------------

    def client_alive(self, client: str, role: str = "") -> None:
        """The liveliness token ``alive/<role>/<client>`` appeared."""
        with self._lock:
            self._alive.setdefault(client, set()).add(role)

    def client_gone(self, client: str, role: str = "") -> bool:
        """The token ``alive/<role>/<client>`` vanished. When it was the client's last token,
        its lease (if it holds one) is revoked at once. Returns True if revoked."""
        with self._lock:
            roles = self._alive.get(client)
            if roles is not None:
                roles.discard(role)
                if roles:
                    return False  # another token of this client is still there
                del self._alive[client]
            if client and client == self.holder:
                self._clear()
                return True
            return False

    def presence(self, client: str) -> frozenset[str]:
        """The roles under which ``client`` has a live token (empty: not present)."""
        with self._lock:
            return frozenset(self._alive.get(client, ()))

    # -- requests ----------------------------------------------------------------------------

    def handle(
        self,
        client: str,
        action: str,
        duration_ms: int,
        role: str,
        token: str = "",
        *,
        stamp_ns: int | None = None,
    ) -> LeaseDecision:
        """Apply one request; never raises for a bad request, it is refused with a reason.

        A grant to a new holder comes with a fresh token; ``renew``, ``release`` and a repeated
        ``acquire`` by the holder must present it (the holder's id alone is public). The
        ``stamp_ns`` of a granted request (sender's clock) feeds the holder's delay floor, so
        the first command of a lease is already judged against it.
        """
        with self._lock:
            now = self._clock()
            self._expire(now)
            if not client:
                return self._refuse("bad_client")
            if action not in LEASE_ACTIONS:
                return self._refuse("bad_action")
            holds = bool(self.holder) and client == self.holder
            if action == "release":
                if not holds:
                    return self._refuse("not_holder")
                if not secrets.compare_digest(token, self._token):
                    return self._refuse("bad_token")
                self._clear()
                return LeaseDecision(False, "", 0, "released")
            if role not in LEASE_ROLES:
                return self._refuse("bad_role")
            if self.require_alive and client not in self._alive:
                return self._refuse("not_alive")
            if self.holder and not holds:
                return self._refuse("held_by_other")
            if action == "renew" and not holds:
                return self._refuse("not_holder")
            if holds and not secrets.compare_digest(token, self._token):
                return self._refuse("bad_token")
            if not holds:
                self.epoch += 1
                self._token = self._new_token()
                self._stamps.reset()
            length_ns = min(max(int(duration_ms), self.min_ms), self.max_ms) * 1_000_000
            self.holder = client
            self.role = role
            self.expires_ns = now + length_ns
            if stamp_ns is not None:
                self._stamps.lateness_ns(now, stamp_ns)
            return LeaseDecision(
                True, client, self.expires_ns, token=self._token, remaining_ns=length_ns
            )

    def check(self) -> str:
        """Expire the lease if its time is up; returns the holder now (``""``: none)."""
        with self._lock:
            self._expire(self._clock())
            return self.holder

    def is_holder(self, client: str, token: str) -> bool:
        """Whether ``client``, presenting ``token``, holds an unexpired lease now."""
        with self._lock:
            self._expire(self._clock())
            if not client or client != self.holder:
                return False
            return secrets.compare_digest(token, self._token)

    def lateness_ns(self, stamp_ns: int) -> int:
        """How much later than the holder's fastest message one stamped ``stamp_ns`` (holder's
        clock) arrives now, ns; the holder's clock offset cancels out. Feeds the floor. Call
        it only for a message of the holder (checked with :meth:`is_holder` under :attr:`lock`).
        """
        with self._lock:
            return self._stamps.lateness_ns(self._clock(), stamp_ns)

    # -- internals ---------------------------------------------------------------------------

    def _expire(self, now: int) -> None:
        if self.holder and now >= self.expires_ns:
            self._clear()

    def _clear(self) -> None:
        if self.holder:
            self.epoch += 1
        self.holder = ""
        self.role = ""
        self.expires_ns = 0
        self._token = ""
        self._stamps.reset()

    def _refuse(self, reason: str) -> LeaseDecision:
        remaining = max(self.expires_ns - self._clock(), 0) if self.holder else 0
        return LeaseDecision(False, self.holder, self.expires_ns, reason, remaining_ns=remaining)


def answer_lease_request(
    payload: bytes, *, replies: Headers, leases: LeaseManager, counters: Counters
) -> LeaseReply:
    """Decode one ``lease`` query payload, apply it, and build the reply (headed by
    ``replies``, whose robot is this server's). Never raises for a bad request: it is answered
    with ``granted=False`` and a ``reason`` (``protocol:<reason>`` for an undecodable payload),
    and counted as ``lease_rejected/<reason>``."""
    try:
        req = decode(payload, LeaseRequest)
    except ProtocolError as exc:
        counters.add(f"lease_rejected/{exc.reason}")
        return LeaseReply(
            **replies.at(0), granted=False, holder=leases.holder, reason=f"protocol:{exc.reason}"
        )
    if req.robot != replies.robot:
        d = LeaseDecision(False, leases.holder, 0, "wrong_robot")
    else:
        d = leases.handle(
            req.client, req.action, req.duration_ms, req.role, req.token, stamp_ns=req.stamp_ns
        )
    if not d.granted and d.reason != "released":
        counters.add(f"lease_rejected/{d.reason}")
    header = replies.at(req.seq)  # a reply echoes its request's seq
    return LeaseReply(
        **header,
        granted=d.granted,
        holder=d.holder,
        expires_ns=header["stamp_ns"] + d.remaining_ns if d.expires_ns else 0,  # + time left
        reason=d.reason,
        token=d.token,
    )
