"""Presence on the bus, from the liveliness tokens ``telesdm/<robot>/alive/<role>/<id>``.

:func:`refuse_second_server` keeps a second server for one robot off the bus (two would
interleave their states and grant leases independently); :func:`note_presence` feeds every
token that appears or vanishes to the lease manager, which revokes a departed holder's lease.
"""

from __future__ import annotations

import logging
import time

from telesdm.errors import ConfigError
from telesdm.protocol import Keys
from telesdm.protocol.bus import zenoh
from telesdm.server.lease import LeaseManager

__all__ = ["OTHER_SERVER_TIMEOUT_S", "OTHER_SERVER_WAIT_S", "note_presence", "refuse_second_server"]

log = logging.getLogger(__name__)

OTHER_SERVER_TIMEOUT_S = 2.0
"""How long one query for another server's liveliness token may take (it returns as soon as
the bus has answered: at once, normally)."""

OTHER_SERVER_WAIT_S = 1.0
"""A server that joins a bus (connect endpoints, a Zenoh file) asks again for this long."""


def refuse_second_server(session: zenoh.Session, keys: Keys, *, joining: bool) -> None:
    """Raise :class:`ConfigError` if a server for ``keys.robot`` is already on the bus.

    Args:
        session: The session the new server will serve on.
        keys: The robot's keys.
        joining: Whether the session joins a bus (connect endpoints or a Zenoh file): the other
            side's tokens may arrive a little after the session opened (seen on a loaded
            machine), so the bus is asked for :data:`OTHER_SERVER_WAIT_S`.
    """
    key = keys.alive("server", "*")
    deadline = time.monotonic() + (OTHER_SERVER_WAIT_S if joining else 0.0)
    while True:
        replies = session.liveliness().get(key, timeout=OTHER_SERVER_TIMEOUT_S)
        others = [str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None]
        if others:
            raise ConfigError(
                "robot",
                keys.robot,
                f"a robot server for this robot is already on this bus: {others[0]}; "
                "stop it, or give this one another --robot id",
            )
        if time.monotonic() >= deadline:
            return
        time.sleep(0.1)


def note_presence(sample: zenoh.Sample, keys: Keys, leases: LeaseManager) -> bool:
    """Tell ``leases`` that a token appeared or vanished; True if that revoked the lease."""
    prefix = f"{keys.base}/alive/"  # the token is <prefix><role>/<id>
    role, _, ident = str(sample.key_expr).removeprefix(prefix).partition("/")
    if not ident:
        return False
    if sample.kind == zenoh.SampleKind.DELETE:
        if leases.client_gone(ident, role):
            log.warning("lease holder %s vanished: lease revoked", ident)
            return True
    else:
        leases.client_alive(ident, role)
    return False
