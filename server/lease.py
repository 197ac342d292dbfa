"""The control lease: one controller at a time, any number of observers. Pure logic.

:class:`LeaseManager` grants, renews and expires the lease on the server's monotonic clock,
revokes it at once when the holder's last liveliness token ``alive/<role>/<id>`` vanishes, and
agrees a key with each new holder (:mod:`~telesdm.protocol.lease_key`): renewals, releases and
commands count only with that key's tag. It keeps the holder's
:class:`~telesdm.server.clock.DelayFloor`. :func:`answer_lease_request` turns one ``lease``
query into its reply. Rules and clocks: "Lease and watchdog" in ``docs/server.md``.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from telesdm.protocol import Headers, LeaseReply, LeaseRequest, ProtocolError, decode, encode
from telesdm.protocol.lease_key import KeyExchange, LeaseKey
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
    lease: str = ""
    """The lease's public id (granted)."""
    server_key: bytes = b""
    """The server's Diffie-Hellman public value (a granted ``acquire``)."""
    remaining_ns: int = 0
    """Time left of the holder's lease when decided, ns."""
    key: LeaseKey | None = None
    """The lease's key, to tag the reply with (granted, or released)."""


class LeaseManager:
    """Grants, renews, expires and revokes the one control lease. Thread-safe.

    Args:
        min_ms: Shortest lease granted (shorter requests are lengthened).
        max_ms: Longest lease granted (longer requests are shortened).
        clock_ns: Time source in nanoseconds (default: the monotonic clock; lease expiry and
            the receive times of stamps use it, never a clock of another machine).
        require_alive: Grant only to clients whose liveliness token the server has seen.
        lease_id_factory: Makes the public id of each new lease.

    Example:
        >>> from telesdm.protocol.lease_key import KeyExchange
        >>> leases = LeaseManager(clock_ns=lambda: 0)
        >>> leases.client_alive("op-1", "client")
        >>> leases.client_alive("op-2", "client")
        >>> def acquire(client):
        ...     head = Headers("pa10").next()
        ...     return LeaseRequest(**head, client=client, action="acquire", key=KeyExchange().public)
        >>> leases.handle(acquire("op-1")).granted
        True
        >>> leases.handle(acquire("op-2")).reason
        'held_by_other'
    """

    def __init__(
        self,
        *,
        min_ms: int = 100,
        max_ms: int = 10_000,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        require_alive: bool = True,
        lease_id_factory: Callable[[], str] = lambda: secrets.token_hex(8),
    ) -> None:
        self.min_ms = min_ms
        self.max_ms = max_ms
        self._clock = clock_ns
        self.require_alive = require_alive
        self._lock = threading.RLock()
        self._alive: dict[str, set[str]] = {}  # client id -> roles of its live tokens
        self._new_lease_id = lease_id_factory
        self.holder = ""
        self.role = ""
        self.expires_ns = 0
        self.lease = ""
        """The public id of the lease held (``""``: none)."""
        self._client_key = b""  # the holder's public value, from the granting acquire
        self._server_key = b""
        self._last_request_seq = -1  # of the holder's lease requests, this lease
        self._stamps = DelayFloor()  # the holder's clock, from its stamps
        self.epoch = 0
        """Incremented on every change of holder (a new holder starts a new sequence)."""
        self._credentials: tuple[int, LeaseKey | None] = (0, None)

    @property
    def lock(self) -> threading.RLock:
        """The lock every change of the lease takes (grant, release, expiry, revocation).

        Hold it around a holder check *and* what the check allows (applying a command), so
        that no lease ends in between: once a revocation has returned, no command admitted
        under the revoked lease can still act. Re-entrant, so the methods below can be called
        while it is held.
        """
        return self._lock

    @property
    def credentials(self) -> tuple[int, LeaseKey | None]:
        """``(epoch, key)`` of the lease held now (key ``None``: no lease), read without the
        lock: a command's tag is checked against it before any other work, and its admission
        later (under :attr:`lock`) checks that the epoch is still the same."""
        return self._credentials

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
        self, req: LeaseRequest, payload: bytes = b"", tag: bytes | None = None
    ) -> LeaseDecision:
        """Apply one request; never raises for a bad request, it is refused with a reason.

        Args:
            req: The decoded request.
            payload: Its bytes as received (``renew``, ``release``: what the tag is of).
            tag: Its attachment: the tag of the lease's key (``renew``, ``release``).

        An ``acquire`` of a free lease is granted with a new lease id and the server's public
        value; the key is derived from it and ``req.key``. ``renew`` and ``release`` count only
        from the holder, tagged with the lease's key (else ``not_holder``: the holder's id is
        public), with a larger ``seq`` than its earlier requests (a replay is refused). An ``acquire`` repeated with the granting public value
        (its reply was lost) is answered with the same grant and changes nothing. The granting
        request's stamp starts the holder's delay floor; renewals feed it.
        """
        with self._lock:
            now = self._clock()
            self._expire(now)
            client, action = req.client, req.action
            if not client:
                return self._refuse("bad_client")
            if action not in LEASE_ACTIONS:
                return self._refuse("bad_action")
            holds = bool(self.holder) and client == self.holder
            key = self._credentials[1]
            if action == "release":
                if not holds:
                    return self._refuse("not_holder")
                if key is None or not key.verify(payload, tag):
                    return self._refuse("not_holder")  # its id, not its key
                if req.seq <= self._last_request_seq:
                    return self._refuse("seq_not_increasing")
                self._clear()
                return LeaseDecision(False, "", 0, "released", key=key)
            if req.role not in LEASE_ROLES:
                return self._refuse("bad_role")
            if self.require_alive and client not in self._alive:
                return self._refuse("not_alive")
            if self.holder and not holds:
                return self._refuse("held_by_other")
            if action == "renew" and not holds:
                return self._refuse("not_holder")
            if not holds:
                return self._grant(req, now)
            if action == "acquire" and req.key and req.key == self._client_key:
                return self._decision(now, server_key=self._server_key)  # a lost reply's repeat
            if key is None or not key.verify(payload, tag):  # the holder's id, not its key
                return self._refuse("held_by_other" if action == "acquire" else "not_holder")
            if req.seq <= self._last_request_seq:
                return self._refuse("seq_not_increasing")
            self._last_request_seq = req.seq
            self.role = req.role
            self.expires_ns = now + self._length_ns(req.duration_ms)
            self._stamps.lateness_ns(now, req.stamp_ns)
            return self._decision(now)

    def check(self) -> str:
        """Expire the lease if its time is up; returns the holder now (``""``: none)."""
        with self._lock:
            self._expire(self._clock())
            return self.holder

    def is_holder(self, client: str, epoch: int) -> bool:
        """Whether ``client`` holds the lease of ``epoch`` (unexpired) now."""
        with self._lock:
            self._expire(self._clock())
            return bool(client) and client == self.holder and epoch == self.epoch

    def lateness_ns(self, stamp_ns: int) -> int:
        """How much later than the holder's fastest message one stamped ``stamp_ns`` (holder's
        clock) arrives now, ns; the holder's clock offset cancels out. Feeds the floor. Call
        it only for an authentic message of the holder (:meth:`is_holder`, under :attr:`lock`).
        """
        with self._lock:
            return self._stamps.lateness_ns(self._clock(), stamp_ns)

    # -- internals ---------------------------------------------------------------------------

    def _grant(self, req: LeaseRequest, now: int) -> LeaseDecision:
        exchange = KeyExchange()
        lease = self._new_lease_id()
        try:
            key = exchange.derive(
                req.key, client_public=req.key, robot=req.robot, client=req.client, lease=lease
            )
        except ValueError:
            return self._refuse("bad_key")
        self.epoch += 1
        self.holder, self.role, self.lease = req.client, req.role, lease
        self.expires_ns = now + self._length_ns(req.duration_ms)
        self._client_key, self._server_key = req.key, exchange.public
        self._last_request_seq = req.seq
        self._stamps.reset()
        self._stamps.lateness_ns(now, req.stamp_ns)
        self._credentials = (self.epoch, key)
        return self._decision(now, server_key=exchange.public)

    def _decision(self, now: int, server_key: bytes = b"") -> LeaseDecision:
        return LeaseDecision(
            True,
            self.holder,
            self.expires_ns,
            lease=self.lease,
            server_key=server_key,
            remaining_ns=self.expires_ns - now,
            key=self._credentials[1],
        )

    def _length_ns(self, duration_ms: int) -> int:
        return min(max(int(duration_ms), self.min_ms), self.max_ms) * 1_000_000

    def _expire(self, now: int) -> None:
        if self.holder and now >= self.expires_ns:
            self._clear()

    def _clear(self) -> None:
        if self.holder:
            self.epoch += 1
        self.holder = ""
        self.role = ""
        self.expires_ns = 0
        self.lease = ""
        self._client_key = self._server_key = b""
        self._last_request_seq = -1
        self._stamps.reset()
        self._credentials = (self.epoch, None)

    def _refuse(self, reason: str) -> LeaseDecision:
        remaining = max(self.expires_ns - self._clock(), 0) if self.holder else 0
        return LeaseDecision(False, self.holder, self.expires_ns, reason, remaining_ns=remaining)


