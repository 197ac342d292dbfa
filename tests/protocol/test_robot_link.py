"""RobotLink without a server, and the server's periodic health publication."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from telesdm.protocol import Health, Keys, decode
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import LinkError, RobotLink
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer
from tests.support.processes import connect, server_process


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


@contextlib.contextmanager
def _frozen(proc: subprocess.Popen[bytes]) -> Iterator[None]:
    """The server process stopped (SIGSTOP) for the block, then resumed: a stalled machine."""
    os.kill(proc.pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(proc.pid, signal.SIGCONT)


@contextlib.contextmanager
def _operator(endpoint: str, lease_ms: int) -> Iterator[tuple[subprocess.Popen[bytes], RobotLink]]:
    """A lockstep server subprocess and a link holding its lease."""
    with (
        server_process(endpoint, "--lockstep") as proc,
        connect(BusConfig(connect=(endpoint,))) as session,
        RobotLink(session, client_id="op") as link,
    ):
        assert link.acquire(duration_ms=lease_ms).granted
        yield proc, link


def test_a_renewal_without_reply_keeps_the_lease(endpoint: str) -> None:
    """A renewal that gets no answer is not a refusal: the link keeps its lease and key."""
    with _operator(endpoint, lease_ms=4000) as (proc, link):
        home, token = link.info().q_home, link.token
        with _frozen(proc):
            time.sleep(1.6)  # at least one renewal (every 1 s) goes unanswered
        assert link.holds_lease and link.token == token
        assert link.step(home, timeout_s=5.0).controller == "op"
        counters = link.health().counters
        assert not any(k.startswith(("lease_rejected/", "rejected/")) for k in counters), counters


def test_a_step_is_sent_again_when_the_lease_is_taken_anew(endpoint: str) -> None:
    """The lease runs out while the server stalls: the step's command is refused, the link takes
    a new lease, and the step re-sends the command with it instead of failing."""
    with _operator(endpoint, lease_ms=400) as (proc, link):
        home, first = link.info().q_home, link.token
        result: list[object] = []
        stepper = threading.Thread(target=lambda: result.append(link.step(home, 10.0)))
        with _frozen(proc):
            stepper.start()
            time.sleep(1.0)
        stepper.join(15.0)
        assert result, "the step did not return"
        assert link.token != first  # it took a new lease ...
        counters = link.health().counters
        assert counters.get("rejected/no_lease", 0) + counters.get("rejected/bad_token", 0) >= 1
        assert counters.get("accepted") == 1  # ... and its one step was applied once
