"""A peer that reads every message on the bus gets no control of the arm.

The sniffer has the holder's Zenoh rights: it sees every command with its attachment and
(here, through a recording of the holder's session) the holder's lease requests and replies.
It re-sends the holder's commands with a higher ``seq`` and its own target, replays them, asks
to renew and to release in the holder's name, and stamps commands an hour ahead -- under every
tag it can copy or make from what it read. None of it counts, and the holder's later commands
are never ``stale`` for it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer
from tests.support.tls import RecordingSession, Sniffer


@dataclass
class Bus:
    server: RobotServer
    holder: RobotLink
    sniffer: Sniffer
    home: np.ndarray

    def outcomes(self) -> dict[str, int]:
        return {
            k: v
            for k, v in self.server.counters.snapshot().items()
            if "rejected/" in k or k == "accepted"
        }

    def wait_counted(self, n: int, timeout_s: float = 10.0) -> dict[str, int]:
        """Wait until ``n`` commands in all have been accepted or rejected."""
        deadline = time.monotonic() + timeout_s
        while sum(self.outcomes().values()) < n and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.outcomes()


@pytest.fixture(params=[True, False], ids=["lockstep", "real-time"])
def bus(bus_pair: tuple[BusConfig, BusConfig], request: pytest.FixtureRequest) -> Iterator[Bus]:
    server_bus, client_bus = bus_pair
    cfg = ServerConfig(bus=server_bus, lockstep=request.param, lease_max_ms=20_000)
    with (
        RobotServer(cfg) as server,
        open_session(client_bus) as s_holder,
        open_session(client_bus) as s_sniffer,
    ):
        recorded = RecordingSession(s_holder)
        sniffer = Sniffer(s_sniffer)
        with RobotLink(recorded, client_id="op") as holder:  # type: ignore[arg-type]
            assert holder.wait_for_server(10.0)
            home = np.asarray(holder.info().q_home, dtype=np.float64)
            assert holder.acquire(duration_ms=4000).granted  # renewed every second
            for _ in range(3):
                holder.send(home)
                time.sleep(0.02)
            sniffer.wait_commands(3)
            deadline = time.monotonic() + 10.0
            while len(recorded.queries) < 3 and time.monotonic() < deadline:
                time.sleep(0.05)  # the info query, the acquire, a renewal
            sniffer.read_leases(recorded)
            assert len(sniffer.leases) >= 2, "the sniffer saw the acquire and a renewal"
            yield Bus(server, holder, sniffer, home)
        sniffer.close()


def test_a_reader_of_every_message_cannot_command_renew_or_release(bus: Bus) -> None:
    before = bus.wait_counted(3)
    assert before == {"accepted": 3}, before
    target = bus.home + np.array([0.8, 0, 0, 0, 0, 0])
    n = bus.sniffer.command(target) + bus.sniffer.replay()
    after = bus.wait_counted(3 + n)
    assert after.get("accepted") == 3, f"the sniffer's commands counted: {after}"
    assert bus.server.joint_positions()[0] < bus.home[0] + 1e-6, "the arm took its target"

    for reply in bus.sniffer.lease_request("renew", duration_ms=20_000):
        assert not reply["granted"], f"the sniffer renewed the lease: {reply}"
    for reply in bus.sniffer.lease_request("release"):
        assert not reply["granted"] and reply["reason"] != "released", reply
    assert bus.server.leases.holder == "op" and bus.holder.holds_lease

    # The holder commands on, unhindered.
    seq = bus.holder.send(bus.home + 0.05)
    st = bus.holder.wait_state(cmd_seq=seq, timeout_s=5.0)
    assert st is not None and st.controller == "op"
    np.testing.assert_allclose(st.q_cmd, bus.home + 0.05, atol=1e-6)


def test_forged_stamps_do_not_make_the_holders_commands_stale(bus: Bus) -> None:
    """Six commands stamped an hour ahead (the hostile-client test's attack), then fifty of
    the holder's: none of them is stale."""
    bus.wait_counted(3)
    n = sum(bus.sniffer.command(bus.home, ahead_s=3600.0, seq_step=1 + k) for k in range(6))
    bus.wait_counted(3 + n)
    for _ in range(50):
        bus.holder.send(bus.home)
        time.sleep(0.01)
    after = bus.wait_counted(3 + n + 50)
    assert after.get("rejected/stale", 0) == 0, after
    assert after.get("accepted") == 3 + 50, after
