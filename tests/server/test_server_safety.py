"""Command validation: every rejection has its reason, accepted targets are clamped."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from telesdm.server.health import Counters
from telesdm.server.lease import LeaseManager
from telesdm.server.protocol import JointCommand, encode
from telesdm.server.safety import CommandFilter

Q_MIN = -np.ones(6)
Q_MAX = np.ones(6)
NOW = 10_000_000_000
TOKEN = "secret"


@pytest.fixture
def flt() -> CommandFilter:
    leases = LeaseManager(clock_ns=lambda: NOW, token_factory=lambda: TOKEN)
    leases.client_alive("op")
    leases.client_alive("other")
    assert leases.handle("op", "acquire", 1000, "teleop").granted
    return CommandFilter(
        robot="pa10",
        leases=leases,
        q_min=Q_MIN,
        q_max=Q_MAX,
        counters=Counters(),
        max_age_ms=500,
        max_future_ms=100,
        clock_ns=lambda: NOW,
    )


def cmd(seq: int, q: object = None, **kw: object) -> bytes:
    fields: dict[str, object] = {
        "robot": "pa10",
        "seq": seq,
        "stamp_ns": NOW,
        "client": "op",
        "token": TOKEN,
    }
    fields.update(kw)
    arr = np.zeros(6, np.float32) if q is None else np.asarray(q, np.float32)
    return encode(JointCommand(q=arr, **fields))  # type: ignore[arg-type]


def test_accepts_and_clamps(flt: CommandFilter) -> None:
    v = flt.check(cmd(1, [0.5, 2.0, -3.0, 0, 0, 0]))
    assert v.accepted and v.clamped
    assert v.command is not None
    np.testing.assert_allclose(v.command.q, [0.5, 1.0, -1.0, 0, 0, 0])
    assert flt.counters.snapshot() == {"accepted": 1, "clamped": 1}


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\x00garbage", "not_msgpack"),
        (msgpack.packb({"v": 99, "t": "cmd"}), "bad_version"),
        (msgpack.packb([1, 2, 3]), "bad_header"),
        (b"\x00" * (2 << 20), "too_large"),
        (cmd(1, [np.nan, 0, 0, 0, 0, 0]), "not_finite"),
        (cmd(1, [np.inf, 0, 0, 0, 0, 0]), "not_finite"),
        (cmd(1, np.zeros(7)), "bad_shape"),
        (cmd(1, robot="other"), "wrong_robot"),
        (cmd(1, client="other"), "no_lease"),
        (cmd(1, stamp_ns=NOW - 600_000_000), "stale"),
        (cmd(1, stamp_ns=NOW + 200_000_000), "future"),
    ],
)
def test_rejections_have_reasons(flt: CommandFilter, payload: bytes, reason: str) -> None:
    v = flt.check(payload)
    assert not v.accepted and v.reason == reason
    assert flt.counters.rejected() == {reason: 1}
    assert flt.counters.get("accepted") == 0


def test_sequence_must_increase_per_lease(flt: CommandFilter) -> None:
    assert flt.check(cmd(5)).accepted
    assert flt.check(cmd(5)).reason == "seq_not_increasing"
    assert flt.check(cmd(3)).reason == "seq_not_increasing"
    assert flt.check(cmd(6)).accepted
    # A new lease starts a new sequence.
    flt.leases.handle("op", "release", 0, "teleop", TOKEN)
    flt.leases.handle("op", "acquire", 1000, "teleop")
    assert flt.check(cmd(1)).accepted
    assert flt.counters.rejected() == {"seq_not_increasing": 2}


def test_the_holders_id_without_its_token_is_refused(flt: CommandFilter) -> None:
    """The holder's id is public (every state names it); only its token proves the lease."""
    assert flt.check(cmd(1)).accepted
    for token in ("", "guess"):
        assert flt.check(cmd(2**40, token=token)).reason == "no_lease"
    assert flt.check(cmd(2)).accepted, "a spoofed command must not advance the sequence"
