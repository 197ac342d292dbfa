"""Test helper: the client side of the lease without a bus, against a server's LeaseManager.

It does what ``RobotLink`` does on the wire -- an acquire with an ephemeral public value, the
lease's key derived from the reply, renewals, releases and commands tagged with it -- so that
the lease manager and the command filter are tested with authentic and forged messages alike.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from telesdm.protocol import Headers, JointCommand, LeaseRequest, encode
from telesdm.protocol.lease_key import KeyExchange, LeaseKey
from telesdm.server.lease import LeaseDecision, LeaseManager


class LeaseClient:
    """One client of ``leases`` named ``client``.

    Attributes:
        key: The key of the lease it was last granted (``None`` before).
        last: The last decision it got.
    """

    def __init__(self, leases: LeaseManager, client: str, robot: str = "pa10") -> None:
        self.leases = leases
        self.client = client
        self.robot = robot
        self.requests = Headers(robot)
        self.commands = Headers(robot)
        self.key: LeaseKey | None = None
        self.last: LeaseDecision | None = None

    def acquire(
        self, duration_ms: int = 2000, role: str = "teleop", stamp_ns: int | None = None
    ) -> LeaseDecision:
        """Ask for the lease with a fresh key pair; keeps the lease's key when granted."""
        exchange = KeyExchange()
        req = self.request("acquire", duration_ms, role, stamp_ns, key=exchange.public)
        d = self.last = self.leases.handle(req, encode(req))
        if d.granted:
            self.key = exchange.derive(
                d.server_key,
                client_public=exchange.public,
                robot=self.robot,
                client=self.client,
                lease=d.lease,
            )
        return d

    def send(
        self,
        action: str,
        duration_ms: int = 2000,
        role: str = "teleop",
        stamp_ns: int | None = None,
        key: LeaseKey | None = None,
    ) -> LeaseDecision:
        """A ``renew`` or ``release`` tagged with ``key`` (default: the lease's)."""
        req = self.request(action, duration_ms, role, stamp_ns)
        payload = encode(req)
        key = key or self.key
        tag = key.tag(payload) if key is not None else None
        self.last = self.leases.handle(req, payload, tag)
        return self.last

    def command(
        self, q: Any = None, key: LeaseKey | None = None, **fields: Any
    ) -> tuple[bytes, bytes | None]:
        """A command payload and its tag (``key``, default the lease's); ``fields`` override
        the header and body (``seq``, ``stamp_ns``, ``client``, ``robot``)."""
        head = {**self.commands.next(), "client": self.client, **fields}
        arr = np.zeros(6, np.float32) if q is None else np.asarray(q, np.float32)
        payload = encode(JointCommand(q=arr, **head))
        key = key or self.key
        return payload, key.tag(payload) if key is not None else None

    def request(
        self, action: str, duration_ms: int, role: str, stamp_ns: int | None, key: bytes = b""
    ) -> LeaseRequest:
        """The next lease request of this client (not sent)."""
        head = self.requests.next()
        if stamp_ns is not None:
            head["stamp_ns"] = stamp_ns
        return LeaseRequest(
            **head, client=self.client, action=action, duration_ms=duration_ms, role=role, key=key
        )
