"""RobotLink: the client side of the robot server, used by every controller and observer.

A link declares its liveliness token, keeps the latest :class:`~telesdm.protocol.ArmState`,
queries ``info`` and ``health`` and, for a controller, holds the control lease
(:class:`~telesdm.protocol.lease_link.LeaseLink`) and sends joint commands tagged with its
key. Its stamps never step (the wall clock read once, then advanced by the monotonic clock);
after a server restart it takes the lease again and resumes. API and clocks:
``docs/protocol.md``.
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
from telesdm.protocol.lease_key import LeaseKey
from telesdm.protocol.lease_link import LeaseLink, first_reply
from telesdm.protocol.messages import (
    N_JOINTS,
    ArmState,
    Health,
    JointCommand,
    Keys,
    LeaseReply,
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
        self._closed = threading.Event()
        self._lease = LeaseLink(
            session, self.keys, self.client_id, role, clock_ns=self.stamp_ns, closed=self._closed
        )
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
        self._lease.close()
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

    def _query_retry(self, key: str, timeout_s: float) -> bytes | None:
        # A get() with no matching queryable returns at once: retry until the deadline.
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            got = first_reply(self.session, key, None, max(left, 0.05))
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

    def acquire(self, duration_ms: int = 2000, timeout_s: float = 2.0) -> LeaseReply:
        """Ask for the control lease; while held it is renewed in the background.

        Retries while the server has not yet seen this link's liveliness token or does not
        answer, until ``timeout_s``. A lease held by another client is refused at once
        (``reason == "held_by_other"``). A link that holds the lease renews it.
        """
        return self._lease.acquire(duration_ms, timeout_s)

    def renew(self, timeout_s: float = 1.0) -> LeaseReply:
        """Renew the lease held now (the background renewal does it every tenth of the
        lease's duration), or take it anew if the server no longer knows it."""
        return self._lease.renew(timeout_s)

    def release(self, timeout_s: float = 1.0) -> LeaseReply:
        """Give the lease back (and stop renewing)."""
        return self._lease.release(timeout_s)

    @property
    def token(self) -> str:
        """The public id of the lease held (``""`` without one): it names the lease and
        proves nothing (the lease's key does, and it never leaves this process)."""
        return self._lease.lease_id

    @property
    def lease_key(self) -> LeaseKey | None:
        """The key of the lease held (``None`` without one), agreed with the server by
        Diffie-Hellman; :meth:`send` tags every command with it."""
        return self._lease.key

    @property
    def holds_lease(self) -> bool:
        """Whether this link holds the lease (as of the last reply, and not expired)."""
        return self._lease.holds

    @property
    def lease_stats(self) -> dict[str, int]:
        """The background renewals so far: ``renewals``, ``unanswered``, ``slowest_ms``,
        ``ran_out_here`` (:attr:`LeaseLink.stats`)."""
        return dict(self._lease.stats)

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
        payload, key = encode(cmd), self._lease.key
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
        lease = self._lease.lease_id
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
            if self._lease.lease_id and self._lease.lease_id != lease:
                lease = self._lease.lease_id
                seq = self.send(q)
