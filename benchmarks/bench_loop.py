"""Benchmark the robot server's control loop over Zenoh on loopback.

Measures, with the server in its own process (real-time mode):

* command -> state round trip at the client (send a command, wait for the first state whose
  ``cmd_seq`` reflects it), p50 / p99, with commands at 100 Hz and at 1 kHz;
* state publish jitter at 1 kHz: deviation of consecutive state stamps from the period
  (server clock, no network in it), plus the arrival jitter at an observer and the server's
  own health figure;
* state drops with 1 and 10 observers (separate process, one session each), from gaps in the
  state sequence numbers;
* server CPU (all its threads, from /proc);
* the baseline, in the same run: a bare Zenoh publish/subscribe echo of a message of the same
  size between two processes (``zenoh_echo_p50_ms``), the floor under our round trip.

Usage::

    python benchmarks/bench_loop.py                 # ~40 s
    python benchmarks/bench_loop.py --duration-s 2  # quicker, noisier

Prints a table, then one JSON line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from telesdm.errors import ConfigError
from telesdm.server.bus import BusConfig, open_session, zenoh
from telesdm.server.link import RobotLink
from telesdm.server.protocol import ArmState, decode, encode, now_ns

ECHO = textwrap.dedent(
    """
    import sys, threading
    from telesdm.server.bus import BusConfig, open_session, zenoh
    with open_session(BusConfig(listen=(sys.argv[1],))) as s:
        pub = s.declare_publisher("bench/pong", express=True,
                                  congestion_control=zenoh.CongestionControl.BLOCK)
        sub = s.declare_subscriber("bench/ping", lambda smp: pub.put(smp.payload.to_bytes()))
        print("ready", flush=True)
        sys.stdin.readline()
        sub.undeclare()
    """
)

OBSERVERS = textwrap.dedent(
    """
    import json, sys, threading
    from telesdm.server.bus import BusConfig, open_session
    from telesdm.server.link import RobotLink
    n, ep = int(sys.argv[1]), sys.argv[2]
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


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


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
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def wait_line(proc: subprocess.Popen[str], word: str) -> None:
    assert proc.stdout is not None
    while True:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"child exited before printing {word!r}")
        if line.strip() == word:
            return


def sample_state_payload() -> bytes:
    v = np.zeros(6, np.float32)
    return encode(
        ArmState(
            robot="pa10",
            seq=123456,
            stamp_ns=now_ns(),
            q=v,
            dq=v,
            tau=v,
            q_cmd=v,
            tool_pos=v[:3],
            tool_quat=np.array([1, 0, 0, 0], np.float32),
            force=v[:3],
            controller="operator-3fa2c1",
            mode="teleop",
            cmd_seq=123,
        )
    )


def bench_echo(n: int) -> np.ndarray:
    """Round trips (ms) of a bare Zenoh echo through another process."""
    ep = free_endpoint()
    payload = sample_state_payload()
    with child([sys.executable, "-c", ECHO, ep]) as proc:
        wait_line(proc, "ready")
        with open_session(BusConfig(connect=(ep,))) as s:
            got: list[float] = []
            import threading

            cond = threading.Condition()

            def on_pong(_: zenoh.Sample) -> None:
                with cond:
                    got.append(time.perf_counter())
                    cond.notify()

            sub = s.declare_subscriber("bench/pong", on_pong)
            pub = s.declare_publisher(
                "bench/ping", express=True, congestion_control=zenoh.CongestionControl.BLOCK
            )
            time.sleep(0.3)
            rtts = []
            for i in range(n + 50):
                with cond:
                    k = len(got)
                    t0 = time.perf_counter()
                    pub.put(payload)
                    cond.wait_for(lambda k=k: len(got) > k, timeout=1.0)  # type: ignore[misc]
                if len(got) > k and i >= 50:
                    rtts.append((got[-1] - t0) * 1e3)
                time.sleep(0.001)
            sub.undeclare()
            pub.undeclare()
        assert proc.stdin is not None
        proc.stdin.write("stop\n")
        proc.stdin.flush()
    return np.asarray(rtts)


