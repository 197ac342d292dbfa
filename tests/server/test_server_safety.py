"""Command validation: every rejection has its reason, accepted targets are clamped, only the
lease's key makes a command count, and the age of a command is judged without trusting the
sender's clock."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import msgpack
import numpy as np
import pytest

from telesdm.protocol import MAX_COMMAND_BYTES
from telesdm.protocol.lease_key import LeaseKey
from telesdm.server.health import Counters
from telesdm.server.lease import LeaseManager
from telesdm.server.safety import CommandFilter, Screened
from tests.support.lease import LeaseClient

Q_MIN = -np.ones(6)
Q_MAX = np.ones(6)
NOW = 10_000_000_000


class Clock:
    """The server's monotonic clock, set by hand (ns)."""

    def __init__(self) -> None:
        self.ns = NOW

    def __call__(self) -> int:
        return self.ns


@dataclass
class Rig:
    flt: CommandFilter
    op: LeaseClient  # the holder

    def check(self, seq: int, q: object = None, **kw: object) -> str:
        """Send the holder's command ``seq`` (``kw`` overrides fields, ``key`` the key);
        returns the rejection reason, ``""`` if accepted."""
        v = self.flt.check(*self.op.command(q, seq=seq, **kw))
        return v.reason


def make_rig(clock: Clock, client_offset_ns: int = 0) -> Rig:
    """A filter whose lease ``op`` holds; its acquire was stamped by a clock ``client_offset_ns``
    ahead of the server's and arrived at once."""
    leases = LeaseManager(clock_ns=clock)
    leases.client_alive("op")
    leases.client_alive("other")
    op = LeaseClient(leases, "op")
    assert op.acquire(5000, stamp_ns=clock.ns + client_offset_ns).granted
    flt = CommandFilter(
        robot="pa10", leases=leases, q_min=Q_MIN, q_max=Q_MAX, counters=Counters(), max_age_ms=500
    )
    return Rig(flt, op)


@pytest.fixture
def rig() -> Rig:
    return make_rig(Clock())


def _tagged(payload: bytes) -> Callable[[Rig], tuple[bytes, bytes | None]]:
    """A raw payload sent by the holder, tagged with the lease's key."""
    return lambda rig: (payload, rig.op.key.tag(payload) if rig.op.key else None)


def _cmd(seq: int, q: object = None, **kw: object) -> Callable[[Rig], tuple[bytes, bytes | None]]:
    return lambda rig: rig.op.command(q, seq=seq, **kw)


def test_accepts_and_clamps(rig: Rig) -> None:
    v = rig.flt.check(*rig.op.command([0.5, 2.0, -3.0, 0, 0, 0], seq=1))
    assert v.accepted and v.clamped
    assert v.command is not None
    np.testing.assert_allclose(v.command.q, [0.5, 1.0, -1.0, 0, 0, 0])
    assert rig.flt.counters.snapshot() == {"accepted": 1, "clamped": 1}


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (_tagged(b"\x00garbage"), "not_msgpack"),
        (_tagged(msgpack.packb({"v": 99, "t": "cmd"})), "bad_version"),
        (_tagged(msgpack.packb([1, 2, 3])), "bad_header"),
        (lambda rig: (b"\x00" * (2 << 20), None), "too_large"),
        (_tagged(b"\x00" * (MAX_COMMAND_BYTES + 1)), "too_large"),
        (_cmd(1, [np.nan, 0, 0, 0, 0, 0]), "not_finite"),
        (_cmd(1, [np.inf, 0, 0, 0, 0, 0]), "not_finite"),
        (_cmd(1, np.zeros(7)), "bad_shape"),
        (_cmd(1, robot="other"), "wrong_robot"),
        (_cmd(1, client="other"), "no_lease"),
        (_cmd(1, stamp_ns=NOW - 600_000_000), "stale"),
        (lambda rig: (rig.op.command(seq=1)[0], None), "no_lease"),  # the holder's, untagged
    ],
)
def test_rejections_have_reasons(
    rig: Rig, make: Callable[[Rig], tuple[bytes, bytes | None]], reason: str
) -> None:
    v = rig.flt.check(*make(rig))
    assert not v.accepted and v.reason == reason
    assert rig.flt.counters.rejected() == {reason: 1}
    assert rig.flt.counters.get("accepted") == 0


