"""Lease, watchdog and recovery against a server subprocess on loopback."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np

from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from tests.support.processes import server_process, start_server, stop_server, wait_ready

# A client in its own process: takes the lease, says so, then idles until killed.
HOLDER = """
import sys, time
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
with open_session(BusConfig(connect=(sys.argv[1],))) as s, RobotLink(s, client_id="doomed") as link:
    link.wait_for_server(10)
    rep = link.acquire(duration_ms=10000)
    print("granted" if rep.granted else rep.reason, flush=True)
    time.sleep(60)
"""


def test_second_client_cannot_take_the_lease(endpoint: str) -> None:
    with (
        server_process(endpoint, "--lockstep"),
        open_session(BusConfig(connect=(endpoint,))) as s,
        RobotLink(s, client_id="first") as first,
        RobotLink(s, client_id="second") as second,
    ):
        assert first.acquire().granted
        home = first.info().q_home
        st0 = first.step(home)
        refused = second.acquire()
        assert not refused.granted and refused.reason == "held_by_other"
        assert refused.holder == "first" and not second.holds_lease
        for _ in range(5):
            second.send(home + 0.5)
        st = first.step(home)
        assert st.controller == "first"
        np.testing.assert_allclose(st.q_cmd, st0.q_cmd)
        counters = first.health().counters
        assert counters["rejected/no_lease"] == 5
        assert counters["lease_rejected/held_by_other"] >= 1
        # After release the second client may take it.
        first.release()
        assert second.acquire().granted


def test_killed_client_loses_the_lease_at_once(endpoint: str) -> None:
    with (
        server_process(endpoint, "--lockstep"),
        open_session(BusConfig(connect=(endpoint,))) as s,
        RobotLink(s, client_id="heir") as heir,
    ):
        proc = subprocess.Popen(
            [sys.executable, "-c", HOLDER, endpoint], stdout=subprocess.PIPE, text=True
        )
        try:
            assert proc.stdout is not None
            assert proc.stdout.readline().strip() == "granted"
            assert heir.acquire().reason == "held_by_other"
            proc.kill()
            proc.wait()
            t_kill = time.monotonic()
            granted = False
            while time.monotonic() - t_kill < 3.0:
                if heir.acquire(timeout_s=0.2).granted:
                    granted = True
                    break
                time.sleep(0.01)
            waited = time.monotonic() - t_kill
        finally:
            proc.kill()
        assert granted, "the dead client's lease was not released"
        assert waited < 1.0, f"took {waited:.2f} s (the lease would only have expired after 10 s)"


def test_watchdog_holds_the_arm(endpoint: str) -> None:
    with (
        server_process(endpoint, "--watchdog-ms", "100", "--rate-hz", "200"),
        open_session(BusConfig(connect=(endpoint,))) as s,
        RobotLink(s, client_id="op") as link,
    ):
        assert link.acquire(duration_ms=5000).granted
        home = link.info().q_home
        goal = home + np.array([1.5, 0, 0, 0, 0, 0])  # 1.5 s away at 1 rad/s
        for _ in range(10):
            st = link.step(goal)
            time.sleep(0.005)
        assert st.mode == "teleop"
        t_last = time.monotonic()
        held = None
        while time.monotonic() - t_last < 1.0:
            st = link.wait_state(timeout_s=0.5)
            assert st is not None
            if st.mode == "hold":
                held = st
                break
        assert held is not None, "the watchdog did not trip"
        assert time.monotonic() - t_last < 0.4
        time.sleep(0.5)
        later = link.wait_state(timeout_s=0.5)
        assert later is not None and later.mode == "hold" and link.holds_lease
        # Held: the arm stopped far short of the goal and stays where it stopped.
        assert later.q[0] < home[0] + 0.6
        np.testing.assert_allclose(later.q, held.q_cmd, atol=1e-3)
        np.testing.assert_allclose(later.q_cmd, held.q_cmd, atol=1e-9)
        # A new command resumes control.
        st = link.step(later.q)
        assert st.mode == "teleop"
        assert link.health().counters["watchdog_trips"] >= 1


def test_client_resumes_after_server_restart(endpoint: str) -> None:
    proc = start_server(endpoint, "--lockstep")
    try:
        wait_ready(endpoint)
        with (
            open_session(BusConfig(connect=(endpoint,))) as s,
            RobotLink(s, client_id="op") as link,
        ):
            assert link.acquire(duration_ms=400).granted
            home = link.info().q_home
            assert link.step(home).cmd_seq == 1
            assert stop_server(proc, signal.SIGINT) == 130  # Ctrl-C: a clean shutdown, rc 130
            proc = start_server(endpoint, "--lockstep")
            wait_ready(endpoint)
            deadline = time.monotonic() + 5.0
            while not link.holds_lease and time.monotonic() < deadline:
                time.sleep(0.02)
            assert link.holds_lease, "the link did not re-acquire the lease"
            st = link.step(home, timeout_s=2.0)
            assert st.controller == "op" and st.cmd_seq == 2
    finally:
        assert stop_server(proc) == 0