def run_phase(
    rate_hz: float, duration_s: float, n_observers: int, command: bool, priority: int = 0
) -> dict[str, Any]:
    """One server run: observers, optionally a commanding client; returns raw figures."""
    ep = free_endpoint()
    server_cmd = [
        sys.executable, "-m", "telesdm.cli", "server", "--listen", ep, "--rate-hz", str(rate_hz),
        "--log-level", "WARNING", "--realtime-priority", str(priority),
    ]  # fmt: skip
    out: dict[str, Any] = {}
    with child(server_cmd) as server, connect(ep) as session:
        link = RobotLink(session, client_id="bench")
        if not link.wait_for_server(30.0):
            raise RuntimeError("server did not come up")
        info = link.info(timeout_s=10.0)
        obs_cm = (
            child([sys.executable, "-c", OBSERVERS, str(n_observers), ep])
            if n_observers
            else contextlib.nullcontext()
        )
        with obs_cm as observers:
            if observers is not None:
                wait_line(observers, "ready")
            time.sleep(0.5)
            rtts: list[float] = []
            cpu0, wall0 = cpu_seconds(server.pid), time.perf_counter()
            if command:
                assert link.acquire(duration_ms=2000).granted
                period = 1.0 / rate_hz
                next_t = time.perf_counter()
                end = next_t + duration_s
                k = 0
                while time.perf_counter() < end:
                    q = info.q_home + 0.05 * np.sin(2 * np.pi * 0.5 * k * period)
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
                link.release()
            else:
                time.sleep(duration_s)
            cpu1, wall1 = cpu_seconds(server.pid), time.perf_counter()
            health = link.health()
            if observers is not None:
                assert observers.stdin is not None and observers.stdout is not None
                observers.stdin.write("stop\n")
                observers.stdin.flush()
                obs = json.loads(observers.stdout.readline())
                drops, arrival_jitter = 0, list[float]()
                for seqs, arrivals in zip(obs["seqs"], obs["arrivals"], strict=True):
                    s = np.asarray(seqs[5:])
                    if s.size:
                        drops += int((s[-1] - s[0] + 1) - np.unique(s).size)
                    a = np.diff(np.asarray(arrivals[5:]))
                    arrival_jitter.extend(np.abs(a - 1.0 / rate_hz) * 1e3)
                out["drops"] = drops
                out["arrival_jitter_ms"] = np.asarray(arrival_jitter)
        # Publish jitter from the server's own stamps: sample one observer's view (here: link).
        out["rtt_ms"] = np.asarray(rtts)
        out["cpu_percent"] = 100 * (cpu1 - cpu0) / (wall1 - wall0)
        out["health"] = health.counters
        link.close()
    return out


def stamp_jitter(
    rate_hz: float, duration_s: float, priority: int = 0
) -> tuple[np.ndarray, dict[str, float]]:
    """|Δ stamp − period| of consecutive states (ms) and the server's health figures."""
    ep = free_endpoint()
    server_cmd = [
        sys.executable, "-m", "telesdm.cli", "server", "--listen", ep, "--rate-hz", str(rate_hz),
        "--log-level", "WARNING", "--health-period-s", str(duration_s / 2),
        "--realtime-priority", str(priority),
    ]  # fmt: skip
    with child(server_cmd) as _server, connect(ep) as session:
        stamps: list[int] = []
        seqs: list[int] = []
        figures: dict[str, float] = {}

        def on_state(sample: zenoh.Sample) -> None:
            st = decode(sample.payload.to_bytes(), ArmState)
            stamps.append(st.stamp_ns)
            seqs.append(st.seq)

        def on_health(sample: zenoh.Sample) -> None:
            from telesdm.server.protocol import Health

            figures.update(decode(sample.payload.to_bytes(), Health).figures)

        link = RobotLink(session, client_id="jitter")
        if not link.wait_for_server(30.0):
            raise RuntimeError("server did not come up")
        link.close()
        subs = [
            session.declare_subscriber("telesdm/pa10/state", on_state),
            session.declare_subscriber("telesdm/pa10/health", on_health),
        ]
        time.sleep(0.5)
        stamps.clear()
        seqs.clear()
        time.sleep(duration_s)
        for s in subs:
            s.undeclare()
    st, sq = np.asarray(stamps), np.asarray(seqs)
    consecutive = np.diff(sq) == 1
    dt = np.diff(st)[consecutive] * 1e-6
    return np.abs(dt - 1e3 / rate_hz), figures


def pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration-s", type=float, default=5.0, help="seconds per phase")
    ap.add_argument("--n-echo", type=int, default=2000, help="echo round trips")
    ap.add_argument("--observers", type=int, default=10, help="observers in the crowded phase")
    ap.add_argument(
        "--realtime-priority",
        type=int,
        default=0,
        help="run the server loop SCHED_FIFO at this priority (needs CAP_SYS_NICE); 0: normal",
    )
    args = ap.parse_args()
    d, prio = args.duration_s, args.realtime_priority

    echo = bench_echo(args.n_echo)
    p100_1 = run_phase(100, d, 1, command=True, priority=prio)
    p100_n = run_phase(100, d, args.observers, command=True, priority=prio)
    p1k_1 = run_phase(1000, d, 1, command=True, priority=prio)
    p1k_n = run_phase(1000, d, args.observers, command=False, priority=prio)
    jit, figures = stamp_jitter(1000, d, prio)
    load = os.getloadavg()[0]

    rows = [
        ("zenoh echo (baseline)", "rtt p50/p99 ms", pct(echo, 50), pct(echo, 99)),
        ("100 Hz, 1 observer", "rtt p50/p99 ms", pct(p100_1["rtt_ms"], 50), pct(p100_1["rtt_ms"], 99)),
        (f"100 Hz, {args.observers} observers", "rtt p50/p99 ms", pct(p100_n["rtt_ms"], 50), pct(p100_n["rtt_ms"], 99)),
        ("1 kHz, 1 observer", "rtt p50/p99 ms", pct(p1k_1["rtt_ms"], 50), pct(p1k_1["rtt_ms"], 99)),
        ("1 kHz stamps", "jitter p50/p99 ms", pct(jit, 50), pct(jit, 99)),
        ("1 kHz server health", "lateness p50/p99 ms", figures.get("publish_jitter_p50_ms", float("nan")), figures.get("publish_jitter_p99_ms", float("nan"))),
        (f"1 kHz, {args.observers} observers", "arrival jitter p50/p99 ms", pct(p1k_n["arrival_jitter_ms"], 50), pct(p1k_n["arrival_jitter_ms"], 99)),
    ]  # fmt: skip
    print(
        f"load average {load:.2f} on {os.cpu_count()} CPUs; server loop priority {prio or 'normal'}"
    )
    print(f"{'phase':<26} {'figure':<26} {'p50':>8} {'p99':>8}")
    for name, fig, a, b in rows:
        print(f"{name:<26} {fig:<26} {a:8.3f} {b:8.3f}")
    print(f"{'drops':<26} 100 Hz: 1 obs {p100_1['drops']}, {args.observers} obs {p100_n['drops']};"
          f" 1 kHz: 1 obs {p1k_1['drops']}, {args.observers} obs {p1k_n['drops']}")  # fmt: skip
    print(f"{'server CPU %':<26} 100 Hz {p100_1['cpu_percent']:.1f} ({args.observers} obs "
          f"{p100_n['cpu_percent']:.1f}); 1 kHz {p1k_1['cpu_percent']:.1f} "
          f"({args.observers} obs {p1k_n['cpu_percent']:.1f})")  # fmt: skip
    rtt50 = pct(p100_1["rtt_ms"], 50)
    result = {
        "zenoh_echo_p50_ms": round(pct(echo, 50), 4),
        "rtt_p50_ms_100hz": round(rtt50, 4),
        "rtt_p99_ms_100hz": round(pct(p100_1["rtt_ms"], 99), 4),
        "rtt_p50_ms_100hz_10_observers": round(pct(p100_n["rtt_ms"], 50), 4),
        "rtt_p50_ms_1khz": round(pct(p1k_1["rtt_ms"], 50), 4),
        "rtt_p99_ms_1khz": round(pct(p1k_1["rtt_ms"], 99), 4),
        "rtt_over_echo_p50": round(rtt50 / pct(echo, 50), 3),
        "jitter_p99_ms_1khz": round(pct(jit, 99), 4),
        "server_lateness_p99_ms_1khz": round(figures.get("publish_jitter_p99_ms", float("nan")), 4),
        "arrival_jitter_p99_ms_1khz_10_observers": round(pct(p1k_n["arrival_jitter_ms"], 99), 4),
        "drops_1_observer": p100_1["drops"],
        "drops_10_observers": p100_n["drops"],
        "drops_10_observers_1khz": p1k_n["drops"],
        "server_cpu_percent_100hz": round(p100_1["cpu_percent"], 1),
        "server_cpu_percent_1khz": round(p1k_1["cpu_percent"], 1),
        "n_rtt_100hz": int(p100_1["rtt_ms"].size),
        "realtime_priority": prio,
        "load_avg_1min": round(load, 2),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
