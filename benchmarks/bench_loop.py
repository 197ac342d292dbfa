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
    python benchmarks/bench_loop.py --switch-interval-ms 0.5   # server and client setting
    python benchmarks/bench_loop.py --ab-switch-interval-ms 0.5  # paired A/B, ~60 s

Prints a table, then one JSON line.

The paired A/B (``--ab-switch-interval-ms X``) compares CPython's thread switch interval
(``sys.setswitchinterval``): A leaves the interpreter's 5 ms, B sets X ms in the servers, the
observers and this client. Round trip at 100 Hz: two servers run side by side (A and B), each
with its observers, and one client alternates blocks of commands between them, switching its
own interval with the block, so both see the same machine load. Drops at 1 kHz with the
observers: short phases alternating A, B, A, B. Its JSON line has the A and B figures.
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
from telesdm.protocol import ArmState, decode, encode, now_ns
from telesdm.protocol.bus import BusConfig, open_session, zenoh
from telesdm.protocol.robot_link import RobotLink

ECHO = textwrap.dedent(
    """
    import sys, threading
    from telesdm.protocol.bus import BusConfig, open_session, zenoh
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


def run_phase(
    rate_hz: float,
    duration_s: float,
    n_observers: int,
    command: bool,
    priority: int = 0,
    switch_ms: float = 0.0,
) -> dict[str, Any]:
    """One server run: observers, optionally a commanding client; returns raw figures."""
    ep = free_endpoint()
    out: dict[str, Any] = {}
    server_cmd = server_command(ep, rate_hz, priority, switch_ms)
    with child(server_cmd) as server, connect(ep) as session:
        link = RobotLink(session, client_id="bench")
        if not link.wait_for_server(30.0):
            raise RuntimeError("server did not come up")
        info = link.info(timeout_s=10.0)
        obs_cm = observers(n_observers, ep, switch_ms)
        with obs_cm as obs_proc:
            if obs_proc is not None:
                wait_line(obs_proc, "ready")
            time.sleep(0.5)
            rtts: list[float] = []
            wakes: list[float] = []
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
                        # The floor under the tail: how late this idle client itself wakes.
                        wakes.append((time.perf_counter() - next_t) * 1e3)
                link.release()
            else:
                time.sleep(duration_s)
            cpu1, wall1 = cpu_seconds(server.pid), time.perf_counter()
            health = link.health()
            if obs_proc is not None:
                drops, arrival_jitter = count_drops(stop_observers(obs_proc), rate_hz)
                out["drops"] = drops
                out["arrival_jitter_ms"] = np.asarray(arrival_jitter)
        # Publish jitter from the server's own stamps: sample one observer's view (here: link).
        out["rtt_ms"] = np.asarray(rtts)
        out["wake_ms"] = np.asarray(wakes)
        out["cpu_percent"] = 100 * (cpu1 - cpu0) / (wall1 - wall0)
        out["health"] = health.counters
        link.close()
    return out


def stamp_jitter(
    rate_hz: float, duration_s: float, priority: int = 0, switch_ms: float = 0.0
) -> tuple[np.ndarray, dict[str, float]]:
    """|Δ stamp − period| of consecutive states (ms) and the server's health figures."""
    ep = free_endpoint()
    server_cmd = server_command(ep, rate_hz, priority, switch_ms)
    server_cmd += ["--health-period-s", str(duration_s / 2)]
    with child(server_cmd) as _server, connect(ep) as session:
        stamps: list[int] = []
        seqs: list[int] = []
        figures: dict[str, float] = {}

        def on_state(sample: zenoh.Sample) -> None:
            st = decode(sample.payload.to_bytes(), ArmState)
            stamps.append(st.stamp_ns)
            seqs.append(st.seq)

        def on_health(sample: zenoh.Sample) -> None:
            from telesdm.protocol import Health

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


AB_WARMUP_COMMANDS = 1
"""Round trips not counted at the start of each A/B block (the first after a switch)."""


def ab_round_trips(
    switch_ms: float, n_blocks: int, block: int, n_observers: int, priority: int
) -> dict[str, np.ndarray]:
    """Round trips (ms) at 100 Hz of two servers side by side, A (interpreter's switch
    interval) and B (``switch_ms``), from one client alternating blocks of ``block`` commands
    between them and switching its own interval with them."""
    settings = {"A": 0.0, "B": switch_ms}
    default_s = sys.getswitchinterval()
    eps = {name: free_endpoint() for name in settings}
    rtts: dict[str, list[float]] = {name: [] for name in settings}
    with contextlib.ExitStack() as stack:
        links, infos = {}, {}
        for name, ms in settings.items():
            stack.enter_context(child(server_command(eps[name], 100, priority, ms)))
        for name, ms in settings.items():
            session = stack.enter_context(connect(eps[name]))
            link = stack.enter_context(RobotLink(session, client_id=f"bench-{name}"))
            if not link.wait_for_server(30.0):
                raise RuntimeError("server did not come up")
            links[name], infos[name] = link, link.info(timeout_s=10.0)
            obs = stack.enter_context(observers(n_observers, eps[name], ms))
            if obs is not None:
                wait_line(obs, "ready")
        for link in links.values():
            assert link.acquire(duration_ms=2000).granted
        time.sleep(0.5)
        period = 0.01
        next_t = time.perf_counter()
        k = 0
        for b in range(n_blocks):
            name = "AB"[b % 2]
            sys.setswitchinterval(settings[name] * 1e-3 or default_s)
            link, home = links[name], infos[name].q_home
            for i in range(block):
                q = home + 0.05 * np.sin(2 * np.pi * 0.5 * k * period)
                t0 = time.perf_counter()
                st = link.wait_state(cmd_seq=link.send(q), timeout_s=0.5)
                if st is not None and i >= AB_WARMUP_COMMANDS:
                    rtts[name].append((time.perf_counter() - t0) * 1e3)
                k += 1
                next_t += period
                delay = next_t - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
        sys.setswitchinterval(default_s)
        for link in links.values():
            link.release()
    return {name: np.asarray(v) for name, v in rtts.items()}


def main_ab(args: argparse.Namespace) -> int:
    """The paired A/B of the switch interval (see the module docstring)."""
    x, prio, n_obs = args.ab_switch_interval_ms, args.realtime_priority, args.observers
    load0 = os.getloadavg()[0]
    rtt1 = ab_round_trips(x, args.ab_blocks, args.ab_block, 1, prio)
    rttn = ab_round_trips(x, args.ab_blocks, args.ab_block, n_obs, prio)
    drops: dict[str, list[int]] = {"A": [], "B": []}
    jitter: dict[str, list[float]] = {"A": [], "B": []}
    for _ in range(args.ab_drop_pairs):
        for name, ms in (("A", 0.0), ("B", x)):
            phase = run_phase(1000, args.duration_s, n_obs, command=False, priority=prio,
                              switch_ms=ms)  # fmt: skip
            drops[name].append(phase["drops"])
            jitter[name].extend(phase["arrival_jitter_ms"])
    load = os.getloadavg()[0]
    print(f"load average {load0:.2f} -> {load:.2f} on {os.cpu_count()} CPUs; "
          f"A: switch interval {sys.getswitchinterval() * 1e3:g} ms (default), B: {x:g} ms")  # fmt: skip
    print(f"{'phase':<34} {'A p50/p90/p99':>22} {'B p50/p90/p99':>22} {'> 5 ms A/B':>11} "
          f"{'n A/B':>10}")  # fmt: skip
    for label, r in (
        ("100 Hz rtt ms, 1 observer", rtt1),
        (f"100 Hz rtt ms, {n_obs} observers", rttn),
    ):
        a, b = r["A"], r["B"]
        print(f"{label:<34} {pct(a, 50):6.3f}/{pct(a, 90):6.3f}/{pct(a, 99):<8.3f}"
              f" {pct(b, 50):6.3f}/{pct(b, 90):6.3f}/{pct(b, 99):<8.3f}"
              f" {int((a > 5).sum()):>5}/{int((b > 5).sum()):<5} {a.size:>4}/{b.size:<4}")  # fmt: skip
    ja, jb = np.asarray(jitter["A"]), np.asarray(jitter["B"])
    print(f"{f'1 kHz arrival jitter ms, {n_obs} obs':<34} {pct(ja, 50):7.3f}/{pct(ja, 99):<8.3f} "
          f"{pct(jb, 50):7.3f}/{pct(jb, 99):<8.3f}")  # fmt: skip
    print(f"{f'1 kHz drops, {n_obs} observers':<34} {drops['A']!s:>16} {drops['B']!s:>16}")
    result = {
        "switch_interval_ms_b": x,
        "rtt_p50_ms_100hz_a": round(pct(rtt1["A"], 50), 4),
        "rtt_p50_ms_100hz_b": round(pct(rtt1["B"], 50), 4),
        "rtt_p99_ms_100hz_a": round(pct(rtt1["A"], 99), 4),
        "rtt_p99_ms_100hz_b": round(pct(rtt1["B"], 99), 4),
        "rtt_p99_ms_100hz_b_over_a": round(pct(rtt1["B"], 99) / pct(rtt1["A"], 99), 3),
        "rtt_p90_ms_100hz_a": round(pct(rtt1["A"], 90), 4),
        "rtt_p90_ms_100hz_b": round(pct(rtt1["B"], 90), 4),
        "rtt_over_5ms_100hz_a": int((rtt1["A"] > 5).sum()),
        "rtt_over_5ms_100hz_b": int((rtt1["B"] > 5).sum()),
        "rtt_p50_ms_100hz_10_observers_a": round(pct(rttn["A"], 50), 4),
        "rtt_p50_ms_100hz_10_observers_b": round(pct(rttn["B"], 50), 4),
        "rtt_p99_ms_100hz_10_observers_a": round(pct(rttn["A"], 99), 4),
        "rtt_p99_ms_100hz_10_observers_b": round(pct(rttn["B"], 99), 4),
        "rtt_over_5ms_100hz_10_observers_a": int((rttn["A"] > 5).sum()),
        "rtt_over_5ms_100hz_10_observers_b": int((rttn["B"] > 5).sum()),
        "drops_10_observers_1khz_a": sum(drops["A"]),
        "drops_10_observers_1khz_b": sum(drops["B"]),
        "arrival_jitter_p99_ms_1khz_10_observers_a": round(pct(ja, 99), 4),
        "arrival_jitter_p99_ms_1khz_10_observers_b": round(pct(jb, 99), 4),
        "n_rtt_100hz_each": int(min(rtt1["A"].size, rtt1["B"].size)),
        "load_avg_1min": round(load, 2),
    }
    print(json.dumps(result))
    return 0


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
    ap.add_argument(
        "--switch-interval-ms",
        type=float,
        default=0.0,
        help="CPython switch interval of the servers, observers and this client; 0: default",
    )
    ap.add_argument(
        "--ab-switch-interval-ms",
        type=float,
        default=0.0,
        help="run the paired A/B instead: default switch interval (A) against this one (B)",
    )
    ap.add_argument("--ab-blocks", type=int, default=300, help="A/B: blocks per phase")
    ap.add_argument("--ab-block", type=int, default=5, help="A/B: commands per block")
    ap.add_argument("--ab-drop-pairs", type=int, default=2, help="A/B: 1 kHz drop phase pairs")
    args = ap.parse_args()
    if args.ab_switch_interval_ms > 0:
        return main_ab(args)
    d, prio, sw = args.duration_s, args.realtime_priority, args.switch_interval_ms
    if sw > 0:
        sys.setswitchinterval(sw * 1e-3)

    echo = bench_echo(args.n_echo)
    p100_1 = run_phase(100, d, 1, command=True, priority=prio, switch_ms=sw)
    p100_n = run_phase(100, d, args.observers, command=True, priority=prio, switch_ms=sw)
    p1k_1 = run_phase(1000, d, 1, command=True, priority=prio, switch_ms=sw)
    p1k_n = run_phase(1000, d, args.observers, command=False, priority=prio, switch_ms=sw)
    jit, figures = stamp_jitter(1000, d, prio, sw)
    load = os.getloadavg()[0]

    rows = [
        ("zenoh echo (baseline)", "rtt p50/p99 ms", pct(echo, 50), pct(echo, 99)),
        ("100 Hz, 1 observer", "rtt p50/p99 ms", pct(p100_1["rtt_ms"], 50), pct(p100_1["rtt_ms"], 99)),
        ("100 Hz client's own sleep", "wake-up lateness p50/p99 ms", pct(p100_1["wake_ms"], 50), pct(p100_1["wake_ms"], 99)),
        (f"100 Hz, {args.observers} observers", "rtt p50/p99 ms", pct(p100_n["rtt_ms"], 50), pct(p100_n["rtt_ms"], 99)),
        ("1 kHz, 1 observer", "rtt p50/p99 ms", pct(p1k_1["rtt_ms"], 50), pct(p1k_1["rtt_ms"], 99)),
        ("1 kHz stamps", "jitter p50/p99 ms", pct(jit, 50), pct(jit, 99)),
        ("1 kHz server health", "lateness p50/p99 ms", figures.get("publish_jitter_p50_ms", float("nan")), figures.get("publish_jitter_p99_ms", float("nan"))),
        (f"1 kHz, {args.observers} observers", "arrival jitter p50/p99 ms", pct(p1k_n["arrival_jitter_ms"], 50), pct(p1k_n["arrival_jitter_ms"], 99)),
    ]  # fmt: skip
    print(
        f"load average {load:.2f} on {os.cpu_count()} CPUs; server loop priority {prio or 'normal'}"
    )
    print(f"{'phase':<26} {'figure':<28} {'p50':>8} {'p99':>8}")
    for name, fig, a, b in rows:
        print(f"{name:<26} {fig:<28} {a:8.3f} {b:8.3f}")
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
        "client_wake_lateness_p99_ms_100hz": round(pct(p100_1["wake_ms"], 99), 4),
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
        "switch_interval_ms": sw or round(sys.getswitchinterval() * 1e3, 3),
        "load_avg_1min": round(load, 2),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
