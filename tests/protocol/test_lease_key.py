"""The lease's key: both sides derive the same key, exactly as docs/protocol.md spells it out
(checked against a second implementation written from that text), and no one else does."""

from __future__ import annotations

import hashlib
import hmac

import pytest

from telesdm.protocol.lease_key import (
    MODP_2048,
    PUBLIC_KEY_BYTES,
    TAG_BYTES,
    KeyExchange,
    LeaseKey,
)

NAMES = {"robot": "pa10", "client": "op-1", "lease": "00112233aabbccdd"}


def _spec_key(z: int, a_pub: bytes, b_pub: bytes) -> bytes:
    """HKDF-SHA256 as the protocol page describes it (RFC 5869, one block, zero salt)."""
    parts = [b"telesdm lease key v2", b"pa10", b"op-1", b"00112233aabbccdd", a_pub, b_pub]
    info = b"".join(len(p).to_bytes(2, "big") + p for p in parts)
    prk = hmac.new(bytes(32), z.to_bytes(256, "big"), hashlib.sha256).digest()
    return hmac.new(prk, info + b"\x01", hashlib.sha256).digest()


def test_both_sides_derive_the_key_the_page_describes() -> None:
    client, server = KeyExchange(), KeyExchange()
    k_client = client.derive(server.public, client_public=client.public, **NAMES)
    k_server = server.derive(client.public, client_public=client.public, **NAMES)
    payload = b"a command"
    assert k_client.tag(payload) == k_server.tag(payload)
    assert len(k_client.tag(payload)) == TAG_BYTES and len(client.public) == PUBLIC_KEY_BYTES
    # A second implementation, from the page: Z = B^a mod p, then HKDF.
    z = pow(int.from_bytes(server.public, "big"), client._secret, MODP_2048)  # its secret
    expected = LeaseKey(_spec_key(z, client.public, server.public))
    assert expected.tag(payload) == k_client.tag(payload)


def test_what_a_reader_has_is_not_the_key() -> None:
    """Whoever saw both public values and the names, but holds neither secret, gets another
    key from any third key pair; the names are bound too."""
    client, server, reader = KeyExchange(), KeyExchange(), KeyExchange()
    key = client.derive(server.public, client_public=client.public, **NAMES)
    guess = reader.derive(server.public, client_public=client.public, **NAMES)
    assert guess.tag(b"x") != key.tag(b"x")
    other_lease = client.derive(
        server.public, client_public=client.public, **{**NAMES, "lease": "ffff"}
    )
    assert other_lease.tag(b"x") != key.tag(b"x")
    assert not key.verify(b"x", None) and not key.verify(b"x", b"short")
    assert key.verify(b"x", key.tag(b"x")) and not key.verify(b"y", key.tag(b"x"))
    assert "secret" in repr(key) and key.tag(b"x").hex() not in repr(key)


@pytest.mark.parametrize("value", [0, 1, MODP_2048 - 1, MODP_2048, MODP_2048 + 1])
def test_a_public_value_that_would_make_the_key_guessable_is_refused(value: int) -> None:
    raw = value.to_bytes(PUBLIC_KEY_BYTES, "big")
    with pytest.raises(ValueError):
        KeyExchange().derive(raw, client_public=raw, **NAMES)
    with pytest.raises(ValueError):
        KeyExchange().derive(b"\x02" * 100, client_public=b"", **NAMES)
