"""RobotLink: the client side of the robot server, used by every controller and observer.

A link declares its liveliness token, keeps the latest :class:`~telesdm.protocol.ArmState`,
queries ``info`` and ``health`` and, for a controller, holds the control lease (renewed in the
background) and sends joint commands. Its stamps never step (the wall clock read once, then
advanced by the monotonic clock); after a server restart it takes the lease again and
resumes. API and clocks: ``docs/protocol.md``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

import numpy as np

from telesdm.errors import TelesdmError
from telesdm.protocol.bus import new_client_id, zenoh
from telesdm.protocol.header import Headers
from telesdm.protocol.lease_key import KeyExchange, LeaseKey
from telesdm.protocol.messages import (
    N_JOINTS,
    ArmState,
    Health,
    JointCommand,
    Keys,
    LeaseReply,
    LeaseRequest,
    ProtocolError,
    RobotInfo,
    decode,
    encode,
    now_ns,
)

__all__ = ["LinkError", "RobotLink"]

log = logging.getLogger(__name__)


class LinkError(TelesdmError, TimeoutError):
    """The server did not answer (``what``: the request) within ``timeout_s``."""

    def __init__(self, what: str, timeout_s: float, detail: str = "") -> None:
        super().__init__(f"{what}: no answer within {timeout_s:g} s {detail}".strip())
        self.what = what
        self.timeout_s = timeout_s
        self.detail = detail


class RobotLink:
    """Connection of one client process to one robot server.

    Args:
        session: An open Zenoh session (the link does not close it).
        robot: Robot id (key prefix ``telesdm/<robot>/``).
        client_id: This client's id on the bus (default: ``<role>-<random>``).
        role: ``teleop`` or ``assist``: the server's mode while this link holds the lease.

    Example::

        with open_session(BusConfig(connect=("tcp/127.0.0.1:7447",))) as session:
            with RobotLink(session, robot="pa10", client_id="op-1") as link:
                link.wait_for_server(5.0)
                link.acquire()
                state = link.step(link.info().q_home, timeout_s=1.0)   # lockstep server
    """

    def __init__(
        self,
        session: zenoh.Session,
        robot: str = "pa10",
        client_id: str | None = None,
        role: str = "teleop",
    ) -> None:
        if client_id is not None and (not client_id or any(c in client_id for c in "/*$#?")):
            raise ValueError(
                f"client_id {client_id!r} must be a non-empty key chunk without / * $ # ?"
            )
        self.session = session
        self.keys = Keys(robot)
        self.robot = robot
        self.client_id = client_id or new_client_id(role)
        self.role = role
        self._cond = threading.Condition()
        self._state: ArmState | None = None
        self._n_received = 0
        self._callbacks: list[Callable[[ArmState], None]] = []
        self._wall0_ns, self._mono0_ns = now_ns(), time.monotonic_ns()
        self._commands = Headers(robot, clock_ns=self.stamp_ns)
        self._lease_requests = Headers(robot, clock_ns=self.stamp_ns)
        self._want_lease = False
        self._holds = False
        self._lease_id = ""
        self._lease_key: LeaseKey | None = None  # agreed with the server, never sent
        self._exchange: KeyExchange | None = None  # of the acquire in flight (kept for retries)
        self._expires_mono_ns = 0  # when the lease held runs out, on time.monotonic_ns
        self._duration_ms = 2000
        self._closed = threading.Event()
        self._renewer: threading.Thread | None = None
        self.decode_errors = 0
        self._token = session.liveliness().declare_token(self.keys.alive("client", self.client_id))
        self._sub = session.declare_subscriber(self.keys.state, self._on_state)
        self._pub = session.declare_publisher(
            self.keys.command,
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
        )

    # -- context manager ---------------------------------------------------------------------

    def __enter__(self) -> RobotLink:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Release the lease (if held), undeclare everything. The session stays open."""
        if self._closed.is_set():
            return
        if self._holds:
            try:
                self.release()
            except Exception:
                pass
        self._closed.set()
        self._want_lease = False
        if self._renewer is not None:
            self._renewer.join(timeout=2.0)
        for ent in (self._pub, self._sub, self._token):
            try:
                ent.undeclare()
            except Exception:
                pass

    # -- state -------------------------------------------------------------------------------

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), ArmState)
        except ProtocolError:
            self.decode_errors += 1
            return
        with self._cond:
            self._state = st
            self._n_received += 1
            self._cond.notify_all()
            callbacks = list(self._callbacks)
        for cb in callbacks:
            try:
                cb(st)
            except Exception:
                log.exception("state callback failed")

    def state(self) -> ArmState | None:
        """The latest state received, or ``None`` before the first."""
        with self._cond:
            return self._state

    def wait_state(
        self, after_seq: int | None = None, timeout_s: float = 1.0, *, cmd_seq: int | None = None
    ) -> ArmState | None:
        """Wait for a state newer than ``after_seq`` (default: the latest one now).

        Args:
            after_seq: Return a state whose ``seq`` is larger. ``None``: the next state
                received after this call.
            timeout_s: How long to wait.
            cmd_seq: If given, wait instead for a state that reflects this link's command
                ``cmd_seq``: its ``controller`` is this link and its ``cmd_seq >= cmd_seq``
                (``cmd_seq`` counts the commands of whichever client sent the last one).

        Returns:
            The state, or ``None`` on timeout.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            n0 = self._n_received

            def ready() -> bool:
                st = self._state
                if st is None:
                    return False
                if cmd_seq is not None:
                    return st.controller == self.client_id and st.cmd_seq >= cmd_seq
                if after_seq is None:
                    return self._n_received > n0
                return st.seq > after_seq

            while not ready():
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return self._state

    def on_state(self, callback: Callable[[ArmState], None]) -> None:
        """Also call ``callback(state)`` for every state (on a Zenoh thread; keep it short)."""
        with self._cond:
            self._callbacks.append(callback)

    # -- queries -----------------------------------------------------------------------------

    def _query(
        self, key: str, payload: bytes | None, timeout_s: float, tag: bytes | None = None
    ) -> tuple[bytes, bytes | None] | None:
        """The first reply's payload and attachment, or ``None``."""
        replies = self.session.get(key, payload=payload, timeout=timeout_s, attachment=tag)
        for reply in replies:
            if reply.ok is not None:
                att = reply.ok.attachment
                return reply.ok.payload.to_bytes(), att.to_bytes() if att is not None else None
        return None

    def _query_retry(self, key: str, timeout_s: float) -> bytes | None:
        # A get() with no matching queryable returns at once: retry until the deadline.
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            got = self._query(key, None, max(left, 0.05))
            if got is not None or left <= 0 or self._closed.is_set():
                return got[0] if got is not None else None
            time.sleep(min(0.05, max(left, 0.0)))

    def info(self, timeout_s: float = 2.0) -> RobotInfo:
        """The robot's description (URDF text, limits, home pose, scene).

        Raises:
            LinkError: If no server answered in time.
        """
        raw = self._query_retry(self.keys.info, timeout_s)
        if raw is None:
            raise LinkError("info", timeout_s)
        return decode(raw, RobotInfo)

    def health(self, timeout_s: float = 2.0) -> Health:
        """The server's counters now (figures are only in the periodic publication)."""
        raw = self._query_retry(self.keys.health, timeout_s)
        if raw is None:
            raise LinkError("health", timeout_s)
        return decode(raw, Health)

    def wait_for_server(self, timeout_s: float = 5.0) -> bool:
        """Wait until a server's liveliness token and its info queryable are there."""
        deadline = time.monotonic() + timeout_s
        key = self.keys.alive("server", "*")
        while not self._closed.is_set():
            left = deadline - time.monotonic()
            replies = list(self.session.liveliness().get(key, timeout=max(min(left, 1.0), 0.05)))
            if any(r.ok is not None for r in replies):
                return True
            if left <= 0:
                return False
            time.sleep(min(0.05, max(left, 0.0)))
        return False

    # -- lease -------------------------------------------------------------------------------

    def stamp_ns(self) -> int:
        """The stamp for a message sent now: Unix ns that never step (see the module doc)."""
        return self._wall0_ns + time.monotonic_ns() - self._mono0_ns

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
        sent_mono_ns = time.monotonic_ns()
        exchange = key = None
        if action == "acquire":
            exchange = self._exchange = self._exchange or KeyExchange()
        else:
            key = self._lease_key
        req = LeaseRequest(
            **self._lease_requests.next(),
            client=self.client_id,
            action=action,
            duration_ms=duration_ms,
            role=self.role,
            key=exchange.public if exchange is not None else b"",
        )
        payload = encode(req)
        got = self._query(
            self.keys.lease, payload, timeout_s, key.tag(payload) if key is not None else None
        )
        if got is None:
            no_server = LeaseReply(**self._lease_requests.at(0), granted=False, reason="no_server")
            return no_server, 0, None
        raw, tag = got
        rep = decode(raw, LeaseReply)
        if rep.granted and exchange is not None and rep.key:
            try:
                key = exchange.derive(
                    rep.key,
                    client_public=exchange.public,
                    robot=self.robot,
                    client=self.client_id,
                    lease=rep.lease,
                )
            except ValueError:
                key = None
        if rep.granted and (key is None or not key.verify(raw, tag)):
            log.warning("%s: a lease reply without the lease's tag: ignored", self.client_id)
            rep = LeaseReply(**self._lease_requests.at(rep.seq), granted=False, reason="bad_mac")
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
        if self.holds_lease:
            rep = self.renew(timeout_s)
            if rep.granted:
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
        """Renew the lease held now (the background renewal does it every quarter of the
        lease's duration), or take it anew if the server no longer knows it."""
        return self._renew_once(timeout_s)

    def release(self, timeout_s: float = 1.0) -> LeaseReply:
        """Give the lease back (and stop renewing)."""
        self._want_lease = False
        rep, _, _ = self._lease_request("release", 0, timeout_s)
        self._drop_lease()
        return rep

    @property
    def token(self) -> str:
        """The public id of the lease held (``""`` without one): it names the lease and
        proves nothing (the lease's key does, and it never leaves this process)."""
        return self._lease_id

    @property
    def lease_key(self) -> LeaseKey | None:
        """The key of the lease held (``None`` without one), agreed with the server by
        Diffie-Hellman; :meth:`send` tags every command with it."""
        return self._lease_key

    @property
    def holds_lease(self) -> bool:
        """Whether this link holds the lease (as of the last reply, and not expired)."""
        return self._holds and time.monotonic_ns() < self._expires_mono_ns

    def _update_lease(self, rep: LeaseReply, expires_mono_ns: int, key: LeaseKey | None) -> None:
        if rep.granted:
            self._lease_id, self._lease_key = rep.lease, key
            self._expires_mono_ns, self._holds = expires_mono_ns, True
        else:
            self._drop_lease()

    def _drop_lease(self) -> None:
        self._holds, self._expires_mono_ns = False, 0
        self._lease_id, self._lease_key = "", None

    def _ensure_renewer(self) -> None:
        if self._renewer is None or not self._renewer.is_alive():
            self._renewer = threading.Thread(
                target=self._renew_loop, name=f"lease-{self.client_id}", daemon=True
            )
            self._renewer.start()

    def _renew_loop(self) -> None:
        while not self._closed.is_set() and self._want_lease:
            interval = max(self._duration_ms / 4000.0, 0.02)
            if self._closed.wait(interval) or not self._want_lease:
                return
            try:
                self._renew_once(timeout_s=interval)
            except Exception:
                log.exception("lease renewal failed")

    def _renew_once(self, timeout_s: float) -> LeaseReply:
        """Renew the lease held (or take it anew). No reply is not a refusal: the lease, its
        key and its expiry stand until a reply refuses it or it runs out (a loaded machine
        can delay one renewal without losing the arm)."""
        held = self._holds
        if held and time.monotonic_ns() >= self._expires_mono_ns:
            held = False  # it ran out here first, so it has at the server too
            log.warning("%s: lease ran out unrenewed", self.client_id)
            self._drop_lease()
        action = "renew" if held else "acquire"
        rep, expires, key = self._lease_request(action, self._duration_ms, timeout_s)
        if held and rep.reason in ("not_holder", "bad_mac") and self._want_lease:
            self._drop_lease()  # a new lease (e.g. after a server restart)
            rep, expires, key = self._lease_request("acquire", self._duration_ms, timeout_s)
        if not self._want_lease or (rep.reason == "no_server" and self._holds):
            return rep
        if rep.granted and not self._holds:
            log.info("%s: lease (re)acquired", self.client_id)
        elif not rep.granted and self._holds:
            log.warning("%s: lease lost (%s)", self.client_id, rep.reason)
        self._update_lease(rep, expires, key)
        return rep

    # -- commands ----------------------------------------------------------------------------

    def _why(self) -> str:
        """The server's rejection counts, to explain a command that went unanswered."""
        try:
            rejected = {k: v for k, v in self.health(0.5).counters.items() if "rejected/" in k}
        except LinkError:
            return "; the server does not answer"
        return f"; server's rejections so far: {rejected}" if rejected else ""

    def send(self, q: np.ndarray | Any) -> int:
        """Publish a joint target, shape (6,), rad. Returns its sequence number."""
        arr = np.asarray(q, dtype=np.float32).reshape(-1)
        if arr.shape != (N_JOINTS,):
            raise ValueError(f"expected {N_JOINTS} joint targets, got shape {arr.shape}")
        cmd = JointCommand(**self._commands.next(), client=self.client_id, q=arr)
        payload, key = encode(cmd), self._lease_key
        self._pub.put(payload, attachment=key.tag(payload) if key is not None else None)
        return cmd.seq

    def step(self, q: np.ndarray | Any, timeout_s: float = 1.0) -> ArmState:
        """Send ``q`` and wait for the first state that reflects it (``cmd_seq >= seq``).

        If the lease is taken anew while waiting (it ran out, or the server restarted), the
        command went out tagged with the dead lease's key and was refused: it is sent again.
        In lockstep a refused command does not advance the simulation, so the re-send keeps
        the run deterministic.

        Raises:
            LinkError: If no such state arrives in time (command rejected, no server).
        """
        deadline = time.monotonic() + timeout_s
        lease = self._lease_id
        seq = self.send(q)
        while True:
            left = deadline - time.monotonic()
            st = self.wait_state(timeout_s=min(max(left, 0.0), 0.05), cmd_seq=seq)
            if st is not None:
                return st
            if left <= 0:
                raise LinkError(
                    "step", timeout_s, f"(command seq {seq} not reflected{self._why()})"
                )
            if self._lease_id and self._lease_id != lease:
                lease = self._lease_id
                seq = self.send(q)
