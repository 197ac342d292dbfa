"""Command validation: every rejection has its reason, accepted targets are clamped, and the
age of a command is judged without trusting the sender's clock."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from telesdm.protocol import JointCommand, encode
from telesdm.server.health import Counters
from telesdm.server.lease import LeaseManager
from telesdm.server.safety import CommandFilter

Q_MIN = -np.ones(6)
Q_MAX = np.ones(6)
NOW = 10_000_000_000
TOKEN = "secret"


class Clock:
    """The server's monotonic clock, set by hand (ns)."""

    def __init__(self) -> None:
        self.ns = NOW

    def __call__(self) -> int:
        return self.ns


def make_filter(clock: Clock, client_offset_ns: int = 0) -> CommandFilter:
    """A filter whose lease ``op`` holds; its acquire was stamped by a clock ``client_offset_ns``
    ahead of the server's and arrived at once."""
    leases = LeaseManager(clock_ns=clock, token_factory=lambda: TOKEN)
    leases.client_alive("op")
    leases.client_alive("other")
    assert leases.handle(
        "op", "acquire", 5000, "teleop", stamp_ns=clock.ns + client_offset_ns
    ).granted
    return CommandFilter(
        robot="pa10", leases=leases, q_min=Q_MIN, q_max=Q_MAX, counters=Counters(), max_age_ms=500
    )


@pytest.fixture
def flt() -> CommandFilter:
    return make_filter(Clock())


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


@pytest.mark.parametrize("offset_s", [10.0, -10.0, 3600.0, 0.0])
def test_a_constant_clock_offset_does_not_matter(offset_s: float) -> None:
    """A client whose clock is far ahead or behind commands normally; a command held up by
    more than the bound is still stale."""
    clock = Clock()
    offset = int(offset_s * 1e9)
    flt = make_filter(clock, offset)
    rng = np.random.default_rng(0)
    seq = 0
    for _ in range(200):  # 2 s of commands at 100 Hz with 0.2-3 ms latency
        clock.ns += 10_000_000
        seq += 1
        sent = clock.ns + offset - int(rng.uniform(0.2e6, 3e6))
        assert flt.check(cmd(seq, stamp_ns=sent)).accepted
    clock.ns += 10_000_000
    delayed = clock.ns + offset - 700_000_000  # sent 700 ms ago, held up in a queue
    assert flt.check(cmd(seq + 1, stamp_ns=delayed)).reason == "stale"
    clock.ns += 10_000_000
    assert flt.check(cmd(seq + 2, stamp_ns=clock.ns + offset)).accepted
    assert flt.counters.rejected() == {"stale": 1}


def test_the_first_command_is_judged_against_the_lease_request() -> None:
    """The acquire's stamp starts the floor: a first command that arrives 700 ms late is
    stale even from a client 10 s ahead."""
    clock = Clock()
    flt = make_filter(clock, client_offset_ns=10_000_000_000)
    clock.ns += 800_000_000
    assert flt.check(cmd(1, stamp_ns=clock.ns + 10_000_000_000 - 700_000_000)).reason == "stale"
    assert flt.check(cmd(2, stamp_ns=clock.ns + 10_000_000_000)).accepted


def test_a_new_lease_forgets_the_old_holders_clock() -> None:
    clock = Clock()
    flt = make_filter(clock, client_offset_ns=-20_000_000_000)  # 20 s behind
    assert flt.check(cmd(1, stamp_ns=clock.ns - 20_000_000_000)).accepted
    flt.leases.handle("op", "release", 0, "teleop", TOKEN)
    # The next holder's clock is right; judged against the old floor it would be 20 s early.
    assert flt.leases.handle("op", "acquire", 1000, "teleop", stamp_ns=clock.ns).granted
    clock.ns += 10_000_000
    assert flt.check(cmd(1, stamp_ns=clock.ns - 600_000_000)).reason == "stale"
    assert flt.check(cmd(2, stamp_ns=clock.ns)).accepted
