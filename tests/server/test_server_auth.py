"""User/password authentication and TLS from plain Zenoh configuration files, on loopback.

The server and the clients get their security from ``--zenoh-config`` files only; a client
without credentials reaches nothing and so cannot command the arm.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from _server_proc import connect, start_server, stop_server
from conftest import free_port

from telesdm.errors import ConfigError
from telesdm.server.bus import BusConfig, open_session
from telesdm.server.link import RobotLink

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True)


def _make_cert(tmp: Path) -> tuple[Path, Path, Path]:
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


def _write(path: Path, cfg: dict[str, object]) -> Path:
    path.write_text(json.dumps(cfg, indent=2))
    return path


def _client_cfg(tmp: Path, name: str, ca: Path, creds: tuple[str, str] | None) -> Path:
    transport: dict[str, object] = {"link": {"tls": {"root_ca_certificate": str(ca)}}}
    if creds is not None:
        transport["auth"] = {"usrpwd": {"user": creds[0], "password": creds[1]}}
    return _write(
        tmp / f"{name}.json5",
        {
            "mode": "peer",
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "listen": {"endpoints": []},
            "transport": transport,
        },
    )


def _intrude(bus: BusConfig, target: np.ndarray) -> None:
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


def test_tls_and_password_gate_the_arm(tmp_path: Path) -> None:
    key, cert, ca = _make_cert(tmp_path)
    (tmp_path / "users.txt").write_text("operator:s3cret\n")
    server_cfg = _write(
        tmp_path / "server.json5",
        {
            "mode": "peer",
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": {
                "auth": {"usrpwd": {"dictionary_file": str(tmp_path / "users.txt")}},
                "link": {"tls": {"listen_private_key": str(key), "listen_certificate": str(cert)}},
            },
        },
    )
    endpoint = f"tls/127.0.0.1:{free_port()}"
    good = BusConfig(
        connect=(endpoint,),
        zenoh_config=_client_cfg(tmp_path, "good", ca, ("operator", "s3cret")),
    )
    wrong = BusConfig(
        connect=(endpoint,), zenoh_config=_client_cfg(tmp_path, "wrong", ca, ("operator", "x"))
    )
    anonymous = BusConfig(connect=(endpoint,), zenoh_config=_client_cfg(tmp_path, "anon", ca, None))
    plain_tcp = BusConfig(connect=(f"tcp/127.0.0.1:{free_port()}",))

    proc = start_server(endpoint, "--lockstep", "--zenoh-config", str(server_cfg))
    try:
        with connect(good) as s_good, RobotLink(s_good, client_id="op-good") as link:
            assert link.wait_for_server(20.0), "authorised TLS client does not see the server"
            home = link.info().q_home
            q0 = link.wait_state(timeout_s=2.0)
            assert q0 is not None
            for bad in (wrong, anonymous, plain_tcp):
                _intrude(bad, home)
            health = link.health()
            assert health.counters.get("accepted", 0) == 0
            assert not any(k.startswith("rejected/") for k in health.counters), health.counters
            # The authorised client can drive the arm.
            assert link.acquire().granted
            st = link.step(home + np.array([0.05, 0, 0, 0, 0, 0]), timeout_s=2.0)
            assert st.controller == "op-good"
    finally:
        assert stop_server(proc) == 0
