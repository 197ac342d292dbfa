"""Soak: the whole system for many minutes — does anything leak, drop, stall or fail?

Runs ``telesdm server``, ``telesdm intent``, ``telesdm client --device browser`` with one
headless Chromium tab on it, 10 observers (one process, one session each) and a scripted
operator that loops through the scene's tasks and accepts every offer (``telesdm operator
--accept-offer``), all as separate processes on loopback. Reports state and estimate drops
(gaps in the sequence numbers each observer sees), commands the server rejected by reason,
the RSS growth of each process (the median of the last minute against the first minute after
warm-up, the baseline measured in the same run), estimates per second and tasks completed.

Usage::

    python benchmarks/bench_soak.py                 # 30 minutes
    python benchmarks/bench_soak.py --minutes 3     # a short check
    python benchmarks/bench_soak.py --no-browser --memory path/to/memory.tsdm

Prints a table, then one JSON line (``rss_growth_mb_max``, ``drops``, ``tasks_completed``,
``tasks_failed``, ...). Needs a trained memory (the cache's, or ``--memory``; ``telesdm intent``
trains one on first use) and, for the browser, Debian's chromium and playwright.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import shutil
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from loop_support import free_endpoint, free_port, stop_child, wait_line

from telesdm.protocol import Health, Keys, decode
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.scene import Scene

CHROMIUM = "/usr/bin/chromium"
TELESDM = [sys.executable, "-m", "telesdm"]

OBSERVERS = textwrap.dedent(
    """
    import json, sys, threading
    from telesdm.protocol import ArmState, IntentEstimate, Keys, decode
    from telesdm.protocol.bus import BusConfig, open_session
    n, ep = int(sys.argv[1]), sys.argv[2]
    keys = Keys("pa10")
    lock = threading.Lock()
    seen = [{"state": [0, 0, None], "intent": [0, 0, None]} for _ in range(n)]

    def count(i, kind, cls):
        def on(sample):
            try:
                msg = decode(sample.payload.to_bytes(), cls)
            except Exception:
                return
            with lock:
                c = seen[i][kind]
                if c[2] is not None and msg.seq > c[2] + 1:
                    c[1] += msg.seq - c[2] - 1
                c[0] += 1
                c[2] = msg.seq
        return on

    sessions = [open_session(BusConfig(connect=(ep,))) for _ in range(n)]
    subs = []
    for i, s in enumerate(sessions):
        subs.append(s.declare_subscriber(keys.state, count(i, "state", ArmState)))
        subs.append(s.declare_subscriber(keys.intent, count(i, "intent", IntentEstimate)))
    print("ready", flush=True)
    sys.stdin.readline()
    for sub in subs:
        sub.undeclare()
    for s in sessions:
        s.close()
    with lock:
        print(json.dumps(seen), flush=True)
    """
)

BROWSER = textwrap.dedent(
    """
    import sys
    from playwright.sync_api import sync_playwright
    url, profile = sys.argv[1], sys.argv[2]
    args = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-quic", "--no-first-run", "--disable-component-update", "--disable-sync"]
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(profile, executable_path=sys.argv[3],
                                                    headless=True, args=args)
        page = ctx.new_page()
        page.goto(url, timeout=120_000)
        print("ready", flush=True)
        sys.stdin.readline()
        ctx.close()
    """
)


def rss_mb(pid: int) -> float:
    """Resident set size of a process and all its descendants, MB (0 once it is gone)."""
    total = 0.0
    for p in [pid, *_descendants(pid)]:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) / 1024.0
        except OSError:
            continue
    return total


def _descendants(pid: int) -> list[int]:
    out: list[int] = []
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return out
    for c in map(int, children):
        out += [c, *_descendants(c)]
    return out


@contextlib.contextmanager
def process(argv: list[str], log: Path, stdin: bool = False) -> Iterator[subprocess.Popen[str]]:
    with log.open("w") as out:
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE if stdin else out,
            stderr=out,
            text=True,
        )
        try:
            yield proc
        finally:
            stop_child(proc, timeout_s=15)


def wait_for(what: str, check: Any, timeout_s: float = 600.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not check():
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.2)


class HealthWatch:
    """The latest health counters of the server, from its ``health`` publications."""

    def __init__(self, session: Any, robot: str = "pa10") -> None:
        self.counters: dict[str, int] = {}
        self._sub = session.declare_subscriber(Keys(robot).health, self._on)

    def _on(self, sample: Any) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), Health)
        except Exception:
            return
        if msg.source == "server":
            self.counters = dict(msg.counters)

    def close(self) -> None:
        self._sub.undeclare()


def operator_loop(
    endpoint: str, tasks: list[str], stop: threading.Event, logs: Path, results: list[dict]
) -> None:
    """Run ``telesdm operator --accept-offer`` through the tasks until ``stop`` is set."""
    for k in itertools.count():
        if stop.is_set():
            return
        task = tasks[k % len(tasks)]
        skill = "skilled" if k % 2 == 0 else "unskilled"
        t0 = time.monotonic()
        argv = [*TELESDM, "operator", "--task", task, "--skill", skill, "--seed", str(k)]
        argv += ["--accept-offer", "--connect", endpoint, "--timeout-s", "120"]
        with (logs / f"operator-{k:04d}.log").open("w") as out:
            rc = subprocess.run(argv, stdout=out, stderr=out, timeout=300).returncode
        results.append({"task": task, "skill": skill, "rc": rc, "s": time.monotonic() - t0})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="length of the soak")
    ap.add_argument("--observers", type=int, default=10, help="observer sessions")
    ap.add_argument("--memory", type=Path, default=None, help="intention memory file")
    ap.add_argument("--no-browser", action="store_true", help="no Chromium tab on the viewer")
    ap.add_argument("--sample-s", type=float, default=5.0, help="RSS sampling period")
    ap.add_argument("--logs", type=Path, default=None, help="keep the processes' logs here")
    args = ap.parse_args()
    browser = not args.no_browser and shutil.which(CHROMIUM) is not None
    logs = args.logs or Path(tempfile.mkdtemp(prefix="telesdm-soak-"))
    logs.mkdir(parents=True, exist_ok=True)
    ep = free_endpoint()
    http = free_port()
    tasks = Scene.load().task_names
    memory = ["--memory", str(args.memory)] if args.memory else []
    stop = threading.Event()
    results: list[dict] = []
    rss: dict[str, list[tuple[float, float]]] = {}
    with contextlib.ExitStack() as stack:
        server = stack.enter_context(
            process([*TELESDM, "server", "--listen", ep], logs / "server.log")
        )
        session = stack.enter_context(open_session(BusConfig(connect=(ep,))))
        health = HealthWatch(session)
        stack.callback(health.close)
        wait_for("the server's health", lambda: bool(health.counters) or server.poll() is not None)
        intent = stack.enter_context(
            process([*TELESDM, "intent", "--connect", ep, *memory], logs / "intent.log")
        )
        client = stack.enter_context(
            process(
                [*TELESDM, "client", "--device", "browser", "--connect", ep, "--port", str(http)],
                logs / "client.log",
            )
        )
        observers = stack.enter_context(
            process(
                [sys.executable, "-c", OBSERVERS, str(args.observers), ep],
                logs / "observers.log",
                stdin=True,
            )
        )
        wait_line(observers, "ready", timeout_s=180)
        observed_from = time.monotonic()
        procs = {"server": server, "intent": intent, "client": client, "observers": observers}
        if browser:
            page = stack.enter_context(
                process(
                    [
                        sys.executable,
                        "-c",
                        BROWSER,
                        f"http://127.0.0.1:{http}",
                        str(logs / "chromium-profile"),
                        CHROMIUM,
                    ],
                    logs / "browser.log",
                    stdin=True,
                )
            )
            wait_line(page, "ready", timeout_s=300)
            procs["browser"] = page
        worker = threading.Thread(
            target=operator_loop, args=(ep, tasks, stop, logs, results), daemon=True
        )
        t0 = time.monotonic()
        worker.start()
        end = t0 + args.minutes * 60.0
        while time.monotonic() < end and all(p.poll() is None for p in procs.values()):
            now = time.monotonic() - t0
            for name, p in procs.items():
                rss.setdefault(name, []).append((now, rss_mb(p.pid)))
            time.sleep(min(args.sample_s, max(0.0, end - time.monotonic())))
        duration = time.monotonic() - t0
        died = [name for name, p in procs.items() if p.poll() is not None]
        stop.set()
        worker.join(timeout=330)
        counters = dict(health.counters)
        assert observers.stdin is not None and observers.stdout is not None
        observers.stdin.write("\n")
        observers.stdin.flush()
        seen = json.loads(observers.stdout.readline() or "[]")
        observed_s = time.monotonic() - observed_from
        if browser:
            assert procs["browser"].stdin is not None
            procs["browser"].stdin.write("\n")
            procs["browser"].stdin.flush()
    growth = {name: _growth(samples, duration) for name, samples in rss.items()}
    drops_state = sum(o["state"][1] for o in seen)
    drops_intent = sum(o["intent"][1] for o in seen)
    estimates = [o["intent"][0] for o in seen]
    rejected = {k[9:]: v for k, v in counters.items() if k.startswith("rejected/")}
    completed = sum(r["rc"] == 0 for r in results)
    out = {
        "minutes": round(duration / 60.0, 2),
        "rss_growth_mb_max": round(max(growth.values(), default=0.0), 2),
        "rss_growth_mb": {k: round(v, 2) for k, v in growth.items()},
        "rss_first_minute_mb": {k: round(_first(s), 1) for k, s in rss.items()},
        "drops": drops_state + drops_intent,
        "state_drops": drops_state,
        "estimate_drops": drops_intent,
        "estimates_per_s": round(float(np.median(estimates)) / observed_s, 2) if estimates else 0.0,
        "rejected": rejected,
        "tasks_completed": completed,
        "tasks_failed": len(results) - completed,
        "died": died,
        "logs": str(logs),
    }
    print(f"{'process':<10} {'RSS first min (MB)':>19} {'growth (MB)':>12}")
    for name in rss:
        print(f"{name:<10} {_first(rss[name]):>19.1f} {growth[name]:>12.2f}")
    print(f"state drops {drops_state}, estimate drops {drops_intent} over {len(seen)} observers")
    print(f"estimates/s per observer (median) {out['estimates_per_s']}")
    print(f"rejected commands by reason {rejected or '{}'}")
    print(f"tasks completed {completed}, failed {len(results) - completed}; died {died or 'none'}")
    print(json.dumps(out))
    return 0 if not died else 1


def _first(samples: list[tuple[float, float]]) -> float:
    """Median RSS of the first minute after a 30 s warm-up (the baseline)."""
    first = [m for t, m in samples if 30.0 <= t < 90.0] or [m for _, m in samples[:12]]
    return float(np.median(first)) if first else 0.0


def _growth(samples: list[tuple[float, float]], duration: float) -> float:
    """Median RSS of the last minute less the first minute's (MB)."""
    last = [m for t, m in samples if t >= duration - 60.0] or [m for _, m in samples[-12:]]
    return float(np.median(last)) - _first(samples) if last else 0.0


if __name__ == "__main__":
    sys.exit(main())
