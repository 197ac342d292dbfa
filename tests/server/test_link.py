"""RobotLink without a server, and the server's periodic health publication."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from telesdm.server.app import RobotServer, ServerConfig
from telesdm.server.bus import BusConfig, open_session
from telesdm.server.link import LinkError, RobotLink
from telesdm.server.protocol import Health, Keys, decode


def test_link_without_server(endpoint: str) -> None:
    with open_session(BusConfig(listen=(endpoint,))) as session, RobotLink(session) as link:
        t0 = time.monotonic()
        assert not link.wait_for_server(0.3)
        assert time.monotonic() - t0 < 1.0
        with pytest.raises(LinkError) as info:
            link.info(timeout_s=0.2)
        assert info.value.what == "info"
        rep = link.acquire(timeout_s=0.2)
        assert not rep.granted and rep.reason == "no_server" and not link.holds_lease
        assert link.state() is None and link.wait_state(timeout_s=0.05) is None
        with pytest.raises(ValueError, match="6 joint targets"):
            link.send(np.zeros(5))
        with pytest.raises(LinkError):
            link.step(np.zeros(6), timeout_s=0.05)


@pytest.mark.parametrize("bad", ["", "a/b", "op*"])
def test_link_refuses_bad_ids(endpoint: str, bad: str) -> None:
    with open_session(BusConfig(listen=(endpoint,))) as session:
        with pytest.raises(ValueError, match="client_id"):
            RobotLink(session, client_id=bad)


def test_health_is_published_with_figures(bus_pair: tuple[BusConfig, BusConfig]) -> None:
    server_bus, client_bus = bus_pair
    got: list[Health] = []
    seen = threading.Event()

    def on_health(sample: object) -> None:
        msg = decode(sample.payload.to_bytes(), Health)  # type: ignore[attr-defined]
        got.append(msg)
        seen.set()

    cfg = ServerConfig(bus=server_bus, rate_hz=200, health_period_s=0.2)
    with RobotServer(cfg), open_session(client_bus) as session:
        sub = session.declare_subscriber(Keys("pa10").health, on_health)
        try:
            assert seen.wait(5.0)
            time.sleep(0.3)
        finally:
            sub.undeclare()
    msg = got[-1]
    assert msg.source == "server"
    assert msg.counters["states_published"] > 20
    for name in ("publish_jitter_p99_ms", "loop_work_p50_ms", "state_rate_hz", "loop_cpu_percent"):
        assert name in msg.figures, name
    assert 100 < msg.figures["state_rate_hz"] < 260
