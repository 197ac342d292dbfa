"""The paired A/B of CPython's thread switch interval for ``bench_loop.py``
(``--ab-switch-interval-ms X``; see its docstring)."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from loop_support import child, connect, free_endpoint, observers, pct, server_command, wait_line

from telesdm.protocol.robot_link import RobotLink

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


def main_ab(args: argparse.Namespace, run_phase: Callable[..., dict[str, Any]]) -> int:
    """The paired A/B of the switch interval (see ``bench_loop.py``); ``run_phase`` is
    ``bench_loop.run_phase``."""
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
