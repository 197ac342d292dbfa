"""The shipped router file's access control, for real: ``telesdm router`` with
``docker/zenoh/router-secure.json5`` (TLS, a user and password per machine, the ACL).

The robot serves, the operator drives the arm. An observer (any other user) sees the states
but its commands never reach the server and its own ``lease`` queryable is never asked. The
intent user may put on ``command`` (it completes tasks) -- with the operator's rights, and
reading every command and, here, the operator's lease messages, it still cannot command,
renew or release: that is the lease's key, not the ACL.
"""

from __future__ import annotations

import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from telesdm.protocol import Keys, LeaseReply, LeaseRequest, encode
from telesdm.protocol.bus import BusConfig, zenoh
from telesdm.protocol.robot_link import RobotLink
from tests.support import free_port
from tests.support.processes import (
    ZENOH_FILES,
    connect,
    filled_copy,
    start_cli,
    start_router,
    stop_process,
)
from tests.support.tls import RecordingSession, Sniffer, make_cert

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")

USERS = {"robot": "robot-pw", "operator": "op-pw", "intent": "intent-pw", "observer": "obs-pw"}


def _machine(tmp: Path, ca: Path, user: str) -> Path:
    return filled_copy(
        ZENOH_FILES / "client-secure.json5",
        tmp / f"{user}.json5",
        {
            "/etc/telesdm/tls/ca.pem": str(ca),
            'user: "robot"': f'user: "{user}"',
            'password: "change-me"': f'password: "{USERS[user]}"',
        },
    )


def _rejections(link: RobotLink) -> dict[str, int]:
    return {k: v for k, v in link.health().counters.items() if k.startswith("rejected/")}


def _quiet_for(link: RobotLink, before: dict[str, int], seconds: float = 0.5) -> None:
    """The server counts no command at all for ``seconds`` (none reached it)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        assert _rejections(link) == before, "a command reached the server"
        time.sleep(0.05)


def _refusals_settle(link: RobotLink, before: dict[str, int], n: int) -> int:
    """How many commands the server refused since ``before``, once all ``n`` sent were counted
    or the count has not moved for 2 s (within 30 s: a loaded machine delivers late). In full
    CI runs a few of the n puts have not reached the server within 30 s (never when the test
    runs alone); the test's point -- the intent user's puts do get through the router, and
    none is accepted -- holds on those that arrive."""
    deadline = time.monotonic() + 30.0
    last, since = -1, time.monotonic()
    while time.monotonic() < deadline:
        refused = sum(_rejections(link).values()) - sum(before.values())
        if refused >= n:
            return refused
        if refused != last:
            last, since = refused, time.monotonic()
        elif refused > 0 and time.monotonic() - since > 2.0:
            return refused
        time.sleep(0.05)
    return max(last, 0)


def test_the_shipped_acl_lets_only_the_holders_users_command_and_the_robot_answer(
    tmp_path: Path,
) -> None:
    key, cert, ca = make_cert(tmp_path)
    users = tmp_path / "users.txt"
    users.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    router_cfg = filled_copy(
        ZENOH_FILES / "router-secure.json5",
        tmp_path / "router.json5",
        {
            "/etc/zenoh/tls/router-key.pem": str(key),
            "/etc/zenoh/tls/router-cert.pem": str(cert),
            "/etc/zenoh/users.txt": str(users),
        },
    )
    endpoint = f"tls/127.0.0.1:{free_port()}"

    def bus(user: str) -> BusConfig:
        return BusConfig(
            connect=(endpoint,), mode="client", zenoh_config=_machine(tmp_path, ca, user)
        )

    router = start_router(endpoint, router_cfg)
    flags = ("--mode", "client", "--connect", endpoint, "--lockstep", "--zenoh-config")
    server = start_cli("server", *flags, str(_machine(tmp_path, ca, "robot")))
    keys = Keys("pa10")
    try:
        with connect(bus("operator")) as s_op:
            recorded = RecordingSession(s_op)
            with RobotLink(recorded, client_id="op") as op:  # type: ignore[arg-type]
                assert op.wait_for_server(20.0), "the server never answered through the router"
                home = np.asarray(op.info().q_home, dtype=np.float64)
                assert op.acquire(duration_ms=2000).granted
                st = op.step(home + np.array([0.1, 0, 0, 0, 0, 0]), timeout_s=5.0)
                assert st.controller == "op"

                with connect(bus("observer")) as s_obs, RobotLink(s_obs, client_id="w") as w:
                    assert w.wait_state(timeout_s=5.0) is not None, "an observer sees the arm"
                    asked = threading.Event()

                    def impostor(query: zenoh.Query) -> None:
                        asked.set()
                        reply = LeaseReply(robot="pa10", seq=0, stamp_ns=0, granted=True)
                        query.reply(query.key_expr, encode(reply))

                    fake = s_obs.declare_queryable(keys.lease, impostor)
                    before = _rejections(op)
                    for _ in range(50):
                        s_obs.put(keys.command, b"\x00" * 64, attachment=bytes(32))
                    _quiet_for(op, before)
                    request = LeaseRequest(  # the operator's session asks; refused: held
                        robot="pa10", seq=1, stamp_ns=0, client="w", action="acquire"
                    )
                    time.sleep(0.5)  # the impostor's declaration would have reached the router
                    replies = [r for r in s_op.get(keys.lease, payload=encode(request)) if r.ok]
                    assert len(replies) == 1 and not asked.is_set(), "the impostor answered"
                    assert not w.acquire(timeout_s=1.0).granted  # the server's own answer
                    fake.undeclare()

                with connect(bus("intent")) as s_int:
                    sniffer = Sniffer(s_int)
                    for _ in range(50):  # until its subscription has reached the router
                        op.step(home, timeout_s=5.0)
                        if len(sniffer.commands) >= 3:
                            break
                    sniffer.wait_commands(3)
                    sniffer.read_leases(recorded)
                    accepted = op.health().counters["accepted"]
                    n = sniffer.command(home + 0.5) + sniffer.replay()
                    refused = _refusals_settle(op, before, n)
                    assert refused >= 1, "no put of the intent user reached the server"
                    assert op.health().counters["accepted"] == accepted
                    for action in ("renew", "release"):
                        for reply in sniffer.lease_request(action):
                            assert not reply["granted"] and reply["reason"] != "released"
                    sniffer.close()
                st = op.step(home, timeout_s=5.0)
                assert st.controller == "op" and op.holds_lease
                np.testing.assert_allclose(st.q_cmd, home, atol=1e-6)
    finally:
        rc_server = stop_process(server)
        rc_router = stop_process(router)
    assert rc_server == 0 and rc_router == 0
