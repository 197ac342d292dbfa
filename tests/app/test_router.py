"""The deployment across machines, on loopback: every process a Zenoh client of a router.

``docker/compose.yaml`` runs ``zenohd`` with ``docker/zenoh/router.json5`` and the telesdm
processes as Zenoh clients with ``docker/zenoh/client.json5``. There is no ``zenohd`` here, so
the router is ``telesdm router`` (the router inside ``eclipse-zenoh``: the same Zenoh core) with
the same file. Nothing reaches the server except through the router.
"""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from telesdm.protocol import ArmState
from telesdm.protocol.bus import BusConfig
from telesdm.protocol.robot_link import RobotLink
from tests.support import free_port
from tests.support.processes import connect, filled_copy, start_cli, start_router, stop_process
from tests.support.tls import intrude, make_cert

ZENOH_FILES = Path(__file__).resolve().parents[2] / "docker" / "zenoh"
ROUTER_JSON5 = ZENOH_FILES / "router.json5"
CLIENT_JSON5 = ZENOH_FILES / "client.json5"
needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")


def _start_router(endpoint: str, config: Path = ROUTER_JSON5) -> subprocess.Popen[bytes]:
    """``telesdm router`` on ``endpoint`` (the plain file unless told); returns once it accepts."""
    return start_router(endpoint, config)


def _drive_until(
    link: RobotLink, q: np.ndarray, done: Callable[[ArmState], bool], timeout_s: float
) -> ArmState:
    """Command ``q`` at about 100 Hz until a state that reflects a command satisfies ``done``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = link.wait_state(timeout_s=0.1, cmd_seq=link.send(q)) if link.holds_lease else None
        if st is not None and done(st):
            return st
        time.sleep(0.01)
    raise AssertionError(f"no commanded state reached the goal in {timeout_s} s: {link.state}")


def test_server_and_clients_meet_only_through_the_router(endpoint: str) -> None:
    router = _start_router(endpoint)
    as_client = ("--mode", "client", "--connect", endpoint, "--zenoh-config", str(CLIENT_JSON5))
    server = start_cli("server", *as_client)  # as compose.yaml runs it
    bus = BusConfig(connect=(endpoint,), mode="client", zenoh_config=CLIENT_JSON5)
    try:
        with (
            connect(bus) as s_op,
            connect(bus) as s_watch,
            RobotLink(s_op, client_id="op") as op,
            RobotLink(s_watch, client_id="watcher") as watcher,
        ):
            assert op.wait_for_server(20.0), "the server never answered through the router"
            home = np.asarray(op.info().q_home, dtype=np.float64)
            assert op.acquire(duration_ms=1000).granted
            assert not watcher.acquire().granted  # one controller, through the router too
            goal = home + np.array([0.3, 0, 0, 0, 0, 0])
            st = _drive_until(op, goal, lambda st: st.q[0] > home[0] + 0.2, 10.0)
            assert st.controller == "op" and st.mode == "teleop"
            seen = watcher.wait_state(timeout_s=1.0)
            assert seen is not None and seen.controller == "op"  # an observer, routed

            # The router restarts: the server drops the lease with the holder's vanished
            # liveliness token; both clients and the server reconnect by themselves, and the
            # operator takes its lease again and drives on.
            assert stop_process(router) == 0
            router = _start_router(endpoint)
            st = _drive_until(op, home, lambda st: st.q[0] < goal[0] - 0.2, 20.0)
            assert st.controller == "op"
            assert watcher.wait_state(timeout_s=1.0) is not None
    finally:
        rc_server = stop_process(server)
        rc_router = stop_process(router)
    assert rc_server == 0 and rc_router == 0


def test_two_robots_on_one_router_are_separate_key_spaces(endpoint: str) -> None:
    router = _start_router(endpoint)
    as_client = ("--mode", "client", "--connect", endpoint, "--zenoh-config", str(CLIENT_JSON5))
    servers = [start_cli("server", "--robot", robot, *as_client) for robot in ("left", "right")]
    bus = BusConfig(connect=(endpoint,), mode="client", zenoh_config=CLIENT_JSON5)
    try:
        with (
            connect(bus) as session,
            RobotLink(session, robot="left", client_id="op-left") as left,
            RobotLink(session, robot="right", client_id="op-right") as right,
        ):
            assert left.wait_for_server(20.0) and right.wait_for_server(20.0)
            assert (left.info().robot, right.info().robot) == ("left", "right")
            home = np.asarray(left.info().q_home, dtype=np.float64)
            assert left.acquire().granted
            assert right.acquire().granted  # a lease per robot
            st = _drive_until(left, home + 0.2, lambda st: st.q[0] > home[0] + 0.15, 10.0)
            assert st.robot == "left" and st.controller == "op-left"
            still = right.wait_state(timeout_s=1.0)
            assert still is not None and still.robot == "right"
            np.testing.assert_allclose(still.q, home, atol=1e-3)  # left's commands never reach it
    finally:
        codes = [stop_process(p) for p in (*servers, router)]
    assert codes == [0, 0, 0]


@needs_openssl
def test_the_secure_deployment_files_gate_the_arm_through_a_router(tmp_path: Path) -> None:
    """``router-secure.json5`` and ``client-secure.json5`` as docs/deployment.md tells: TLS on
    the wire, a user/password per machine; a process with a wrong password reaches nothing."""
    key, cert, ca = make_cert(tmp_path)
    users = tmp_path / "users.txt"
    users.write_text("robot:robot-pw\noperator:operator-pw\n")
    router_cfg = filled_copy(
        ZENOH_FILES / "router-secure.json5",
        tmp_path / "router.json5",
        {
            "/etc/zenoh/tls/router-key.pem": str(key),
            "/etc/zenoh/tls/router-cert.pem": str(cert),
            "/etc/zenoh/users.txt": str(users),
        },
    )

    def machine(user: str, password: str) -> Path:
        return filled_copy(
            ZENOH_FILES / "client-secure.json5",
            tmp_path / f"{user}-{password}.json5",
            {
                "/etc/telesdm/tls/ca.pem": str(ca),
                'user: "robot"': f'user: "{user}"',
                'password: "change-me"': f'password: "{password}"',
            },
        )

    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = _start_router(endpoint, router_cfg)
    flags = ("--mode", "client", "--connect", endpoint, "--zenoh-config")
    server = start_cli("server", *flags, str(machine("robot", "robot-pw")))
    try:
        operator = BusConfig(
            connect=(endpoint,), mode="client", zenoh_config=machine("operator", "operator-pw")
        )
        with connect(operator) as session, RobotLink(session, client_id="op") as op:
            assert op.wait_for_server(20.0), "the server never answered through the TLS router"
            home = np.asarray(op.info().q_home, dtype=np.float64)
            impostor = dataclasses.replace(operator, zenoh_config=machine("operator", "guess"))
            intrude(impostor, home)
            assert op.health().counters.get("accepted", 0) == 0
            assert op.acquire().granted
            goal = home + np.array([0.2, 0, 0, 0, 0, 0])
            st = _drive_until(op, goal, lambda st: st.q[0] > home[0] + 0.1, 10.0)
            assert st.controller == "op"
    finally:
        rc_server = stop_process(server)
        rc_router = stop_process(router)
    assert rc_server == 0 and rc_router == 0


def test_router_refuses_a_malformed_endpoint() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "telesdm.cli", "router", "--listen", "127.0.0.1:7447"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert "127.0.0.1:7447" in proc.stderr and "expected an endpoint like" in proc.stderr
