"""Client side of the intention service: live estimates, queries, accept and cancel.

:class:`IntentClient` is what a viewer, a logger or a script uses to follow what the intention
service believes and to answer its offer. It speaks only the wire protocol
(``docs/protocol.md``) over a session opened by :mod:`telesdm.protocol.bus`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from telesdm.protocol.bus import new_client_id, query_payloads
from telesdm.protocol.header import Headers
from telesdm.protocol.messages import (
    AssistReply,
    AssistRequest,
    IntentEstimate,
    Keys,
    ProtocolError,
    decode,
    encode,
)

__all__ = ["IntentClient"]

log = logging.getLogger(__name__)


class IntentClient:
    """Follow and answer the intention service of one robot.

    Args:
        session: An open Zenoh session (left open by :meth:`close`).
        robot: Robot id.
        client_id: Name used in accept/cancel requests (default: a fresh ``intent-client-…`` id).

    Attributes:
        latest: The newest estimate received by subscription, or ``None``; like every
            estimate here it names its trajectory (``trajectory``, a new id for each new
            motion), its ``keyframes`` and, when not ``decided``, the ``reason``.
        status: The newest completion status (``assist/status``), or ``None``.

    Example::

        with open_session(BusConfig(connect=("tcp/127.0.0.1:7447",))) as session:
            with IntentClient(session, robot="pa10") as intent:
                est = intent.current()                 # ask the service (intent/query)
                last = intent.history(50)              # the 50 latest estimates
                if intent.latest is not None and intent.latest.offer:
                    intent.accept(intent.latest.label) # the service takes the lease, completes
    """

    def __init__(self, session: Any, robot: str = "pa10", client_id: str | None = None) -> None:
        self.session = session
        self.keys = Keys(robot)
        self.client_id = client_id or new_client_id("intent-client")
        self.latest: IntentEstimate | None = None
        self.status: AssistReply | None = None
        self._requests = Headers(robot)
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._estimate_callbacks: list[Callable[[IntentEstimate], None]] = []
        self._status_callbacks: list[Callable[[AssistReply], None]] = []
        self._subs = [
            session.declare_subscriber(self.keys.intent, self._on_estimate),
            session.declare_subscriber(self.keys.assist_status, self._on_status),
        ]

    def __enter__(self) -> IntentClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare the subscribers."""
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # the session may be closed already
                pass
        self._subs.clear()

    # ------------------------------------------------------------------ subscriptions

    def on_estimate(self, callback: Callable[[IntentEstimate], None]) -> None:
        """Call ``callback(estimate)`` for every estimate published from now on."""
        self._estimate_callbacks.append(callback)

    def on_status(self, callback: Callable[[AssistReply], None]) -> None:
        """Call ``callback(reply)`` for every completion status published from now on."""
        self._status_callbacks.append(callback)

    def wait_status(
        self, states: tuple[str, ...], timeout_s: float, after_seq: int = -1
    ) -> AssistReply | None:
        """Block until a published status is in ``states`` (newer than ``after_seq``)."""
        with self._changed:
            ok = self._changed.wait_for(
                lambda: (
                    self.status is not None
                    and self.status.state in states
                    and self.status.seq > after_seq
                ),
                timeout=timeout_s,
            )
            return self.status if ok else None

    def _on_estimate(self, sample: Any) -> None:
        try:
            est = decode(sample.payload.to_bytes(), IntentEstimate)
        except ProtocolError as exc:
            log.warning("ignored a bad intent estimate: %s", exc)
            return
        with self._changed:
            self.latest = est
            self._changed.notify_all()
        for cb in self._estimate_callbacks:
            try:
                cb(est)
            except Exception:
                log.exception("intent estimate callback failed")

    def _on_status(self, sample: Any) -> None:
        try:
            rep = decode(sample.payload.to_bytes(), AssistReply)
        except ProtocolError as exc:
            log.warning("ignored a bad assist status: %s", exc)
            return
        with self._changed:
            self.status = rep
            self._changed.notify_all()
        for cb in self._status_callbacks:
            try:
                cb(rep)
            except Exception:
                log.exception("assist status callback failed")

    # ------------------------------------------------------------------ queries

    def history(self, n: int, timeout_s: float = 2.0) -> list[IntentEstimate]:
        """The ``n`` latest estimates the service kept (oldest first); ``n=0``: the current one."""
        out: list[IntentEstimate] = []
        selector = f"{self.keys.intent_query}?history={int(n)}" if n else self.keys.intent_query
        for raw in query_payloads(self.session, selector, timeout_s=timeout_s, every_reply=n > 0):
            try:
                out.append(decode(raw, IntentEstimate))
            except ProtocolError as exc:
                log.warning("ignored a bad intent reply: %s", exc)
        return out

    def current(self, timeout_s: float = 2.0) -> IntentEstimate | None:
        """Ask the service for its current estimate; ``None`` if no service answered."""
        replies = self.history(0, timeout_s)
        return replies[-1] if replies else None

    def _request(self, action: str, task: str, timeout_s: float) -> AssistReply | None:
        req = AssistRequest(
            **self._requests.next(), client=self.client_id, action=action, task=task
        )
        for raw in query_payloads(self.session, self.keys.assist, encode(req), timeout_s):
            try:
                return decode(raw, AssistReply)
            except ProtocolError as exc:
                log.warning("ignored a bad assist reply: %s", exc)
        return None

    def accept(self, task: str = "", timeout_s: float = 2.0) -> AssistReply | None:
        """Accept the offered completion of ``task`` (``""``: whatever is offered).

        The caller must have given the control lease up: the service takes it to complete.
        Returns the service's reply (``state="running"`` when it starts), or ``None``.
        """
        return self._request("accept", task, timeout_s)

    def cancel(self, timeout_s: float = 2.0) -> AssistReply | None:
        """Stop a running completion."""
        return self._request("cancel", "", timeout_s)

    def query_status(self, timeout_s: float = 2.0) -> AssistReply | None:
        """The completion's state now (``idle``, ``offered`` or ``running`` with the client that
        accepted it); changes nothing. ``None`` if no service answered."""
        return self._request("status", "", timeout_s)
