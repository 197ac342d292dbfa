"""Server start-up: which endpoints it uses, refusing a second server, errors, exit codes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from telesdm.protocol.bus import BusConfig
from tests.support.processes import server_process, start_cli, stop_server, wait_ready


def _zenoh_file(tmp_path: Path, name: str, mode: str, key: str, endpoint: str) -> Path:
    path = tmp_path / name
    path.write_text(
        f'{{ mode: "{mode}", {key}: {{ endpoints: ["{endpoint}"] }}, '
        "scouting: { multicast: { enabled: false } } }"
    )
    return path


def test_server_with_only_a_zenoh_file_listens_where_the_file_says(
    endpoint: str, tmp_path: Path
) -> None:
    zs = _zenoh_file(tmp_path, "zs.json5", "peer", "listen", endpoint)
    proc = start_cli("server", "--zenoh-config", str(zs), "--lockstep")
    try:
        wait_ready(endpoint)  # not tcp/127.0.0.1:7447
    finally:
        assert stop_server(proc) == 0


class _Opened(Exception):
    pass


@pytest.mark.parametrize("module", ["telesdm.commands.operator", "telesdm.commands.client"])
def test_clients_with_only_a_zenoh_file_keep_its_endpoints(
    module: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import importlib

    mod = importlib.import_module(module)
    seen: list[BusConfig] = []

    def fake_open(bus: BusConfig, *args: object) -> None:
        seen.append(bus)
        raise _Opened

    monkeypatch.setattr(mod, "open_session", fake_open)
    zc = _zenoh_file(tmp_path, "zc.json5", "client", "connect", "tcp/127.0.0.1:7471")
    bus = BusConfig(zenoh_config=zc)
    if module.endswith("operator"):
        cfg = mod.OperatorConfig(bus=bus, task="top_object")
    else:
        cfg = mod.ClientConfig(bus=bus)
    with pytest.raises(_Opened):
        mod.main(cfg)
    assert seen[0].connect == () and seen[0].listen == ()  # the file's endpoints stay
    assert seen[0].zenoh_config == zc
    # without a file, the default endpoint
    seen.clear()
    if module.endswith("operator"):
        cfg = mod.OperatorConfig(task="top_object")
    else:
        cfg = mod.ClientConfig()
    with pytest.raises(_Opened):
        mod.main(cfg)
    assert seen[0].connect == ("tcp/127.0.0.1:7447",)


def test_a_second_server_for_the_same_robot_refuses_to_start(endpoint: str) -> None:
    """Two servers of one robot on one bus would interleave their states and grant leases
    independently: the second one fails at start-up with one line and exit code 1."""
    with server_process(endpoint, "--lockstep"):
        second = subprocess.run(
            [sys.executable, "-m", "telesdm.cli", "server", "--connect", endpoint, "--lockstep"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert second.returncode == 1, second.stderr
        errors = [ln for ln in second.stderr.splitlines() if "ERROR" in ln]
        assert len(errors) == 1 and "Traceback" not in second.stderr, second.stderr
        assert "robot='pa10'" in errors[0] and "already on this bus: server-" in errors[0]
        wait_ready(endpoint)  # the first one still serves
        # another robot id is another key space: that server starts
        other = start_cli("server", "--connect", endpoint, "--lockstep", "--robot", "left")
        try:
            wait_ready(endpoint, robot="left")  # it serves (a second, or more under load)
            assert other.poll() is None
        finally:
            assert stop_server(other) == 0


def test_the_demo_does_not_embed_a_second_server_on_a_bus_that_has_one(
    endpoint: str, tmp_path: Path
) -> None:
    with server_process(endpoint, "--lockstep"):
        env = dict(os.environ, TELESDM_CACHE=str(tmp_path / "cache"))
        demo = subprocess.run(
            [sys.executable, "-m", "telesdm.cli", "demo", "--connect", endpoint],
            capture_output=True,
            text=True,
            timeout=60,
            env=env,
        )
        assert demo.returncode == 1, demo.stderr
        assert "already on this bus" in demo.stderr and "Traceback" not in demo.stderr


def test_sigint_exits_130_and_sigterm_0(endpoint: str) -> None:
    """As every subcommand: Ctrl-C is 130, a stop request 0; both shut down cleanly."""
    for sig, code, line in ((signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 0, "terminated")):
        log = Path(os.environ.get("TMPDIR", "/tmp")) / f"telesdm-sig-{os.getpid()}-{sig}.log"
        proc = start_cli("server", "--listen", endpoint, "--lockstep", log=log)
        try:
            wait_ready(endpoint)
        finally:
            assert stop_server(proc, sig) == code
        text = log.read_text()
        log.unlink()
        assert f"{line}; shut down cleanly" in text and "stopped:" in text, text


@pytest.mark.parametrize(
    ("name", "side"),
    [
        ("server", "listen"),
        ("demo", "listen"),
        ("client", "connect"),
        ("operator", "connect"),
        ("intent", "connect"),
    ],
)
def test_endpoint_help_says_what_the_subcommand_does_without_one(name: str, side: str) -> None:
    from telesdm.cli import COMMANDS, _parser_for

    parser, _cls, _entry = _parser_for(name, COMMANDS[name], "telesdm")
    actions = {a.dest: a for a in parser._actions}
    other = "connect" if side == "listen" else "listen"
    assert actions[side].metavar == actions[other].metavar == "ENDPOINT"
    assert "tcp/127.0.0.1:7447 when neither" in (actions[side].help or "")
    assert (actions[other].help or "").endswith("(default: none)")
    if name == "demo":
        assert "robot server" in (actions["connect"].help or "")
