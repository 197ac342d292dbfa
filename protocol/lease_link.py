"""The client side of the control lease: acquire, renew in the background, release.

:class:`LeaseLink` makes a fresh ephemeral key pair for each lease, derives the lease's key
from the server's reply (and checks that the reply carries its tag), tags its renewals and
releases with it, and renews on its own thread a tenth of the lease's duration after the last
granted request, waiting for a late reply as long as the lease lasts. No reply is not a refusal,
and a lease that ran out here is renewed with its key before anything else (the server's ends a
little later). :class:`~telesdm.protocol.robot_link.RobotLink` holds one and tags its commands
with :attr:`LeaseLink.key`. Rules: ``docs/protocol.md``; under load: ``docs/server.md``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from telesdm.protocol.bus import zenoh
from telesdm.protocol.header import Headers
from telesdm.protocol.keys import Keys
from telesdm.protocol.lease_key import KeyExchange, LeaseKey
from telesdm.protocol.messages import LeaseReply, LeaseRequest, decode, encode

__all__ = ["RENEW_EVERY", "LeaseLink", "first_reply"]

log = logging.getLogger(__name__)

RENEW_EVERY = 0.1
"""A renewal goes out this fraction of the lease's duration after the last granted request was
sent (every 0.2 s of a 2 s lease): nine tenths of the lease are left for it to be sent, answered
and the answer read by a starved process or server (round trips of 0.75 s and thread wake-ups
0.6 s late were measured at a load of 17 on two cores)."""

RETRY_FRACTION = 0.05
"""A renewal that got no reply is tried again this fraction of the lease's duration after it
was sent (0.1 s for a 2 s lease), not a whole renewal period later."""


def first_reply(
    session: zenoh.Session,
    key: str,
    payload: bytes | None,
    timeout_s: float,
    tag: bytes | None = None,
) -> tuple[bytes, bytes | None] | None:
    """The payload and attachment of the first reply to a get on ``key``, or ``None``."""
    for reply in session.get(key, payload=payload, timeout=timeout_s, attachment=tag):
        if reply.ok is not None:
            att = reply.ok.attachment
            return reply.ok.payload.to_bytes(), att.to_bytes() if att is not None else None
    return None


class LeaseLink:
    """The control lease of one client, as the client holds it.

    Args:
        session: An open Zenoh session.
        keys: The robot's keys.
        client_id: The client's id (its liveliness token must be declared).
        role: ``teleop`` or ``assist``.
        clock_ns: The stamp of its requests (Unix ns that never step).
        closed: Set when the owner closes: the renewal thread ends.

    Attributes:
        key: The key of the lease held (``None`` without one); never sent.
        lease_id: The lease's public id (``""`` without one).
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        client_id: str,
        role: str,
        *,
        clock_ns: Callable[[], int],
        closed: threading.Event,
    ) -> None:
        self.session = session
        self._keys = keys
        self.client_id = client_id
        self.role = role
        self._requests = Headers(keys.robot, clock_ns=clock_ns)
        self._closed = closed
        self._want_lease = False
        self._holds = False
        self.lease_id = ""
        self.key: LeaseKey | None = None
        self._exchange: KeyExchange | None = None  # of the acquire in flight (kept for retries)
        self._expires_mono_ns = 0  # when the lease held runs out, on time.monotonic_ns
        self._granted_mono_ns = 0  # when the request of the last grant was sent
        self._tried_mono_ns = 0  # when the last renewal was sent
        self._duration_ms = 2000
        self._renewer: threading.Thread | None = None
        self._one_at_a_time = threading.Lock()  # requests go out and are answered in seq order
        self.stats: dict[str, int] = {}
        """The background renewals: ``renewals`` sent, ``unanswered`` (no reply while the
        lease lasted), ``slowest_ms`` (the longest round trip of an answered one),
        ``ran_out_here`` (renewals sent after the lease had run out on this side's clock)."""

    def close(self) -> None:
        """Release the lease (if held) and stop renewing."""
        if self._holds:
            try:
                self.release()
            except Exception:
                pass
        self._closed.set()
        self._want_lease = False
        if self._renewer is not None:
            self._renewer.join(timeout=2.0)

    def _lease_request(
        self, action: str, duration_ms: int, timeout_s: float
    ) -> tuple[LeaseReply, int, LeaseKey | None]:
        """The reply, when the lease it grants runs out on this link's monotonic clock, and
        the lease's key (``None`` unless granted).

        An ``acquire`` carries this link's ephemeral public value (the same one on retries, so
        that the repeat of a request whose reply was lost gets the same grant); ``renew`` and
        ``release`` carry the tag of the lease's key. A grant counts only if its own tag is
        that key's (the server derived the same key); otherwise it is refused as ``bad_mac``.
        """
        with self._one_at_a_time:
            return self._request_locked(action, duration_ms, timeout_s)

    def _request_locked(
        self, action: str, duration_ms: int, timeout_s: float
    ) -> tuple[LeaseReply, int, LeaseKey | None]:
        sent_mono_ns = time.monotonic_ns()
        exchange = key = None
        if action == "acquire":
            exchange = self._exchange = self._exchange or KeyExchange()
        else:
            key = self.key
        req = LeaseRequest(
            **self._requests.next(),
            client=self.client_id,
            action=action,
            duration_ms=duration_ms,
            role=self.role,
            key=exchange.public if exchange is not None else b"",
        )
        payload = encode(req)
        got = first_reply(
            self.session,
            self._keys.lease,
            payload,
            timeout_s,
            key.tag(payload) if key is not None else None,
        )
        if got is None:
            no_server = LeaseReply(**self._requests.at(0), granted=False, reason="no_server")
            return no_server, 0, None
        raw, tag = got
        rep = decode(raw, LeaseReply)
        if rep.granted and exchange is not None and rep.key:
            try:
                key = exchange.derive(
                    rep.key,
                    client_public=exchange.public,
                    robot=self._keys.robot,
                    client=self.client_id,
                    lease=rep.lease,
                )
            except ValueError:
                key = None
        if rep.granted and (key is None or not key.verify(raw, tag)):
            log.warning("%s: a lease reply without the lease's tag: ignored", self.client_id)
            rep = LeaseReply(**self._requests.at(rep.seq), granted=False, reason="bad_mac")
        if rep.granted and exchange is not None:
            self._exchange = None  # used: the next lease gets a new key pair
        # The server's time left counts from its decision; counted here from the request (a
        # little earlier), the lease ends a little early on this side, never late.
        expires = sent_mono_ns + max(rep.expires_ns - rep.stamp_ns, 0)
        return rep, expires, key if rep.granted else None

    def acquire(self, duration_ms: int = 2000, timeout_s: float = 2.0) -> LeaseReply:
        """Ask for the control lease; while held it is renewed in the background.

        Retries while the server has not yet seen this link's liveliness token or does not
        answer, until ``timeout_s``. A lease held by another client is refused at once
        (``reason == "held_by_other"``). A link that holds the lease renews it.
        """
        self._duration_ms = int(duration_ms)
        if self._holds:  # held (or run out here only): renewed with its key, never replaced
            rep = self.renew(timeout_s)
            if rep.granted or self._holds:  # granted, or no reply: the lease stands
                return rep
        deadline = time.monotonic() + timeout_s
        while True:
            rep, expires, key = self._lease_request(
                "acquire", self._duration_ms, max(timeout_s, 0.1)
            )
            if rep.granted or rep.reason not in ("not_alive", "no_server"):
                break
            if time.monotonic() >= deadline:
                break
            time.sleep(0.02)
        self._update_lease(rep, expires, key)
        if rep.granted:
            self._want_lease = True
            self._ensure_renewer()
        return rep

    def renew(self, timeout_s: float = 1.0) -> LeaseReply:
        """Renew the lease held now (the background renewal does it every tenth of the
        lease's duration), or take it anew if the server no longer knows it."""
        return self._renew_once(timeout_s)

    def release(self, timeout_s: float = 1.0) -> LeaseReply:
        """Give the lease back (and stop renewing)."""
        self._want_lease = False
        rep, _, _ = self._lease_request("release", 0, timeout_s)
        self._drop_lease()
        return rep

    @property
    def holds(self) -> bool:
        """Whether the lease is held (as of the last reply, and not expired)."""
        return self._holds and time.monotonic_ns() < self._expires_mono_ns

    def _update_lease(self, rep: LeaseReply, expires_mono_ns: int, key: LeaseKey | None) -> None:
        if rep.granted:
            self.lease_id, self.key = rep.lease, key
            self._expires_mono_ns, self._holds = expires_mono_ns, True
            self._granted_mono_ns = expires_mono_ns - self._length_ns(rep)
        else:
            self._drop_lease()

    def _drop_lease(self) -> None:
        self._holds, self._expires_mono_ns = False, 0
        self.lease_id, self.key = "", None

    @staticmethod
    def _length_ns(rep: LeaseReply) -> int:
        return max(rep.expires_ns - rep.stamp_ns, 0)

    def _ensure_renewer(self) -> None:
        if self._renewer is None or not self._renewer.is_alive():
            self._renewer = threading.Thread(
                target=self._renew_loop, name=f"lease-{self.client_id}", daemon=True
            )
            self._renewer.start()

    def _renew_loop(self) -> None:
        while not self._closed.is_set() and self._want_lease:
            due_s, wait_s = self._next_renewal()
            if due_s > 0 and (self._closed.wait(due_s) or not self._want_lease):
                return
            try:
                self._tried_mono_ns = sent_ns = time.monotonic_ns()
                rep = self._renew_once(timeout_s=wait_s)
                self._count_renewal(rep, (time.monotonic_ns() - sent_ns) / 1e6)
            except Exception:
                log.exception("lease renewal failed")
                self._closed.wait(RETRY_FRACTION * self._duration_ms / 1000.0)

    def _count_renewal(self, rep: LeaseReply, round_trip_ms: float) -> None:
        stats = self.stats
        stats["renewals"] = stats.get("renewals", 0) + 1
        if rep.reason == "no_server":
            stats["unanswered"] = stats.get("unanswered", 0) + 1
        else:
            stats["slowest_ms"] = max(stats.get("slowest_ms", 0), round(round_trip_ms))

    def _next_renewal(self) -> tuple[float, float]:
        """Seconds until the next renewal is due, and how long it may wait for its reply.

        Due :data:`RENEW_EVERY` of the duration after the last granted request was sent, but
        not sooner than :data:`RETRY_FRACTION` after the last try; it waits for its reply
        while the lease lasts here (at least a renewal period): a reply that comes late, from
        a starved server or to a starved client, still counts.
        """
        period_ns = max(int(self._duration_ms * 1e6 * RENEW_EVERY), 20_000_000)
        retry_ns = max(int(self._duration_ms * 1e6 * RETRY_FRACTION), 20_000_000)
        now = time.monotonic_ns()
        if self._holds:
            due = max(self._granted_mono_ns + period_ns, self._tried_mono_ns + retry_ns)
        else:  # wanted, not held: try to take it again every period
            due = self._tried_mono_ns + period_ns
        wait_ns = max(period_ns, self._expires_mono_ns - max(now, due))
        return (due - now) / 1e9, wait_ns / 1e9

    def _renew_once(self, timeout_s: float) -> LeaseReply:
        """Renew the lease held (or take it anew). No reply is not a refusal: the lease, its
        key and its expiry stand until a reply refuses it (a loaded machine can delay
        renewals without losing the arm). A lease that ran out here is renewed with its key
        too: this side counts its time from the request, the server from its decision, so the
        server may well still hold it for us; only its refusal makes the link acquire anew."""
        held = self._holds
        if held and time.monotonic_ns() >= self._expires_mono_ns:
            log.warning("%s: lease ran out here before a renewal was answered", self.client_id)
            self.stats["ran_out_here"] = self.stats.get("ran_out_here", 0) + 1
        action = "renew" if held else "acquire"
        rep, expires, key = self._lease_request(action, self._duration_ms, timeout_s)
        if held and rep.reason in ("not_holder", "bad_mac") and self._want_lease:
            self._drop_lease()  # a new lease (it ended at the server, or the server restarted)
            rep, expires, key = self._lease_request("acquire", self._duration_ms, timeout_s)
        if not self._want_lease or (rep.reason == "no_server" and self._holds):
            return rep
        if rep.granted and not self._holds:
            log.info("%s: lease (re)acquired", self.client_id)
        elif not rep.granted and self._holds:
            log.warning("%s: lease lost (%s)", self.client_id, rep.reason)
        self._update_lease(rep, expires, key)
        return rep
