"""Helpers of ``bench_loop.py`` and its parts: endpoints, child processes, observers, the
commanding client's round trips, percentiles."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig, open_session, zenoh
from telesdm.protocol.robot_link import RobotLink

OBSERVERS = textwrap.dedent(
    """
    import json, sys, threading
    from telesdm.protocol.bus import BusConfig, open_session
    from telesdm.protocol.robot_link import RobotLink
    n, ep = int(sys.argv[1]), sys.argv[2]
    if len(sys.argv) > 3 and float(sys.argv[3]) > 0:
        sys.setswitchinterval(float(sys.argv[3]) * 1e-3)
    sessions = [open_session(BusConfig(connect=(ep,))) for _ in range(n)]
    seqs = [[] for _ in range(n)]
    arrivals = [[] for _ in range(n)]
    links = []
    import time
    for i, s in enumerate(sessions):
        link = RobotLink(s, client_id=f"observer-{i}", role="teleop")
        link.on_state(lambda st, i=i: (seqs[i].append(st.seq), arrivals[i].append(time.perf_counter())))
        links.append(link)
    print("ready", flush=True)
    sys.stdin.readline()
    for link in links:
        link.close()
    for s in sessions:
        s.close()
    print(json.dumps({"seqs": seqs, "arrivals": arrivals}), flush=True)
    """
)


RTT_WARMUP_COMMANDS = 10
"""Round trips of the first commands after the lease is granted are not counted (the echo
baseline likewise skips its first 50)."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def connect(endpoint: str, timeout_s: float = 30.0) -> zenoh.Session:
    """A session to ``endpoint``, retried while the server is still starting (a Zenoh client
    session does not open without a reachable peer)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_session(BusConfig(connect=(endpoint,)))
        except ConfigError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all threads), seconds."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@contextlib.contextmanager
def child(code_or_cmd: list[str]) -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen(
        code_or_cmd,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        yield proc
    finally:
        stop_child(proc)


def stop_child(proc: subprocess.Popen[str], timeout_s: float = 10.0) -> None:
    """Terminate a child that still runs; kill it if it has not exited after ``timeout_s``."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()


def wait_line(proc: subprocess.Popen[str], word: str, timeout_s: float | None = None) -> None:
    """Read the child's output until a line is ``word``; raises if it exits first or (with
    ``timeout_s``) if the line has not come by then."""
    if timeout_s is None:
        _read_until(proc, word)
        return
    failed: list[BaseException] = []

    def read() -> None:
        try:
            _read_until(proc, word)
        except BaseException as exc:
            failed.append(exc)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout_s)
    if failed:
        raise failed[0]
    if reader.is_alive():
        raise RuntimeError(f"{proc.args!r:.80} did not print {word!r} within {timeout_s:g} s")


def _read_until(proc: subprocess.Popen[str], word: str) -> None:
    assert proc.stdout is not None
    while True:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"child exited before printing {word!r}")
        if line.strip() == word:
            return


def server_command(ep: str, rate_hz: float, priority: int, switch_ms: float) -> list[str]:
    """``telesdm server`` on ``ep`` with the benchmark's settings."""
    return [
        sys.executable, "-m", "telesdm.cli", "server", "--listen", ep, "--rate-hz", str(rate_hz),
        "--log-level", "WARNING", "--realtime-priority", str(priority),
        "--switch-interval-ms", str(switch_ms),
    ]  # fmt: skip


def observers(n: int, ep: str, switch_ms: float) -> contextlib.AbstractContextManager[Any]:
    """``n`` observers of ``ep`` in one process (one session each), or nothing for ``n == 0``."""
    if not n:
        return contextlib.nullcontext()
    return child([sys.executable, "-c", OBSERVERS, str(n), ep, str(switch_ms)])


def count_drops(obs: dict[str, Any], rate_hz: float) -> tuple[int, list[float]]:
    """States lost (gaps in the sequence numbers) and arrival jitter (ms) of the observers."""
    drops, arrival_jitter = 0, list[float]()
    for seqs, arrivals in zip(obs["seqs"], obs["arrivals"], strict=True):
        s = np.asarray(seqs[5:])
        if s.size:
            drops += int((s[-1] - s[0] + 1) - np.unique(s).size)
        a = np.diff(np.asarray(arrivals[5:]))
        arrival_jitter.extend(np.abs(a - 1.0 / rate_hz) * 1e3)
    return drops, arrival_jitter


def stop_observers(proc: subprocess.Popen[str]) -> dict[str, Any]:
    """Stop an observer process; returns what it saw."""
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.write("stop\n")
    proc.stdin.flush()
    return dict(json.loads(proc.stdout.readline()))


def pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def command_round_trips(
    link: RobotLink, home: np.ndarray, duration_s: float, rate_hz: float = 100.0
) -> tuple[np.ndarray, np.ndarray]:
    """Command ``home`` plus a slow sine at ``rate_hz`` for ``duration_s`` (the lease held);
    returns the round trips (ms, send to the first state reflecting the command; the first
    :data:`RTT_WARMUP_COMMANDS` not counted) and how late this client woke from its sleeps
    (ms: the floor under the tail)."""
    rtts: list[float] = []
    wakes: list[float] = []
    period = 1.0 / rate_hz
    next_t = time.perf_counter()
    end = next_t + duration_s
    k = 0
    while time.perf_counter() < end:
        q = home + 0.05 * np.sin(2 * np.pi * 0.5 * k * period)
        t0 = time.perf_counter()
        seq = link.send(q)
        st = link.wait_state(cmd_seq=seq, timeout_s=0.5)
        if st is not None and k >= RTT_WARMUP_COMMANDS:
            rtts.append((time.perf_counter() - t0) * 1e3)
        k += 1
        next_t += period
        delay = next_t - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
            wakes.append((time.perf_counter() - next_t) * 1e3)
    return np.asarray(rtts), np.asarray(wakes)
