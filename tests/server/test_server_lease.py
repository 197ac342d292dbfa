"""The control lease as pure logic (fake clock): one holder, expiry, release, liveliness, and
the lease's key, the only proof of the holder."""

from __future__ import annotations

import pytest

from telesdm.protocol import LeaseRequest, encode
from telesdm.protocol.lease_key import MODP_2048, PUBLIC_KEY_BYTES, KeyExchange, LeaseKey
from telesdm.server.lease import LeaseManager
from tests.support.lease import LeaseClient


class Clock:
    def __init__(self) -> None:
        self.ns = 1_000_000_000

    def __call__(self) -> int:
        return self.ns

    def advance_ms(self, ms: float) -> None:
        self.ns += int(ms * 1e6)


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def leases(clock: Clock) -> LeaseManager:
    m = LeaseManager(min_ms=100, max_ms=5000, clock_ns=clock)
    for c in ("a", "b"):
        m.client_alive(c)
    return m


def test_one_holder_at_a_time(leases: LeaseManager) -> None:
    a, b = LeaseClient(leases, "a"), LeaseClient(leases, "b")
    assert a.acquire(1000).granted
    refused = b.acquire(1000)
    assert not refused.granted and refused.reason == "held_by_other" and refused.holder == "a"
    assert b.send("renew", 1000).reason == "held_by_other"
    assert b.send("release").reason == "not_holder"
    assert leases.holder == "a"


def test_expiry_and_renewal(leases: LeaseManager, clock: Clock) -> None:
    a = LeaseClient(leases, "a")
    d = a.acquire(1000)
    assert d.expires_ns == clock.ns + 1_000_000_000
    clock.advance_ms(900)
    assert a.send("renew", 1000).granted
    clock.advance_ms(900)
    assert leases.check() == "a"
    clock.advance_ms(200)
    assert leases.check() == ""
    assert a.send("renew", 1000).reason == "not_holder"
    assert LeaseClient(leases, "b").acquire(1000).granted


def test_duration_is_bounded(leases: LeaseManager, clock: Clock) -> None:
    a = LeaseClient(leases, "a")
    d = a.acquire(10**9)
    assert d.expires_ns == clock.ns + 5_000_000_000
    assert a.send("renew", -5).expires_ns == clock.ns + 100_000_000


def test_release_and_epoch(leases: LeaseManager) -> None:
    e0 = leases.epoch
    a = LeaseClient(leases, "a")
    a.acquire(1000, "assist")
    assert leases.role == "assist" and leases.epoch == e0 + 1
    a.send("renew", 1000, "assist")
    assert leases.epoch == e0 + 1, "a renewal is not a new holder"
    assert a.send("release", role="assist").reason == "released"
    assert leases.holder == "" and leases.epoch == e0 + 2


def test_presence_is_kept_per_token(clock: Clock) -> None:
    """A holder with tokens under two roles (the intention service: ``client`` and ``intent``)
    keeps its lease until the last one is gone; then loses it at once."""
    m = LeaseManager(clock_ns=clock)
    m.client_alive("svc", "client")
    m.client_alive("svc", "intent")
    m.client_alive("svc", "intent")  # a repeated appearance is one token
    svc = LeaseClient(m, "svc")
    assert svc.acquire(5000, "assist").granted
    assert m.presence("svc") == {"client", "intent"}
    assert not m.client_gone("svc", "intent")
    assert m.holder == "svc" and m.presence("svc") == {"client"}
    assert not m.client_gone("svc", "viewer"), "a token it never had changes nothing"
    assert m.holder == "svc"
    assert m.client_gone("svc", "client")
    assert m.holder == "" and not m.presence("svc")
    assert svc.acquire(1000, "assist").reason == "not_alive"


def test_vanished_holder_loses_lease_at_once(leases: LeaseManager) -> None:
    a = LeaseClient(leases, "a")
    a.acquire(5000)
    assert not leases.client_gone("b")
    assert leases.holder == "a"
    assert leases.client_gone("a")
    assert leases.holder == ""
    assert a.acquire(1000).reason == "not_alive"


