"""The key of one control lease: agreed by Diffie-Hellman, never sent; it tags the holder's messages.

The acquiring client and the server each make an ephemeral key pair (RFC 3526 group 14, the
2048-bit MODP group) and exchange the public values in the lease request and its reply; both
derive the same 256-bit :class:`LeaseKey` (HKDF-SHA256 over the shared secret and the lease's
names), which a reader of both messages cannot. Every command, renewal and release then
travels with an HMAC-SHA256 tag of its payload (a Zenoh attachment). Stdlib only.
"""

from __future__ import annotations

import hmac
import secrets

__all__ = ["MODP_2048", "PUBLIC_KEY_BYTES", "TAG_BYTES", "KeyExchange", "LeaseKey"]

MODP_2048 = int(
    "FFFFFFFFFFFFFFFFC90FDAA22168C234C4C6628B80DC1CD129024E088A67CC74020BBEA63B139B22514A0879"
    "8E3404DDEF9519B3CD3A431B302B0A6DF25F14374FE1356D6D51C245E485B576625E7EC6F44C42E9A637ED6B"
    "0BFF5CB6F406B7EDEE386BFB5A899FA5AE9F24117C4B1FE649286651ECE45B3DC2007CB8A163BF0598DA4836"
    "1C55D39A69163FA8FD24CF5F83655D23DCA3AD961C62F356208552BB9ED529077096966D670C354E4ABC9804"
    "F1746C08CA18217C32905E462E36CE3BE39E772C180E86039B2783A2EC07A28FB5C55DF06F4C52C9DE2BCBF6"
    "955817183995497CEA956AE515D2261898FA051015728E5A8AACAA68FFFFFFFFFFFFFFFF",
    16,
)
"""The prime of RFC 3526 group 14 (generator 2): a safe prime, so the only small subgroups
are {1} and {1, p - 1}, which :meth:`KeyExchange.derive` refuses."""

GENERATOR = 2
PUBLIC_KEY_BYTES = 256
"""Length of a public value on the wire (big-endian, zero-padded)."""

TAG_BYTES = 32
"""Length of an HMAC-SHA256 tag."""

SECRET_BITS = 256
"""Length of an ephemeral exponent: twice the group's 112-bit strength (NIST SP 800-56A)."""

_LABEL = b"telesdm lease key v2"


class KeyExchange:
    """One side's ephemeral Diffie-Hellman key pair for one lease.

    Two 2048-bit modular exponentiations per side and lease (about 2 ms each on a desktop
    core); the secret exponent never leaves the object.

    Example:
        >>> client, server = KeyExchange(), KeyExchange()
        >>> names = dict(robot="pa10", client="op-1", lease="1a2b")
        >>> k1 = client.derive(server.public, client_public=client.public, **names)
        >>> k2 = server.derive(client.public, client_public=client.public, **names)
        >>> k1.verify(b"payload", k2.tag(b"payload"))
        True
    """

    def __init__(self) -> None:
        self._secret = secrets.randbits(SECRET_BITS) | (1 << (SECRET_BITS - 1))
        self.public = pow(GENERATOR, self._secret, MODP_2048).to_bytes(PUBLIC_KEY_BYTES, "big")
        """This side's public value, :data:`PUBLIC_KEY_BYTES` bytes."""

    def derive(
        self, peer_public: bytes, *, client_public: bytes, robot: str, client: str, lease: str
    ) -> LeaseKey:
        """The lease's key from the other side's public value.

        Args:
            peer_public: The other side's public value.
            client_public: The acquiring client's public value (this side's, or the peer's):
                both sides bind the same names in the same order.
            robot, client, lease: The robot id, the holder's id and the lease id.

        Raises:
            ValueError: If ``peer_public`` is not a public value of the group (wrong length,
                or 0, 1, p - 1 and the like, which would make the key guessable).
        """
        if len(peer_public) != PUBLIC_KEY_BYTES:
            raise ValueError(f"public key of {len(peer_public)} bytes, expected {PUBLIC_KEY_BYTES}")
        y = int.from_bytes(peer_public, "big")
        if not 1 < y < MODP_2048 - 1:
            raise ValueError("public key outside the group (0, 1 or p - 1)")
        shared = pow(y, self._secret, MODP_2048).to_bytes(PUBLIC_KEY_BYTES, "big")
        server_public = self.public if peer_public == client_public else peer_public
        info = b"".join(
            len(part).to_bytes(2, "big") + part
            for part in (
                _LABEL,
                robot.encode(),
                client.encode(),
                lease.encode(),
                client_public,
                server_public,
            )
        )
        prk = hmac.digest(bytes(32), shared, "sha256")  # HKDF-Extract, zero salt (RFC 5869)
        return LeaseKey(hmac.digest(prk, info + b"\x01", "sha256"))  # HKDF-Expand, one block

    def __repr__(self) -> str:
        return f"KeyExchange(public={self.public[:4].hex()}…)"


class LeaseKey:
    """The secret of one lease: tags and verifies payloads (HMAC-SHA256).

    Args:
        key: 32 secret bytes (from :meth:`KeyExchange.derive`).
    """

    __slots__ = ("_key",)

    def __init__(self, key: bytes) -> None:
        if len(key) != 32:
            raise ValueError(f"a lease key has 32 bytes, got {len(key)}")
        self._key = key

    def tag(self, payload: bytes) -> bytes:
        """The :data:`TAG_BYTES`-byte tag of ``payload``."""
        return hmac.digest(self._key, payload, "sha256")

    def verify(self, payload: bytes, tag: bytes | None) -> bool:
        """Whether ``tag`` is this key's tag of ``payload`` (constant time)."""
        if tag is None or len(tag) != TAG_BYTES:
            return False
        return hmac.compare_digest(hmac.digest(self._key, payload, "sha256"), tag)

    def __repr__(self) -> str:
        return "LeaseKey(<secret>)"
