"""``telesdm watch``: the live estimates of a running intention service, from the shell.

A real-time robot server and the intention service (a memory of synthetic tasks) run in this
process on a fresh loopback port; ``telesdm watch`` runs as a subprocess against them.
"""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from telesdm.commands.watch import EstimatePrinter, WatchConfig
from telesdm.errors import ConfigError
from telesdm.intent.config import IntentConfig
from telesdm.intent.service import IntentService
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.intent_link import IntentClient
from tests.support import free_port
from tests.support.client import robot


@pytest.fixture
def service(tmp_path: Path, synthetic_classifier) -> Iterator[str]:  # type: ignore[no-untyped-def]
    """A server and an intention service on one endpoint; the endpoint."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    cfg = IntentConfig(
        bus=BusConfig(connect=(ep,)), memory=tmp_path / "m.tsdm", demos=tmp_path / "demos"
    )
    with (
        robot(lockstep=False, bus=BusConfig(listen=(ep,))),
        IntentService(cfg, classifier=synthetic_classifier) as svc,
    ):
        assert svc.live is not None
        yield ep


def _watch(ep: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "telesdm", "watch", "--connect", ep, *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=os.environ)


def test_once_json_prints_the_current_estimate(service: str, synthetic_classifier) -> None:  # type: ignore[no-untyped-def]
    proc = _watch(service, "--once", "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    assert len(lines) == 1
    est = json.loads(lines[0])
    classes = [str(c) for c in synthetic_classifier.classes_]
    assert list(est["proba"]) == classes and est["robot"] == "pa10"
    assert abs(sum(est["proba"].values()) - 1.0) < 1e-3
    ranked = sorted(est["proba"].items(), key=lambda kv: -kv[1])
    leads = ranked[0][1] - ranked[1][1] >= 0.01
    assert est["label"] == (ranked[0][0] if leads else "")  # live.leading_task's rule
    assert not est["offer"]
    assert est["trajectory"] and isinstance(est["keyframes"], int)
    assert (est["reason"] == "") == est["decided"]


def _published(ep: str, n: int, timeout_s: float = 30.0) -> None:
    """Wait until the service has published ``n`` estimates (its history holds them)."""
    deadline = time.monotonic() + timeout_s
    with open_session(BusConfig(connect=(ep,))) as session, IntentClient(session) as client:
        while len(client.history(n)) < n:
            assert time.monotonic() < deadline, f"fewer than {n} estimates in {timeout_s} s"
            time.sleep(0.05)


def test_history_prints_the_latest_oldest_first(service: str) -> None:
    _published(service, 5)  # a service that has just started has fewer
    proc = _watch(service, "--history", "5", "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    seqs = [json.loads(line)["seq"] for line in proc.stdout.splitlines()]
    assert len(seqs) == 5 and seqs == sorted(seqs) and len(set(seqs)) == 5


def test_following_prints_until_stopped(service: str) -> None:
    argv = [sys.executable, "-m", "telesdm", "watch", "--connect", service, "--interval-s", "0"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    got = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if len(lines) >= 3:
                got.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        assert got.wait(60), lines
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    assert proc.returncode == 0
    assert re.match(r"\[ *\d+\.\d\d s\] \S+ +conf \d\.\d\d progress \d+%", lines[0]), lines[0]
    assert "task_0=" in lines[0]


def test_no_service_is_one_line_and_exit_1() -> None:
    proc = _watch(f"tcp/127.0.0.1:{free_port()}", "--once", "--timeout-s", "1")
    assert proc.returncode == 1
    assert "no intention service of robot 'pa10' answered within 1 s" in proc.stderr
    assert "Traceback" not in proc.stderr


def _est(label: str, reason: str = "threshold", trajectory: str = "ab12-1", **flags: bool) -> Any:
    decided = flags.get("decided", False)
    return SimpleNamespace(
        robot="pa10",
        seq=1,
        stamp_ns=0,
        classes=["a", "b"],
        proba=np.array([0.7, 0.3]),
        belief=np.array([0.6, 0.4]),
        label=label,
        confidence=0.7,
        progress=0.25,
        novelty=0.1,
        decided=decided,
        offer=flags.get("offer", False),
        unknown=flags.get("unknown", False),
        trajectory=trajectory,
        keyframes=4,
        reason="" if decided else reason,
    )


def test_the_printer_prints_changes_and_at_most_every_interval() -> None:
    out = io.StringIO()
    printer = EstimatePrinter(t0=0.0, interval_s=3600.0, out=out)
    printer(_est("a"))
    printer(_est("a"))  # no change, within the interval: not printed
    printer(_est("a", decided=True, offer=True))
    printer(_est("b"))
    lines = out.getvalue().splitlines()
    assert len(lines) == 3
    assert "decided offer" in lines[1] and "a=0.70  b=0.30" in lines[1]
    assert "not decided (threshold)" in lines[0] and "kf 4 traj ab12-1" in lines[0]
    assert "not decided" not in lines[1]
    every = io.StringIO()
    printer = EstimatePrinter(t0=0.0, interval_s=0.0, as_json=True, out=every)
    printer(_est("a"))
    printer(_est("a"))
    rows = [json.loads(line) for line in every.getvalue().splitlines()]
    assert len(rows) == 2 and rows[0]["proba"] == {"a": 0.7, "b": 0.3}
    assert (rows[0]["trajectory"], rows[0]["keyframes"], rows[0]["reason"]) == (
        "ab12-1",
        4,
        "threshold",
    )


def test_the_printer_prints_a_new_reason_and_a_new_trajectory() -> None:
    out = io.StringIO()
    printer = EstimatePrinter(t0=0.0, interval_s=None, out=out)
    printer(_est("a"))
    printer(_est("a", reason="consecutive keyframes"))  # the same task, another reason
    printer(_est("a", reason="consecutive keyframes"))  # no change: not printed
    printer(_est("a", reason="consecutive keyframes", trajectory="ab12-2"))  # a new motion
    lines = out.getvalue().splitlines()
    assert len(lines) == 3
    assert "not decided (consecutive keyframes)" in lines[1] and "traj ab12-1" in lines[1]
    assert "traj ab12-2" in lines[2]


@pytest.mark.parametrize(
    "bad", [{"history": -1}, {"once": True, "history": 3}, {"interval_s": -1.0}, {"timeout_s": 0}]
)
def test_bad_watch_settings_are_refused(bad: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        WatchConfig(**bad)  # type: ignore[arg-type]
