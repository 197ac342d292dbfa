"""The client's subcommands end to end: real processes on loopback."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from telesdm.protocol.dataset import load_dataset
from tests.support import free_port

TELESDM = [sys.executable, "-m", "telesdm"]


@contextmanager
def server(endpoint: str) -> Iterator[subprocess.Popen[bytes]]:
    proc = subprocess.Popen(
        [*TELESDM, "server", "--listen", endpoint, "--log-level", "WARNING"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        yield proc
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def _run(args: list[str], timeout: float = 90) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run(
        [*TELESDM, *args], capture_output=True, text=True, timeout=timeout, env=env
    )


def test_operator_scripted_then_replay(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    stylus = tmp_path / "run.npz"
    with server(endpoint):
        out = _run(
            [
                "operator",
                "--task",
                "middle_object_2",
                "--skill",
                "unskilled",
                "--operator",
                "C",
                "--connect",
                endpoint,
                "--save-stylus",
                str(stylus),
            ]
        )
        assert out.returncode == 0, out.stdout + out.stderr
        assert "done: touched right_object from front" in out.stdout
        assert stylus.exists()
        # The same server: the arm still touches the object. The replay first brings it home
        # (where the recording starts), then repeats the motion under its own control.
        out = _run(["operator", "--device", "replay", "--file", str(stylus), "--connect", endpoint])
        assert out.returncode == 0, out.stdout + out.stderr
        assert "task middle_object_2 done" in out.stdout
        assert "latency p50 nan" not in out.stdout  # its own commands did it


def test_operator_without_a_task_is_a_usage_error() -> None:
    out = _run(["operator", "--device", "scripted"], timeout=30)
    assert out.returncode == 2 and "--task" in out.stderr


def test_operator_refuses_a_non_positive_timeout() -> None:
    out = _run(["operator", "--task", "top_object", "--timeout-s", "-1"], timeout=30)
    assert out.returncode == 2 and "timeout_s=-1.0: must be > 0" in out.stderr


def test_record_writes_a_loadable_data_set(tmp_path: Path) -> None:
    out = _run(
        [
            "record",
            "--out",
            str(tmp_path),
            "--runs-skilled",
            "1",
            "--runs-unskilled",
            "1",
            "--tasks",
            "top_object",
            "bottom_object",
            "--rate-hz",
            "6",
            "--no-progress",
        ],
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    trajs = load_dataset(tmp_path)
    assert len(trajs) == 2 * (1 + 4)
    assert {t.operator for t in trajs} == set("ABCDE") and all(t.success for t in trajs)
    assert all(t.rate_hz == 6 for t in trajs)
    assert sorted({t.task for t in trajs}) == ["bottom_object", "top_object"]


@pytest.mark.parametrize("device", ["browser", "fake-haptic"])
def test_client_serves_the_viewer_and_prints_its_url(device: str) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    with server(endpoint):
        out = _run(
            [
                "client",
                "--device",
                device,
                "--connect",
                endpoint,
                "--port",
                str(port),
                "--duration-s",
                "2",
            ],
            timeout=60,
        )
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"viewer: http://127.0.0.1:{port}" in out.stdout


def test_client_without_a_server_fails_in_one_line() -> None:
    out = _run(
        [
            "client",
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--port",
            "0",
            "--server-timeout-s",
            "1",
        ],
        timeout=60,
    )
    assert out.returncode == 1, out.stdout + out.stderr
    assert "no robot server for 'pa10' within 1 s" in out.stderr
    assert "Traceback" not in out.stderr


def test_client_with_a_host_it_cannot_listen_on_fails_at_once() -> None:
    t0 = time.monotonic()
    out = _run(["client", "--host", "999.1.1.1", "--listen", f"tcp/127.0.0.1:{free_port()}"])
    assert out.returncode == 1, out.stdout + out.stderr
    assert "host='999.1.1.1': cannot listen there" in out.stderr
    assert "Traceback" not in out.stderr and time.monotonic() - t0 < 30


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"device": "replay"}, "telesdm operator --device replay"),
        ({"device": "scripted"}, "telesdm operator --device scripted"),
        ({"device": "nosuch"}, "fake-haptic"),
        ({"device": "haptic", "drive": False}, "--no-drive only watches"),
        ({"port": 70000}, "0..65535"),
        ({"rate_hz": 0.0}, "rate_hz"),
    ],
)
def test_client_refuses_what_it_cannot_run(kwargs: dict[str, object], message: str) -> None:
    from telesdm.commands.client import ClientConfig
    from telesdm.errors import ConfigError

    with pytest.raises(ConfigError, match=re.escape(message)):
        ClientConfig(**kwargs)  # type: ignore[arg-type]
    assert ClientConfig(device="fake-haptic").device == "fake-haptic"
