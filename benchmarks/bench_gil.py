"""Benchmark how long a thread of the robot server's process waits to run (GIL or OS).

CPython hands the GIL to a waiting thread after at most the switch interval
(``sys.getswitchinterval()``, 5 ms): if the server's loop thread held it that long, a command
callback would wait up to 5 ms, the size of the round-trip tail. This measures it directly:
a server in this process (real time, commanded at 100 Hz by a client in another process,
watched by observers in a third), and a probe thread that sleeps 0.5 ms and records how late
it wakes (waiting for the CPU and then for the GIL). The switch interval alternates between
the interpreter's 5 ms (A) and ``--switch-interval-ms`` (B) every 100 ms, so both see the same
machine load. The baseline, run at the same time: the same probe alone in an idle process (no
GIL to wait for), which shows what the operating system alone costs.

Usage::

    python benchmarks/bench_gil.py                        # ~20 s
    python benchmarks/bench_gil.py --rate-hz 1000 --switch-interval-ms 0.5

Prints a table, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
from bench_loop import OBSERVERS, child, free_endpoint, pct, stop_observers, wait_line

from telesdm.protocol.bus import BusConfig
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer

PROBE_SLEEP_S = 0.0005
"""The probe's nap; its lateness is the time from the nap's end to running Python again."""

SWITCH_PERIOD_S = 0.1
"""The switch interval alternates A / B this often."""

PROBE = textwrap.dedent(
    """
    import json, sys, time
    dur, nap, out = float(sys.argv[1]), float(sys.argv[2]), []
    end = time.perf_counter() + dur
    while time.perf_counter() < end:
        t0 = time.perf_counter()
        time.sleep(nap)
        out.append((time.perf_counter() - t0 - nap) * 1e3)
    print(json.dumps(out), flush=True)
    """
)

CLIENT = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from telesdm.protocol.bus import BusConfig, open_session
    from telesdm.protocol.robot_link import RobotLink
    with open_session(BusConfig(connect=(sys.argv[1],))) as s, RobotLink(s, client_id="c") as link:
        link.wait_for_server(30)
        home = link.info().q_home
        assert link.acquire().granted
        print("ready", flush=True)
        end, k, next_t = time.perf_counter() + float(sys.argv[2]), 0, time.perf_counter()
        while time.perf_counter() < end:
            link.wait_state(cmd_seq=link.send(home + 0.05 * np.sin(k / 50)), timeout_s=0.5)
            k, next_t = k + 1, next_t + 0.01
            time.sleep(max(next_t - time.perf_counter(), 0))
        print("done", flush=True)
    """
)


def probe_in_server(
    rate_hz: float, duration_s: float, n_observers: int, switch_s: float
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Probe lateness (ms) in the server's process under A and B, and in an idle process."""
    ep = free_endpoint()
    settings = {"A": sys.getswitchinterval(), "B": switch_s}
    late: dict[str, list[float]] = {"A": [], "B": []}
    current = ["A"]
    stop = threading.Event()

    def probe() -> None:
        while not stop.is_set():
            name = current[0]
            t0 = time.perf_counter()
            time.sleep(PROBE_SLEEP_S)
            lateness = (time.perf_counter() - t0 - PROBE_SLEEP_S) * 1e3
            if current[0] == name:  # not across a switch
                late[name].append(lateness)

    cfg = ServerConfig(bus=BusConfig(listen=(ep,)), rate_hz=rate_hz)
    with (
        RobotServer(cfg),
        child([sys.executable, "-c", OBSERVERS, str(n_observers), ep, "0"]) as observers,
    ):
        wait_line(observers, "ready")
        with child([sys.executable, "-c", CLIENT, ep, str(duration_s + 1)]) as client:
            wait_line(client, "ready")
            control = subprocess.Popen(
                [sys.executable, "-c", PROBE, str(duration_s), str(PROBE_SLEEP_S)],
                stdout=subprocess.PIPE,
                text=True,
            )
            thread = threading.Thread(target=probe)
            thread.start()
            end = time.perf_counter() + duration_s
            try:
                while time.perf_counter() < end:
                    current[0] = "B" if current[0] == "A" else "A"
                    sys.setswitchinterval(settings[current[0]])
                    time.sleep(SWITCH_PERIOD_S)
            finally:
                stop.set()
                thread.join()
                sys.setswitchinterval(settings["A"])
            idle = np.asarray(json.loads(control.communicate(timeout=30)[0]))
            wait_line(client, "done")
        stop_observers(observers)
    return {k: np.asarray(v) for k, v in late.items()}, idle


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration-s", type=float, default=12.0, help="probe duration")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="server state rate")
    ap.add_argument("--observers", type=int, default=10, help="observers of the server")
    ap.add_argument("--switch-interval-ms", type=float, default=0.5, help="B's switch interval")
    args = ap.parse_args()
    late, idle = probe_in_server(
        args.rate_hz, args.duration_s, args.observers, args.switch_interval_ms * 1e-3
    )
    load = os.getloadavg()[0]
    print(
        f"load average {load:.2f} on {os.cpu_count()} CPUs; server {args.rate_hz:g} Hz, "
        f"commanded at 100 Hz, {args.observers} observers; probe naps {PROBE_SLEEP_S * 1e3:g} ms"
    )
    print(f"{'probe (lateness, ms)':<34} {'n':>6} {'p50':>7} {'p99':>7} {'p99.9':>7} {'>2 ms':>6}")
    rows = [
        ("server process, A: 5 ms (default)", late["A"]),
        (f"server process, B: {args.switch_interval_ms:g} ms", late["B"]),
        ("idle process (baseline)", idle),
    ]
    for name, a in rows:
        print(f"{name:<34} {a.size:>6} {pct(a, 50):7.3f} {pct(a, 99):7.3f} {pct(a, 99.9):7.3f}"
              f" {100 * float((a > 2).mean()):5.2f}%")  # fmt: skip
    result = {
        "switch_interval_ms_b": args.switch_interval_ms,
        "rate_hz": args.rate_hz,
        "probe_p99_ms_a": round(pct(late["A"], 99), 4),
        "probe_p99_ms_b": round(pct(late["B"], 99), 4),
        "probe_p99_ms_idle": round(pct(idle, 99), 4),
        "probe_p999_ms_a": round(pct(late["A"], 99.9), 4),
        "probe_p999_ms_b": round(pct(late["B"], 99.9), 4),
        "probe_p999_ms_idle": round(pct(idle, 99.9), 4),
        "probe_over_2ms_share_a": round(float((late["A"] > 2).mean()), 5),
        "probe_over_2ms_share_b": round(float((late["B"] > 2).mean()), 5),
        "probe_over_2ms_share_idle": round(float((idle > 2).mean()), 5),
        "probe_p99_b_over_a": round(pct(late["B"], 99) / pct(late["A"], 99), 3),
        "probe_p99_a_over_idle": round(pct(late["A"], 99) / pct(idle, 99), 3),
        "load_avg_1min": round(load, 2),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