def test_without_a_lease_nothing_is_looked_at(rig: Rig) -> None:
    assert rig.op.send("release").reason == "released"
    assert rig.check(1) == "no_lease"
    assert rig.flt.check(b"\x00garbage", None).reason == "no_lease"


def test_sequence_must_increase_per_lease(rig: Rig) -> None:
    assert rig.check(5) == ""
    assert rig.check(5) == "seq_not_increasing"
    assert rig.check(3) == "seq_not_increasing"
    assert rig.check(6) == ""
    # A new lease starts a new sequence.
    rig.op.send("release")
    rig.op.acquire(1000)
    assert rig.check(1) == ""
    assert rig.flt.counters.rejected() == {"seq_not_increasing": 2}


def test_only_the_leases_key_makes_a_command_count(rig: Rig) -> None:
    """The holder's id is public (every state names it), and so is every command it sends:
    without the lease's key, no command counts -- not one re-tagged with what a reader saw."""
    payload, tag = rig.op.command(seq=1)
    assert rig.flt.check(payload, tag).accepted
    forged, _ = rig.op.command([0.5] * 6, seq=2**40)
    for bad in (None, b"", bytes(32), tag, LeaseKey(bytes(32)).tag(forged)):
        assert rig.flt.check(forged, bad).reason == "no_lease"
    assert rig.flt.check(payload, tag).reason == "seq_not_increasing", "a replay is refused"
    assert rig.check(2) == "", "a forged command must not advance the sequence"
    assert rig.flt.counters.rejected() == {"no_lease": 5, "seq_not_increasing": 1}


def test_a_command_screened_under_an_ended_lease_is_not_admitted(rig: Rig) -> None:
    """A command whose tag verified just before the lease ended (it waited for the lock) is
    refused: the epoch it was screened under is over."""
    screened = rig.flt.screen(*rig.op.command(seq=1))
    assert isinstance(screened, Screened)
    rig.op.send("release")
    assert rig.op.acquire().granted  # the same client, a new lease
    with rig.flt.leases.lock:
        assert rig.flt.admit(screened).reason == "no_lease"


@pytest.mark.parametrize("offset_s", [10.0, -10.0, 3600.0, 0.0])
def test_a_constant_clock_offset_does_not_matter(offset_s: float) -> None:
    """A client whose clock is far ahead or behind commands normally; a command held up by
    more than the bound is still stale."""
    clock = Clock()
    offset = int(offset_s * 1e9)
    rig = make_rig(clock, offset)
    rng = np.random.default_rng(0)
    seq = 0
    for _ in range(200):  # 2 s of commands at 100 Hz with 0.2-3 ms latency
        clock.ns += 10_000_000
        seq += 1
        sent = clock.ns + offset - int(rng.uniform(0.2e6, 3e6))
        assert rig.check(seq, stamp_ns=sent) == ""
    clock.ns += 10_000_000
    delayed = clock.ns + offset - 700_000_000  # sent 700 ms ago, held up in a queue
    assert rig.check(seq + 1, stamp_ns=delayed) == "stale"
    clock.ns += 10_000_000
    assert rig.check(seq + 2, stamp_ns=clock.ns + offset) == ""
    assert rig.flt.counters.rejected() == {"stale": 1}


def test_the_first_command_is_judged_against_the_lease_request() -> None:
    """The acquire's stamp starts the floor: a first command that arrives 700 ms late is
    stale even from a client 10 s ahead."""
    clock = Clock()
    rig = make_rig(clock, client_offset_ns=10_000_000_000)
    clock.ns += 800_000_000
    assert rig.check(1, stamp_ns=clock.ns + 10_000_000_000 - 700_000_000) == "stale"
    assert rig.check(2, stamp_ns=clock.ns + 10_000_000_000) == ""


def test_a_new_lease_forgets_the_old_holders_clock() -> None:
    clock = Clock()
    rig = make_rig(clock, client_offset_ns=-20_000_000_000)  # 20 s behind
    assert rig.check(1, stamp_ns=clock.ns - 20_000_000_000) == ""
    rig.op.send("release")
    # The next holder's clock is right; judged against the old floor it would be 20 s early.
    assert rig.op.acquire(1000, stamp_ns=clock.ns).granted
    clock.ns += 10_000_000
    assert rig.check(1, stamp_ns=clock.ns - 600_000_000) == "stale"
    assert rig.check(2, stamp_ns=clock.ns) == ""
