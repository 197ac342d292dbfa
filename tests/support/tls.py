"""Test helpers for TLS and authentication: a throwaway PKI, and an intruder that must fail."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np

from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig, open_session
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