@pytest.mark.parametrize(
    ("client", "action", "role", "reason"),
    [
        ("", "acquire", "teleop", "bad_client"),
        ("a", "steal", "teleop", "bad_action"),
        ("a", "acquire", "root", "bad_role"),
        ("ghost", "acquire", "teleop", "not_alive"),
    ],
)
def test_bad_requests_are_refused(
    leases: LeaseManager, client: str, action: str, role: str, reason: str
) -> None:
    req = LeaseRequest(
        robot="pa10", seq=1, stamp_ns=0, client=client, action=action, role=role,
        key=KeyExchange().public,
    )  # fmt: skip
    d = leases.handle(req)
    assert not d.granted and d.reason == reason
    assert leases.holder == ""


@pytest.mark.parametrize(
    "public",
    [b"", bytes(PUBLIC_KEY_BYTES), (1).to_bytes(PUBLIC_KEY_BYTES, "big"),
     (MODP_2048 - 1).to_bytes(PUBLIC_KEY_BYTES, "big"), b"\x02" * 10],
    ids=["none", "zero", "one", "p-1", "short"],
)  # fmt: skip
def test_an_acquire_without_a_proper_public_value_is_refused(
    leases: LeaseManager, public: bytes
) -> None:
    """0, 1 and p - 1 would make the lease's key guessable by anyone."""
    req = LeaseRequest(robot="pa10", seq=1, stamp_ns=0, client="a", action="acquire", key=public)
    d = leases.handle(req)
    assert not d.granted and d.reason == "bad_key" and leases.holder == ""


def test_the_leases_key_proves_the_holder(leases: LeaseManager) -> None:
    """Anyone can name the holder (its id is in every state); only the lease's key renews,
    releases or re-acquires, and each new lease has a new id and a new key."""
    a = LeaseClient(leases, "a")
    d = a.acquire(1000)
    assert d.granted and len(d.lease) >= 16 and d.key is not None
    forged = LeaseKey(bytes(32))
    for action in ("renew", "release"):
        refused = a.send(action, 1000, key=forged)
        assert not refused.granted and refused.reason == "not_holder" and refused.key is None
    refused = LeaseClient(leases, "a").acquire(1000)  # a new key pair under the holder's id
    assert not refused.granted and refused.reason == "held_by_other" and not refused.server_key
    assert leases.holder == "a" and leases.is_holder("a", leases.epoch)
    assert not leases.is_holder("b", leases.epoch)
    first = a.key
    assert a.send("release").reason == "released"
    d2 = a.acquire(1000)
    assert d2.granted and d2.lease != d.lease
    assert a.key is not None and first is not None
    assert a.key.tag(b"x") != first.tag(b"x")


def test_a_replayed_or_retagged_request_is_refused(leases: LeaseManager) -> None:
    """A reader sees every renewal and release with its tag: sending one again, or its tag on
    another request, does nothing."""
    a = LeaseClient(leases, "a")
    a.acquire(1000)
    req = a.request("renew", 5000, "teleop", None)  # the bytes a reader saw
    payload = encode(req)
    assert a.key is not None
    tag = a.key.tag(payload)
    assert leases.handle(req, payload, tag).granted
    assert leases.handle(req, payload, tag).reason == "seq_not_increasing"
    release = a.request("release", 0, "teleop", None)
    assert leases.handle(release, encode(release), tag).reason == "not_holder"
    assert leases.holder == "a"


def test_a_lost_grant_is_given_again_and_only_to_the_key_pair_that_asked(
    leases: LeaseManager,
) -> None:
    """The repeat of a granted acquire (its reply was lost, or a reader sent a copy) gets the
    same grant, which only the asker's secret turns into the lease's key."""
    exchange = KeyExchange()
    req = LeaseRequest(robot="pa10", seq=1, stamp_ns=0, client="a", action="acquire",
                       duration_ms=1000, key=exchange.public)  # fmt: skip
    first = leases.handle(req)
    again = leases.handle(LeaseRequest(**{**req.__dict__, "seq": 2}))
    assert first.granted and again.granted
    assert (again.lease, again.server_key, leases.epoch) == (first.lease, first.server_key, 1)
    assert again.expires_ns == first.expires_ns, "a repeat does not renew"
    key = exchange.derive(
        again.server_key, client_public=exchange.public, robot="pa10", client="a", lease=again.lease
    )
    assert first.key is not None and key.tag(b"x") == first.key.tag(b"x")
