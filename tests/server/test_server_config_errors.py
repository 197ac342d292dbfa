"""Bad server inputs end in one line naming the field, never a traceback; stdout stays clean."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from telesdm.cli import main
from telesdm.config import load_toml
from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.scene import Scene
from telesdm.server.sim import ArmSim
from tests.support.processes import stop_server, wait_ready


def _error(capsys: pytest.CaptureFixture[str], argv: list[str], code: int = 2) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


def test_config_that_is_a_directory_or_not_text(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ConfigError, match="is a directory") as info:
        load_toml(tmp_path)
    assert info.value.field == "config"
    binary = tmp_path / "x.toml"
    binary.write_bytes(b"\xff\xfe\x00rate = 1")
    with pytest.raises(ConfigError, match="config"):
        load_toml(binary)
    assert "config=" in _error(capsys, ["server", "--config", str(tmp_path)])


def test_missing_or_bad_urdf(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = _error(capsys, ["server", "--urdf", str(tmp_path / "nope.urdf")])
    assert "urdf=" in line and "no such file" in line
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link")
    with pytest.raises(ConfigError, match="cannot load the URDF") as info:
        ArmSim(Scene.load(), urdf_path=bad)
    assert info.value.field == "urdf"


def test_missing_or_bad_scene_names_the_scene(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    line = _error(capsys, ["server", "--scene", str(tmp_path / "nope.toml")])
    assert line.endswith("scene='" + str(tmp_path / "nope.toml") + "': no such file"), line
    for text, reason in (("[x\n", "invalid TOML"), ('name = "x"\nfloor_z = 0\n', "missing key")):
        path = tmp_path / "scene.toml"
        path.write_text(text)
        with pytest.raises(ConfigError, match=reason) as info:
            Scene.load(path)
        assert info.value.field == "scene" and info.value.value == str(path)


def test_home_pose_outside_the_joint_limits_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"joint W2 = 99 rad outside its limits \[-4\.45"):
        ArmSim(Scene.load(), q_home=(0.0, 0.0, 0.0, 0.0, 0.0, 99.0))
    sim = ArmSim(Scene.load(), q_home=(0.0, 0.5, 1.5, 0.0, 1.0, 0.0))  # inside: kept as given
    try:
        assert sim.q_home.tolist() == [0.0, 0.5, 1.5, 0.0, 1.0, 0.0]
    finally:
        sim.close()


def test_port_in_use_is_one_clean_line_with_a_hint() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ConfigError) as info:
            open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    text = str(info.value)
    assert "Address already in use" in text and ".rs:" not in text and ".cargo" not in text
    assert "another telesdm server or demo is running" in text and "--listen" in text


def test_a_config_table_no_subcommand_reads_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    typo = tmp_path / "typo.toml"
    typo.write_text("[sever]\nrate_hz = 50\n")
    assert "config='sever': no subcommand reads this table" in _error(
        capsys, ["server", "--config", str(typo)]
    )
    sub = tmp_path / "sub.toml"
    sub.write_text("[eval.intenton]\nruns = 1\n")
    assert "config='eval.intenton'" in _error(capsys, ["server", "--config", str(sub)])
    # one file for several subcommands is fine
    from telesdm.cli import parse

    shared = tmp_path / "shared.toml"
    shared.write_text(
        '[bus]\nrobot = "left"\n[server]\nrate_hz = 50\n[intent]\n[eval.intention]\n[eval.memory]\n'
    )
    _name, cfg, _entry, _args = parse(["server", "--config", str(shared)])
    assert cfg.rate_hz == 50 and cfg.bus.robot == "left"


def test_server_start_prints_nothing_on_stdout(endpoint: str) -> None:
    """pybullet's connect prints ``argv[0]=`` on fd 1; scripts that parse stdout must not get it."""
    cmd = [sys.executable, "-m", "telesdm.cli", "server", "--listen", endpoint, "--lockstep"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
    try:
        wait_ready(endpoint)
    finally:
        assert stop_server(proc, signal.SIGTERM) == 0
    assert proc.stdout is not None
    assert proc.stdout.read() == b""
