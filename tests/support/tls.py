"""Test helpers for TLS and authentication: a throwaway PKI, an intruder that must fail, and
a sniffer that reads every message and must not get control either."""

from __future__ import annotations

import hmac
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from telesdm.errors import ConfigError
from telesdm.protocol import Keys
from telesdm.protocol.bus import BusConfig, open_session, zenoh
from telesdm.protocol.robot_link import RobotLink


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True)


def make_cert(tmp: Path) -> tuple[Path, Path, Path]:
    """A throwaway CA and a server certificate for localhost / 127.0.0.1 signed by it.

    Returns ``(server_key, server_cert, ca_cert)``. (rustls refuses a self-signed certificate
    that is its own CA as a server certificate, hence the two levels.)
    """
    ca_key, ca, key, csr, cert, ext = (
        tmp / n for n in ("ca.key", "ca.pem", "key.pem", "srv.csr", "cert.pem", "ext.cnf")
    )
    _openssl(
        "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-keyout", str(ca_key),
        "-out", str(ca), "-subj", "/CN=telesdm-test-ca",
        "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign",
    )  # fmt: skip
    _openssl(
        "req", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(csr),
        "-subj", "/CN=localhost",
    )  # fmt: skip
    ext.write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
        "extendedKeyUsage=serverAuth,clientAuth\n"
    )
    _openssl(
        "x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key),
        "-CAcreateserial", "-days", "1", "-out", str(cert), "-extfile", str(ext),
    )  # fmt: skip
    return key, cert, ca


def intrude(bus: BusConfig, target: np.ndarray) -> None:
    """Try to reach and command the arm; the session must get nowhere."""
    try:
        session = open_session(bus)
    except ConfigError:
        return  # a Zenoh client refuses to open without a reachable, accepting peer
    with session, RobotLink(session, client_id="intruder") as intruder:
        assert not intruder.wait_for_server(0.5)
        assert intruder.state() is None
        assert not intruder.acquire(timeout_s=0.3).granted
        for _ in range(20):
            intruder.send(target + 0.3)
        time.sleep(0.2)


class RecordingSession:
    """A Zenoh session that records every query it sends and the replies it gets, as a
    reader of the bus would see them: ``(key, payload, attachment, [(reply, attachment)])``."""

    def __init__(self, session: zenoh.Session) -> None:
        self._session = session
        self.queries: list[tuple[str, bytes, bytes | None, list[tuple[bytes, bytes | None]]]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._session, name)

    def get(self, key: str, **kwargs: Any) -> list[Any]:
        replies = list(self._session.get(key, **kwargs))
        payload, attachment = kwargs.get("payload"), kwargs.get("attachment")
        seen = [
            (r.ok.payload.to_bytes(), _bytes(r.ok.attachment)) for r in replies if r.ok is not None
        ]
        self.queries.append((key, bytes(payload or b""), _bytes(attachment), seen))
        return replies


def _bytes(z: Any) -> bytes | None:
    if z is None:
        return None
    return z if isinstance(z, bytes) else bytes(z.to_bytes())


class Sniffer:
    """A peer with the same Zenoh rights as the lease holder: it reads every command on the bus
    (payload and attachment) and, given what :class:`RecordingSession` saw of the holder's
    lease requests and replies, tries what a reader of all that can do with it.

    It knows no telesdm message class: it edits the msgpack maps it saw, so that it attacks
    every version of the protocol alike (a token in a command it copies; a tag it re-uses, or
    makes with every public value it saw as the key).
    """

    def __init__(self, session: zenoh.Session, robot: str = "pa10") -> None:
        self.session = session
        self.keys = Keys(robot)
        self.commands: list[tuple[dict[str, Any], bytes, bytes | None]] = []
        self.leases: list[tuple[bytes, bytes | None, list[tuple[bytes, bytes | None]]]] = []
        self._cond = threading.Condition()
        self._sub = session.declare_subscriber(self.keys.command, self._on_command)

    def _on_command(self, sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        with self._cond:
            self.commands.append((msgpack.unpackb(raw), raw, _bytes(sample.attachment)))
            self._cond.notify_all()

    def close(self) -> None:
        self._sub.undeclare()

    def wait_commands(self, n: int, timeout_s: float = 10.0) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: len(self.commands) >= n, timeout_s), (
                f"the sniffer saw {len(self.commands)} commands, not {n}"
            )

    def read_leases(self, recorded: RecordingSession) -> None:
        """Everything the holder asked the ``lease`` queryable and what it answered."""
        self.leases = [(p, a, r) for k, p, a, r in recorded.queries if k == self.keys.lease]

    def _guessed_tags(self, payload: bytes) -> list[bytes | None]:
        """Every tag a reader can make or copy: none, each tag it saw, and HMACs keyed with
        every byte string it read in the lease messages (public values, lease id, token)."""
        tags: list[bytes | None] = [None]
        tags += [a for _, _, a in self.commands[-3:] if a is not None]
        secrets_seen: set[bytes] = set()
        for payload_seen, _, replies in self.leases:
            for blob in (payload_seen, *(r for r, _ in replies)):
                for value in msgpack.unpackb(blob).values():
                    if isinstance(value, bytes | str) and value:
                        secrets_seen.add(value if isinstance(value, bytes) else value.encode())
        tags += [hmac.digest(k, payload, "sha256") for k in sorted(secrets_seen)]
        return tags

    def command(self, q: np.ndarray, *, ahead_s: float = 0.0, seq_step: int = 1000) -> int:
        """Send the holder's last command with a higher ``seq``, target ``q`` and a stamp
        ``ahead_s`` ahead, under every tag it can make; returns how many it sent."""
        last, _, _ = self.commands[-1]
        forged = {**last, "s": last["s"] + seq_step, "ns": time.time_ns() + int(ahead_s * 1e9)}
        forged["q"] = np.asarray(q, "<f4").tobytes()
        payload = msgpack.packb(forged, use_bin_type=True)
        tags = self._guessed_tags(payload)
        for tag in tags:
            self._put(payload, tag)
        return len(tags)

    def replay(self) -> int:
        """Send every command it saw again, byte for byte with its attachment."""
        for _, raw, attachment in list(self.commands):
            self._put(raw, attachment)
        return len(self.commands)

    def _put(self, payload: bytes, attachment: bytes | None) -> None:
        # BLOCK: none of its messages is dropped on a loaded machine (each must be counted).
        self.session.put(
            self.keys.command,
            payload,
            attachment=attachment,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    def lease_request(self, action: str, duration_ms: int = 10_000) -> list[dict[str, Any]]:
        """A ``renew`` or ``release`` in the holder's name (its id, a higher ``seq``, and any
        token it saw), under every tag it can make; returns the replies, decoded."""
        last, _, _ = self.commands[-1]
        request = {k: v for k, v in msgpack.unpackb(self.leases[-1][0]).items() if k != "key"}
        request.update(
            t="lease_req", action=action, duration_ms=duration_ms, s=request["s"] + 1000,
            ns=time.time_ns(), client=last["client"],
        )  # fmt: skip
        if "token" in last:
            request["token"] = last["token"]
        payload = msgpack.packb(request, use_bin_type=True)
        out = []
        for tag in self._guessed_tags(payload):
            for reply in self.session.get(self.keys.lease, payload=payload, attachment=tag):
                if reply.ok is not None:
                    out.append(msgpack.unpackb(reply.ok.payload.to_bytes()))
        return out
