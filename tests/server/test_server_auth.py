"""User/password authentication and TLS from plain Zenoh configuration files, on loopback.

The server and the clients get their security from ``--zenoh-config`` files only; a client
without credentials reaches nothing and so cannot command the arm.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from telesdm.protocol.bus import BusConfig
from telesdm.protocol.robot_link import RobotLink
from tests.support import free_port
from tests.support.processes import connect, start_server, stop_server
from tests.support.tls import intrude, make_cert

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")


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


def test_tls_and_password_gate_the_arm(tmp_path: Path) -> None:
    key, cert, ca = make_cert(tmp_path)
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
                intrude(bad, home)
            health = link.health()
            assert health.counters.get("accepted", 0) == 0
            assert not any(k.startswith("rejected/") for k in health.counters), health.counters
            # The authorised client can drive the arm.
            assert link.acquire().granted
            st = link.step(home + np.array([0.05, 0, 0, 0, 0, 0]), timeout_s=2.0)
            assert st.controller == "op-good"
    finally:
        assert stop_server(proc) == 0
