"""Static checks of docker/: no Docker engine runs here, so validate what can be validated.

The images are thin wrappers around the CLI: every compose command must parse with the very
parser `telesdm` uses, every Zenoh configuration must load in Zenoh, and the Dockerfile must
build from files that exist, run as a non-root user and declare a health check.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import yaml

from telesdm.cli import parse
from telesdm.healthcheck import DEFAULT_TIMEOUT_S, is_alive
from telesdm.healthcheck import main as healthcheck
from telesdm.protocol import Keys
from telesdm.protocol.bus import BusConfig, open_session, zenoh

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
_VAR = re.compile(r"\$\{(\w+)(?::-([^}]*))?\}")


def _defaults(value: str) -> str:
    """Substitute ``${VAR:-default}`` with its default, as compose does with VAR unset."""
    return _VAR.sub(lambda m: m.group(2) or "", value)


def _compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def test_compose_runs_router_server_intent_and_viewer() -> None:
    services = _compose()["services"]
    assert {"zenohd", "server", "intent", "viewer"} <= set(services)
    assert services["zenohd"]["image"].startswith("eclipse/zenoh")


@pytest.mark.parametrize("service", ["server", "intent", "viewer"])
def test_compose_commands_parse_with_the_cli(service: str) -> None:
    svc = _compose()["services"][service]
    argv = [_defaults(a) for a in svc["command"]]
    name, cfg, _entry, _args = parse(argv)
    assert name == argv[0]
    assert cfg.bus.connect == ("tcp/zenohd:7447",)
    assert cfg.bus.mode == "client"
    assert svc["environment"]["TELESDM_HEALTH_ROLE"]


@pytest.mark.parametrize("path", sorted((DOCKER / "zenoh").glob("*.json5")), ids=lambda p: p.name)
def test_zenoh_configs_load(path: Path) -> None:
    zenoh.Config.from_file(str(path))


def test_dockerfile_is_a_thin_non_root_wrapper() -> None:
    text = (DOCKER / "Dockerfile").read_text()
    assert re.search(r"^USER\s+(?!root)\w+", text, re.M)
    assert "HEALTHCHECK" in text
    assert 'ENTRYPOINT ["telesdm"]' in text
    copied = re.findall(r"^COPY\s+(\S+)\s", text, re.M)
    for src in copied:
        assert (ROOT / src).exists(), src
    folders = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    missing = set(folders["package-dir"].values()) - set(copied)
    assert not missing, f"the image would not install: {sorted(missing)} not copied"
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert "telesdm-healthcheck" in scripts


def test_healthcheck_sees_a_liveliness_token(endpoint: str) -> None:
    with open_session(BusConfig(listen=(endpoint,))) as session:
        probe = BusConfig(connect=(endpoint,))
        assert not is_alive(probe, "server", timeout_s=0.5)
        token = session.liveliness().declare_token(Keys("pa10").alive("server", "server-1"))
        other = session.liveliness().declare_token(Keys("pa10").alive("client", "assist-1"))
        try:
            env = {"ZENOH_ENDPOINT": endpoint, "TELESDM_HEALTH_ROLE": "server"}
            assert healthcheck([], env) == 0
            assert healthcheck([], {**env, "TELESDM_HEALTH_ROLE": "intent"}) == 1
            assert is_alive(probe, "server", timeout_s=1.0)
            assert is_alive(probe, "client", timeout_s=1.0)
            assert not is_alive(probe, "client", "viewer-*", timeout_s=0.5)
            viewer = session.liveliness().declare_token(Keys("pa10").alive("client", "viewer-9"))
            assert is_alive(probe, "client", "viewer-*", timeout_s=1.0)
            viewer.undeclare()
        finally:
            token.undeclare()
            other.undeclare()


def test_viewer_port_is_published_on_loopback_only() -> None:
    ports = _compose()["services"]["viewer"]["ports"]
    assert all(_defaults(p).startswith("127.0.0.1:") for p in ports)


def test_healthcheck_fails_fast_with_one_line(
    endpoint: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Nobody listens on ``endpoint``: the probe says so in one line, well within Docker's 10 s."""
    t0 = time.monotonic()
    assert healthcheck([], {"ZENOH_ENDPOINT": endpoint}) == 1
    elapsed = time.monotonic() - t0
    out = capsys.readouterr().out
    assert elapsed < 2 * DEFAULT_TIMEOUT_S + 1.0, elapsed
    assert out.count("\n") == 1 and "bus unreachable" in out and endpoint in out, out
    assert ".rs:" not in out  # zenoh's source location is cut


def test_dockerfile_healthcheck_timeout_outlasts_the_probe() -> None:
    text = (DOCKER / "Dockerfile").read_text()
    timeout = re.search(r"HEALTHCHECK\b.*--timeout=(\d+)s", text)
    assert timeout is not None
    assert 2 * DEFAULT_TIMEOUT_S < int(timeout.group(1))


def test_healthcheck_help_and_bad_settings(capsys: pytest.CaptureFixture[str]) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "telesdm.healthcheck", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("TELESDM_HEALTH_ROLE", "ZENOH_ENDPOINT", "TELESDM_HEALTH_TIMEOUT_S"):
        assert name in proc.stdout
    assert healthcheck(["--bogus"], {}) == 2
    assert healthcheck([], {"TELESDM_HEALTH_TIMEOUT_S": "soon"}) == 2
    assert healthcheck([], {"TELESDM_HEALTH_TIMEOUT_S": "0"}) == 2
    err = capsys.readouterr().err
    assert "TELESDM_HEALTH_TIMEOUT_S='soon'" in err and "must be > 0" in err
