"""The control lease as pure logic (fake clock): one holder, expiry, release, liveliness."""

from __future__ import annotations

import pytest

from telesdm.server.lease import LeaseManager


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
    assert leases.handle("a", "acquire", 1000, "teleop").granted
    refused = leases.handle("b", "acquire", 1000, "teleop")
    assert not refused.granted and refused.reason == "held_by_other" and refused.holder == "a"
    assert leases.handle("b", "renew", 1000, "teleop").reason == "held_by_other"
    assert leases.handle("b", "release", 0, "teleop").reason == "not_holder"
    assert leases.holder == "a"


def test_expiry_and_renewal(leases: LeaseManager, clock: Clock) -> None:
    d = leases.handle("a", "acquire", 1000, "teleop")
    assert d.expires_ns == clock.ns + 1_000_000_000
    clock.advance_ms(900)
    assert leases.handle("a", "renew", 1000, "teleop", d.token).granted
    clock.advance_ms(900)
    assert leases.check() == "a"
    clock.advance_ms(200)
    assert leases.check() == ""
    assert leases.handle("a", "renew", 1000, "teleop", d.token).reason == "not_holder"
    assert leases.handle("b", "acquire", 1000, "teleop").granted


def test_duration_is_bounded(leases: LeaseManager, clock: Clock) -> None:
    d = leases.handle("a", "acquire", 10**9, "teleop")
    assert d.expires_ns == clock.ns + 5_000_000_000
    assert leases.handle("a", "renew", -5, "teleop", d.token).expires_ns == clock.ns + 100_000_000


def test_release_and_epoch(leases: LeaseManager) -> None:
    e0 = leases.epoch
    d = leases.handle("a", "acquire", 1000, "assist")
    assert leases.role == "assist" and leases.epoch == e0 + 1
    leases.handle("a", "renew", 1000, "assist", d.token)
    assert leases.epoch == e0 + 1, "a renewal is not a new holder"
    assert leases.handle("a", "release", 0, "assist", d.token).reason == "released"
    assert leases.holder == "" and leases.epoch == e0 + 2


def test_presence_is_kept_per_token(clock: Clock) -> None:
    """A holder with tokens under two roles (the intention service: ``client`` and ``intent``)
    keeps its lease until the last one is gone; then loses it at once."""
    m = LeaseManager(clock_ns=clock)
    m.client_alive("svc", "client")
    m.client_alive("svc", "intent")
    m.client_alive("svc", "intent")  # a repeated appearance is one token
    assert m.handle("svc", "acquire", 5000, "assist").granted
    assert m.presence("svc") == {"client", "intent"}
    assert not m.client_gone("svc", "intent")
    assert m.holder == "svc" and m.presence("svc") == {"client"}
    assert not m.client_gone("svc", "viewer"), "a token it never had changes nothing"
    assert m.holder == "svc"
    assert m.client_gone("svc", "client")
    assert m.holder == "" and not m.presence("svc")
    assert m.handle("svc", "acquire", 1000, "assist").reason == "not_alive"


def test_vanished_holder_loses_lease_at_once(leases: LeaseManager) -> None:
    leases.handle("a", "acquire", 5000, "teleop")
    assert not leases.client_gone("b")
    assert leases.holder == "a"
    assert leases.client_gone("a")
    assert leases.holder == ""
    assert leases.handle("a", "acquire", 1000, "teleop").reason == "not_alive"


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
    d = leases.handle(client, action, 1000, role)
    assert not d.granted and d.reason == reason
    assert leases.holder == ""


def test_the_lease_token_proves_the_holder(leases: LeaseManager) -> None:
    """Anyone can name the holder (its id is in every state); only the token renews,
    releases or re-acquires, and each new lease has a new token."""
    d = leases.handle("a", "acquire", 1000, "teleop")
    assert d.granted and len(d.token) >= 16
    for action in ("renew", "release", "acquire"):
        refused = leases.handle("a", action, 1000, "teleop", "forged")
        assert not refused.granted and refused.reason == "bad_token" and not refused.token
    assert leases.holder == "a" and leases.is_holder("a", d.token)
    assert not leases.is_holder("a", "") and not leases.is_holder("b", d.token)
    assert leases.handle("a", "release", 0, "teleop", d.token).reason == "released"
    d2 = leases.handle("a", "acquire", 1000, "teleop")
    assert d2.granted and d2.token != d.token
