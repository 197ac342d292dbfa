"""A lease that ends between a command's check and its application must not move the arm."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from telesdm.protocol import ArmState, LeaseRequest, encode
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer


@pytest.mark.parametrize("how", ["token_vanished", "released"])
def test_no_command_acts_after_the_revocation_returned(
    bus_pair: tuple[BusConfig, BusConfig], how: str
) -> None:
    """Commands stream in while the simulation is busy (the test holds its lock, as a long
    physics step would); the lease is revoked meanwhile. Once the revocation has returned, no
    command may be applied: every later state names no controller and reflects no newer
    command than the last state of the lease."""
    server_bus, client_bus = bus_pair
    states: list[ArmState] = []
    with (
        RobotServer(ServerConfig(bus=server_bus, lockstep=True)) as server,
        open_session(client_bus) as session,
        RobotLink(session, client_id="op") as link,
    ):
        link.on_state(states.append)
        assert link.acquire(duration_ms=10_000).granted  # no renewal during the test
        home = link.info().q_home
        target = home + np.array([1.5, 0, 0, 0, 0, 0])  # 150 lockstep periods away
        link.step(home)
        stop = threading.Event()

        def stream() -> None:
            while not stop.is_set():
                link.send(target)
                time.sleep(0.001)

        sender = threading.Thread(target=stream)
        sender.start()
        try:
            time.sleep(0.05)  # the stream runs: commands are applied
            with server.pacer.lock:  # a long physics step; commands queue up behind it
                time.sleep(0.05)
                if how == "token_vanished":
                    assert server.leases.client_gone("op", "client")
                else:
                    release = LeaseRequest(
                        robot="pa10", seq=10**9, stamp_ns=link.stamp_ns(), client="op",
                        action="release",
                    )  # fmt: skip
                    payload = encode(release)
                    assert link.lease_key is not None
                    d = server.leases.handle(release, payload, link.lease_key.tag(payload))
                    assert d.reason == "released"
                n_before = len(states)
            time.sleep(0.1)  # the queued commands are handled now
        finally:
            stop.set()
            sender.join()
        assert link.wait_state(timeout_s=1.0) is not None
    during = [st for st in states[:n_before] if st.controller == "op"]
    after = [st for st in states if st.controller == ""]
    assert during and after, "the stream was not applied before, or no state came after"
    last_applied = max(st.cmd_seq for st in during)
    assert max(st.cmd_seq for st in after) <= last_applied, "a command acted after revocation"
    assert not any(st.controller == "op" for st in states[n_before:])
    assert server.counters.get("rejected/no_lease") >= 1, "no command was in flight"
    # The arm holds where it was: its goal is no longer the streamed target.
    assert after[-1].q_cmd[0] < target[0] - 0.5
