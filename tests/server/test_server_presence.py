"""Presence over real liveliness tokens: the lease follows the holder's *last* token."""

from __future__ import annotations

import time
from collections.abc import Callable

from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer


def _wait(cond: Callable[[], bool], timeout_s: float = 2.0) -> float:
    """Seconds until ``cond()`` held (raises AssertionError after ``timeout_s``)."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"condition not met within {timeout_s} s")
        time.sleep(0.005)
    return time.monotonic() - t0


def test_holder_with_two_tokens_keeps_the_lease_until_both_vanish(
    bus_pair: tuple[BusConfig, BusConfig],
) -> None:
    server_bus, client_bus = bus_pair
    with RobotServer(ServerConfig(bus=server_bus, lockstep=True)) as server:
        leases = server.leases
        session = open_session(client_bus)
        try:
            link = RobotLink(session, client_id="svc", role="assist")
            intent = session.liveliness().declare_token(server.keys.alive("intent", "svc"))
            assert link.acquire(duration_ms=10_000).granted
            _wait(lambda: leases.presence("svc") == {"client", "intent"})
            home = link.info().q_home
            # One token goes: the lease stays, commands still move the arm.
            intent.undeclare()
            _wait(lambda: leases.presence("svc") == {"client"})
            time.sleep(0.1)
            assert leases.holder == "svc"
            assert link.step(home + 0.01).controller == "svc"
            # Both tokens go at once (the process loses its session): revoked at once, long
            # before the 10 s lease would have expired.
            intent = session.liveliness().declare_token(server.keys.alive("intent", "svc"))
            _wait(lambda: leases.presence("svc") == {"client", "intent"})
            session.close()
            waited = _wait(lambda: leases.holder == "")
            assert waited < 1.0
            assert not leases.presence("svc")
        finally:
            if not session.is_closed():
                session.close()
        link.close()  # its session is gone: nothing left to release
