"""Clocks across machines: message lateness without trusting the sender's clock (DelayFloor),
and a client whose clock is far off commanding a real server."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import telesdm.protocol.robot_link
from telesdm.protocol import JointCommand, encode
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.server.clock import MAX_DROP_NS, SMALL_DROP_NS, DelayFloor
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer

MS = 1_000_000


@settings(max_examples=60, deadline=None)
@given(
    offset_ns=st.integers(-(10**13), 10**13),
    latency_floor_ns=st.integers(0, 50 * MS),
    jitter_ns=st.integers(0, 20 * MS),
    seed=st.integers(0, 2**32 - 1),
)
def test_lateness_ignores_a_constant_offset(
    offset_ns: int, latency_floor_ns: int, jitter_ns: int, seed: int
) -> None:
    """Whatever the offset, on-time messages are late by at most their jitter, and a message
    held up by D is late by at least D."""
    rng = np.random.default_rng(seed)
    floor = DelayFloor()
    t = 10**12
    late = []
    for _ in range(100):
        t += 10 * MS
        sent = t - latency_floor_ns - int(rng.integers(0, jitter_ns + 1))
        late.append(floor.lateness_ns(t, sent + offset_ns))
    assert max(late[1:]) <= jitter_ns + MS // 100  # + the drift allowance over 10 ms
    assert min(late[1:]) >= -jitter_ns - MS // 100
    t += 10 * MS
    held_up = 600 * MS
    assert (
        floor.lateness_ns(t, t - latency_floor_ns - held_up + offset_ns)
        >= held_up - jitter_ns - MS // 100
    )


def test_a_drifting_clock_is_followed() -> None:
    """A sender clock 200 ppm slow (an hour of messages at 10 Hz): it loses 720 ms against the
    receiver, yet its on-time messages stay on time."""
    floor = DelayFloor()
    t = 0
    worst = 0
    for _ in range(36_000):
        t += 100 * MS
        sent = int(t * (1 - 200e-6)) - 2 * MS
        worst = max(worst, floor.lateness_ns(t, sent))
    assert worst < MS


def test_a_stall_does_not_hide_stale_messages() -> None:
    floor = DelayFloor()
    for k in range(10):
        floor.lateness_ns(k * 10 * MS, k * 10 * MS - MS)
    t = 90 * MS + 2_000 * MS  # nothing for 2 s, then a message sent 1.5 s ago
    assert floor.lateness_ns(t, t - 1_500 * MS) > 1_490 * MS


def test_one_wild_stamp_moves_the_floor_a_bounded_step() -> None:
    floor = DelayFloor()
    floor.lateness_ns(0, -MS)
    year_ahead = 365 * 24 * 3600 * 10**9
    assert floor.lateness_ns(10 * MS, 10 * MS + year_ahead) < -year_ahead // 2
    after = floor.lateness_ns(20 * MS, 19 * MS)  # on time again
    assert 0 < after <= MAX_DROP_NS + MS // 100
    # A clock that stepped forward for good is followed a step per message.
    for k in range(3, 200):
        floor.lateness_ns(k * 10 * MS, k * 10 * MS + 5_000 * MS)
    assert abs(floor.lateness_ns(2000 * MS, 2000 * MS + 5_000 * MS)) < MS


def test_the_holders_own_wild_stamps_do_not_lock_it_out() -> None:
    """Even from the holder itself (only its authenticated messages reach the floor), six
    stamps an hour ahead leave its next fifty on-time messages within the 500 ms bound; a
    few scattered ones move the floor by a millisecond each at most."""
    floor = DelayFloor()
    t = 0
    for _ in range(20):
        t += 10 * MS
        floor.lateness_ns(t, t - MS)
    for _ in range(6):
        t += 10 * MS
        floor.lateness_ns(t, t + 3600 * 10**9)
    late = []
    for _ in range(50):
        t += 10 * MS
        late.append(floor.lateness_ns(t, t - MS))
    assert max(late) < 250 * MS, max(late) / MS
    for k in range(100):  # one wild stamp in every other message
        t += 10 * MS
        floor.lateness_ns(t, t + (3600 * 10**9 if k % 2 else -MS))
    t += 10 * MS
    assert floor.lateness_ns(t, t - MS) < 250 * MS + 50 * SMALL_DROP_NS


@pytest.mark.parametrize("offset_s", [10.0, -10.0])
def test_a_client_with_a_skewed_clock_commands_and_its_stale_command_is_refused(
    bus_pair: tuple[BusConfig, BusConfig], monkeypatch: pytest.MonkeyPatch, offset_s: float
) -> None:
    server_bus, client_bus = bus_pair
    offset = int(offset_s * 1e9)
    # The client machine's wall clock is offset_s off (the server's is not).
    monkeypatch.setattr(telesdm.protocol.robot_link, "now_ns", lambda: time.time_ns() + offset)
    with (
        RobotServer(ServerConfig(bus=server_bus, lockstep=True)) as server,
        open_session(client_bus) as session,
        RobotLink(session, client_id="skewed") as link,
    ):
        assert abs(link.stamp_ns() - time.time_ns() - offset) < 50_000_000
        assert link.acquire(duration_ms=2000).granted and link.holds_lease
        home = link.info().q_home
        for k in range(20):
            st = link.step(home + 0.001 * k)
        assert st.controller == "skewed" and st.cmd_seq == 20
        time.sleep(0.6)  # past one renewal: the lease is still held on both sides
        assert link.holds_lease and server.leases.holder == "skewed"
        # A command that spent 800 ms in a queue (sent 800 ms ago by this client's clock).
        stale = JointCommand(
            robot="pa10",
            seq=10**6,
            stamp_ns=link.stamp_ns() - 800_000_000,
            client="skewed",
            q=np.asarray(home + 0.3, np.float32),
        )
        payload = encode(stale)
        assert link.lease_key is not None
        session.put(server.keys.command, payload, attachment=link.lease_key.tag(payload))
        st = link.step(home)
        assert st.cmd_seq == 21
        np.testing.assert_allclose(st.q_cmd, home, atol=1e-6)
        counters = link.health().counters
        assert counters.get("rejected/stale") == 1
        assert counters["accepted"] == 21
