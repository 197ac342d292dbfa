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
  size between two processes (``zenoh_echo_p50_ms``), the floor under our round trip;
* the round trip at 100 Hz while another process floods the command key with commands that
  are not the holder's, small and of 1 MiB (``rtt_p99_ms_under_flood``, beside the same
  server's no-flood figure), and the holder's commands refused as stale after six forged
  ones stamped an hour ahead (``stale_after_forged``; ``loop_attacks.py``).

Usage::

    python benchmarks/bench_loop.py                 # ~70 s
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
import json
import os
import sys
import textwrap
import threading
import time
from typing import Any

import numpy as np
from loop_ab import main_ab
from loop_attacks import attack_phase
from loop_support import (
    child,
    command_round_trips,
    connect,
    count_drops,
    cpu_seconds,
    free_endpoint,
    observers,
    pct,
    server_command,
    stop_observers,
    wait_line,
)

from telesdm.protocol import ArmState, Health, decode, encode, now_ns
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
            rtts = wakes = np.zeros(0)
            cpu0, wall0 = cpu_seconds(server.pid), time.perf_counter()
            if command:
                assert link.acquire(duration_ms=2000).granted
                rtts, wakes = command_round_trips(link, info.q_home, duration_s, rate_hz)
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
        out["rtt_ms"] = rtts
        out["wake_ms"] = wakes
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
    ap.add_argument(
        "--only-attacks", action="store_true", help="run only the flood and forged-stamp phase"
    )
    args = ap.parse_args()
    if args.ab_switch_interval_ms > 0:
        return main_ab(args, run_phase)
    d, prio, sw = args.duration_s, args.realtime_priority, args.switch_interval_ms
    if sw > 0:
        sys.setswitchinterval(sw * 1e-3)

    attacks = attack_phase(d, prio, sw)
    attack_rows = [
        ("100 Hz, no flood (baseline)", attacks["rtt_ms_no_flood"]),
        (f"flood {attacks['flood_rate'] / 1e3:.0f} k/s small", attacks["rtt_ms_flood"]),
        (f"flood {attacks['big_flood_rate']:.0f}/s of 1 MiB", attacks["rtt_ms_big_flood"]),
    ]
    attack_result = {
        "rtt_p50_ms_no_flood": round(pct(attacks["rtt_ms_no_flood"], 50), 4),
        "rtt_p99_ms_no_flood": round(pct(attacks["rtt_ms_no_flood"], 99), 4),
        "rtt_p50_ms_under_flood": round(pct(attacks["rtt_ms_flood"], 50), 4),
        "rtt_p99_ms_under_flood": round(pct(attacks["rtt_ms_flood"], 99), 4),
        "rtt_p50_ms_under_big_flood": round(pct(attacks["rtt_ms_big_flood"], 50), 4),
        "rtt_p99_ms_under_big_flood": round(pct(attacks["rtt_ms_big_flood"], 99), 4),
        "flood_msgs_per_s": round(attacks["flood_rate"]),
        "big_flood_msgs_per_s": round(attacks["big_flood_rate"]),
        "stale_after_forged": attacks["stale_after_forged"],
    }
    print(f"{'phase':<26} {'figure':<28} {'p50':>8} {'p99':>8}")
    for name, rtt in attack_rows:
        print(f"{name:<26} {'holder rtt p50/p99 ms':<28} {pct(rtt, 50):8.3f} {pct(rtt, 99):8.3f}")
    print(f"{'forged stamps':<26} holder's commands stale after six: {attacks['stale_after_forged']}"
          f"; rejected during the phase: {attacks['rejected']}")  # fmt: skip
    if args.only_attacks:
        print(json.dumps({**attack_result, "load_avg_1min": round(os.getloadavg()[0], 2)}))
        return 0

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
        **attack_result,
        "realtime_priority": prio,
        "switch_interval_ms": sw or round(sys.getswitchinterval() * 1e3, 3),
        "load_avg_1min": round(load, 2),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
