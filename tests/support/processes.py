"""Test helper: the robot server in a subprocess (``python -m telesdm.cli server``)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig, open_session, zenoh
from telesdm.protocol.robot_link import RobotLink


def start_cli(*argv: str, log: Path | None = None, nice: int = 0) -> subprocess.Popen[bytes]:
    """Start ``telesdm <argv>`` in a subprocess (``nice``: its niceness); returns at once."""
    cmd = [sys.executable, "-m", "telesdm.cli", *argv]
    if nice:
        cmd = ["nice", "-n", str(nice), *cmd]  # nice execs: the pid is the CLI's
    out = open(log, "wb") if log is not None else subprocess.DEVNULL
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)


def start_server(
    listen: str, *flags: str, log: Path | None = None, nice: int = 0
) -> subprocess.Popen[bytes]:
    """Start ``telesdm server --listen <listen> <flags>``; returns at once."""
    return start_cli("server", "--listen", listen, *flags, log=log, nice=nice)


def stop_process(proc: subprocess.Popen[bytes], sig: int = signal.SIGTERM) -> int:
    """Signal a ``telesdm`` subprocess and wait for it; returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            return proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise
    return int(proc.returncode)


stop_server = stop_process


def connect(bus: BusConfig, timeout_s: float = 20.0) -> zenoh.Session:
    """Open a session, retrying while nothing accepts it yet (a Zenoh *client* session refuses
    to open without a reachable peer; a peer session opens regardless)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_session(bus)
        except ConfigError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def wait_ready(endpoint: str, timeout_s: float = 20.0, robot: str = "pa10") -> None:
    """Block until a server of ``robot`` answers ``info`` on ``endpoint``."""
    deadline = time.monotonic() + timeout_s
    bus = BusConfig(connect=(endpoint,))
    with connect(bus, timeout_s) as s, RobotLink(s, robot=robot, client_id="probe") as link:
        while time.monotonic() < deadline:
            if link.wait_for_server(1.0):
                link.info(timeout_s=max(deadline - time.monotonic(), 0.1))
                return
        raise TimeoutError(f"no server of {robot} on {endpoint} within {timeout_s} s")


@contextlib.contextmanager
def server_process(endpoint: str, *flags: str) -> Iterator[subprocess.Popen[bytes]]:
    """A running server subprocess, stopped with SIGTERM at the end (must exit 0)."""
    proc = start_server(endpoint, *flags)
    try:
        wait_ready(endpoint)
        yield proc
    finally:
        rc = stop_server(proc)
    assert rc == 0, f"server exited with {rc}"


ZENOH_FILES = Path(__file__).resolve().parents[2] / "docker" / "zenoh"
"""The Zenoh files the repository ships (``docker/zenoh/``)."""


def filled_copy(src: Path, dst: Path, replace: dict[str, str]) -> Path:
    """A copy of a shipped Zenoh file with its placeholder paths and credentials filled in."""
    text = src.read_text()
    for old, new in replace.items():
        assert old in text, f"{src.name} no longer contains {old!r}"
        text = text.replace(old, new)
    dst.write_text(text)
    return dst


def start_router(endpoint: str, config: Path) -> subprocess.Popen[bytes]:
    """``telesdm router`` on ``endpoint`` with a ``zenohd`` file; returns once it accepts."""
    proc = start_cli("router", "--listen", endpoint, "--zenoh-config", str(config))
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the router exited with {proc.returncode}"
        try:
            socket.create_connection((host, int(port)), timeout=0.2).close()
            return proc
        except OSError:
            time.sleep(0.05)
    stop_process(proc)
    raise TimeoutError(f"no router on {endpoint}")
