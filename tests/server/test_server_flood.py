"""A flood of the command key costs the server a size check and at most one HMAC a message.

Another peer floods ``command`` with small forged commands (random tags) and with 1 MiB
payloads while the holder steps the arm: the server decodes only the holder's commands, never
copies a payload larger than a command can be, and every flood message is counted as
refused; the holder's steps all go through.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest

import telesdm.server.safety
from telesdm.protocol import MAX_COMMAND_BYTES, JointCommand, encode
from telesdm.protocol.bus import BusConfig, open_session, zenoh
from telesdm.protocol.robot_link import RobotLink
from telesdm.server.config import ServerConfig
from telesdm.server.health import Counters
from telesdm.server.lease import LeaseManager
from telesdm.server.robot import RobotServer
from telesdm.server.safety import CommandFilter, Verdict
from tests.support.lease import LeaseClient


class Payload:
    """A received payload that records whether it was copied (as a Zenoh ``ZBytes``)."""

    def __init__(self, raw: bytes) -> None:
        self.raw = raw
        self.copied = False

    def __len__(self) -> int:
        return len(self.raw)

    def to_bytes(self) -> bytes:
        self.copied = True
        return self.raw


def test_what_is_not_the_holders_is_refused_before_it_is_decoded(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    decoded: list[int] = []
    real_decode = telesdm.server.safety.decode
    monkeypatch.setattr(
        telesdm.server.safety, "decode", lambda *a: decoded.append(1) or real_decode(*a)
    )
    leases = LeaseManager()
    leases.client_alive("op")
    op, other = LeaseClient(leases, "op"), LeaseClient(leases, "other")
    assert op.acquire().granted
    flt = CommandFilter(
        robot="pa10", leases=leases, q_min=-np.ones(6), q_max=np.ones(6), counters=Counters()
    )
    rng = np.random.default_rng(0)
    for seq in range(1, 1001):
        payload, _ = other.command(seq=seq)
        assert flt.check(payload, rng.bytes(32)).reason == "no_lease"
    big = Payload(b"\x92" + bytes(1 << 20))
    assert op.key is not None
    verdict = flt.screen(big, op.key.tag(big.raw))  # even tagged by the holder
    assert isinstance(verdict, Verdict) and verdict.reason == "too_large"
    assert not big.copied, "a payload too large to be a command was copied"
    huge_tag = Payload(bytes(1 << 20))
    assert flt.check(other.command(seq=2000)[0], huge_tag).reason == "no_lease"
    assert not huge_tag.copied, "an attachment too large to be a tag was copied"
    assert decoded == [], f"{len(decoded)} forged payloads were decoded"
    assert flt.check(*op.command(seq=1)).accepted and decoded == [1]
    assert flt.counters.rejected() == {"no_lease": 1001, "too_large": 1}


def test_the_holder_steps_through_a_flood(
    bus_pair: tuple[BusConfig, BusConfig], monkeypatch: pytest.MonkeyPatch
) -> None:
    decoded: list[int] = []
    real_decode = telesdm.server.safety.decode
    monkeypatch.setattr(
        telesdm.server.safety, "decode", lambda *a: decoded.append(1) or real_decode(*a)
    )
    server_bus, client_bus = bus_pair
    with (
        RobotServer(ServerConfig(bus=server_bus, lockstep=True)) as server,
        open_session(client_bus) as s_holder,
        open_session(client_bus) as s_flood,
        RobotLink(s_holder, client_id="op") as op,
    ):
        assert op.wait_for_server(10.0)
        home = np.asarray(op.info().q_home, dtype=np.float64)
        assert op.acquire(duration_ms=10_000).granted
        small = encode(JointCommand(robot="pa10", seq=1, stamp_ns=0, client="op", q=home))
        big = bytes(MAX_COMMAND_BYTES + 1) * 2048  # 1 MiB
        stop = threading.Event()
        sent: dict[str, int] = {"small": 0, "big": 0}

        def flood() -> None:
            pub: Any = s_flood.declare_publisher(  # BLOCK: every message reaches the server
                server.keys.command, congestion_control=zenoh.CongestionControl.BLOCK
            )
            rng = np.random.default_rng(1)
            while not stop.is_set():
                for _ in range(100):
                    pub.put(small, attachment=rng.bytes(32))
                sent["small"] += 100
                pub.put(big)
                sent["big"] += 1
            pub.undeclare()

        flooder = threading.Thread(target=flood)
        flooder.start()
        try:
            for k in range(50):
                st = op.step(home + 0.001 * k, timeout_s=5.0)
                assert st.controller == "op" and st.cmd_seq >= k + 1
        finally:
            stop.set()
            flooder.join()
        counters = server.counters
        deadline_ok = _wait(
            lambda: (
                counters.get("rejected/no_lease") + counters.get("rejected/too_large")
                >= sent["small"] + sent["big"]
            )
        )
        assert deadline_ok, (sent, counters.rejected())
        assert sent["small"] >= 100, "the flood did not run"
        assert counters.get("accepted") == 50
        assert len(decoded) == 50, f"{len(decoded) - 50} flood payloads were decoded"


def _wait(condition: Any, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True