def answer_lease_request(
    payload: bytes,
    tag: bytes | None = None,
    *,
    replies: Headers,
    leases: LeaseManager,
    counters: Counters,
) -> tuple[bytes, bytes | None]:
    """Decode one ``lease`` query (its payload and attachment), apply it, and encode the reply
    (headed by ``replies``, whose robot is this server's) with its tag (granted or released:
    the lease's key confirms itself to the holder; otherwise ``None``). Never raises for a bad
    request: it is answered with ``granted=False`` and a ``reason`` (``protocol:<reason>`` for
    an undecodable payload), and counted as ``lease_rejected/<reason>``."""
    try:
        req = decode(payload, LeaseRequest)
    except ProtocolError as exc:
        counters.add(f"lease_rejected/{exc.reason}")
        reply = LeaseReply(
            **replies.at(0), granted=False, holder=leases.holder, reason=f"protocol:{exc.reason}"
        )
        return encode(reply), None
    if req.robot != replies.robot:
        d = LeaseDecision(False, leases.holder, 0, "wrong_robot")
    else:
        d = leases.handle(req, payload, tag)
    if not d.granted and d.reason != "released":
        counters.add(f"lease_rejected/{d.reason}")
    header = replies.at(req.seq)  # a reply echoes its request's seq
    out = encode(
        LeaseReply(
            **header,
            granted=d.granted,
            holder=d.holder,
            expires_ns=header["stamp_ns"] + d.remaining_ns if d.expires_ns else 0,  # + time left
            reason=d.reason,
            lease=d.lease,
            key=d.server_key,
        )
    )
    return out, d.key.tag(out) if d.key is not None else None
