"""The holder's round trip under a flood of the command key, and forged stamps, for
``bench_loop.py``.

One server (real time, 100 Hz, its own process) and one holder commanding at 100 Hz: first
with nothing else on the bus (the baseline, same run), then while another process floods
``telesdm/<robot>/command`` as fast as it can with small commands that are not the holder's
(each with a 32-byte attachment, so the server computes an HMAC for each), then with 1 MiB
payloads (a command whose ``q`` is 1 MiB: valid msgpack, the costliest to decode). Last, a reader of the bus re-sends the holder's last command six times stamped an
hour ahead, with the holder's attachment; the stale rejections of the holder's next 50
commands are counted (``stale_after_forged``).
"""

from __future__ import annotations

import secrets
import subprocess
import sys
import textwrap
import threading
import time
from typing import Any

import msgpack
import numpy as np
from loop_support import child, command_round_trips, connect, free_endpoint, server_command

from telesdm.protocol.bus import zenoh
from telesdm.protocol.robot_link import RobotLink

FLOODER = textwrap.dedent(
    """
    import os, sys, time
    import numpy as np
    from telesdm.protocol import JointCommand, encode
    from telesdm.protocol.bus import BusConfig, open_session
    ep, key, kind = sys.argv[1], sys.argv[2], sys.argv[3]
    n_q = 6 if kind == "small" else (1 << 18) - 32  # big: a q of 1 MiB, valid msgpack
    payload = encode(JointCommand(robot="pa10", seq=1, stamp_ns=time.time_ns(),
                                  client="flooder", q=np.zeros(n_q, np.float32)))
    attachment = os.urandom(32) if kind == "small" else None
    with open_session(BusConfig(connect=(ep,))) as s:
        pub = s.declare_publisher(key)
        print("ready", flush=True)
        sys.stdin.readline()
        n, t0 = 0, time.perf_counter()
        while n % 256 or not os.path.exists(sys.argv[4]):
            pub.put(payload, attachment=attachment)
            n += 1
        print(n, time.perf_counter() - t0, flush=True)
    """
)


def _flooded_round_trips(
    ep: str, link: RobotLink, home: np.ndarray, kind: str, duration_s: float
) -> tuple[np.ndarray, float]:
    """The holder's round trips (ms) while a process floods the command key with ``kind``
    payloads (``small`` or ``big``), and the flood's rate (messages per second)."""
    stop_file = f"/tmp/telesdm-flood-stop-{secrets.token_hex(4)}"
    cmd = [sys.executable, "-c", FLOODER, ep, link.keys.command, kind, stop_file]
    with child(cmd) as flooder:
        assert flooder.stdin is not None and flooder.stdout is not None
        assert flooder.stdout.readline().strip() == "ready"
        flooder.stdin.write("go\n")
        flooder.stdin.flush()
        time.sleep(0.2)  # the flood is under way
        rtts, _ = command_round_trips(link, home, duration_s)
        open(stop_file, "w").close()
        try:
            n, seconds = flooder.stdout.readline().split()
        finally:
            subprocess.run(["rm", "-f", stop_file], check=False)
    return rtts, int(n) / float(seconds)


def _stale_after_forged(session: zenoh.Session, link: RobotLink, home: np.ndarray) -> int:
    """Six forged commands stamped an hour ahead (the holder's last, re-sent with its
    attachment), then 50 of the holder's: how many of those were refused as stale."""
    seen: list[tuple[bytes, bytes | None]] = []
    got = threading.Event()

    def on_command(sample: zenoh.Sample) -> None:
        att = sample.attachment
        seen.append((sample.payload.to_bytes(), att.to_bytes() if att is not None else None))
        got.set()

    sub = session.declare_subscriber(link.keys.command, on_command)
    try:
        time.sleep(0.2)
        link.wait_state(cmd_seq=link.send(home), timeout_s=1.0)
        assert got.wait(5.0), "the reader saw no command"
        raw, attachment = seen[-1]
        last = msgpack.unpackb(raw)
        stale0 = link.health().counters.get("rejected/stale", 0)
        for k in range(6):
            forged = {**last, "s": last["s"] + 1 + k, "ns": time.time_ns() + 3600 * 10**9}
            session.put(link.keys.command, msgpack.packb(forged), attachment=attachment)
        time.sleep(0.05)
        for _ in range(50):
            link.wait_state(cmd_seq=link.send(home), timeout_s=0.1)
        return link.health().counters.get("rejected/stale", 0) - stale0
    finally:
        sub.undeclare()


def attack_phase(duration_s: float, priority: int = 0, switch_ms: float = 0.0) -> dict[str, Any]:
    """The holder's round trips without and under the floods, and ``stale_after_forged``."""
    ep = free_endpoint()
    out: dict[str, Any] = {}
    with (
        child(server_command(ep, 100, priority, switch_ms)),
        connect(ep) as session,
        connect(ep) as reader,
    ):
        link = RobotLink(session, client_id="bench-holder")
        if not link.wait_for_server(30.0):
            raise RuntimeError("server did not come up")
        home = np.asarray(link.info(timeout_s=10.0).q_home)
        assert link.acquire(duration_ms=5000).granted
        before = link.health().counters
        out["rtt_ms_no_flood"], _ = command_round_trips(link, home, duration_s)
        out["rtt_ms_flood"], out["flood_rate"] = _flooded_round_trips(
            ep, link, home, "small", duration_s
        )
        out["rtt_ms_big_flood"], out["big_flood_rate"] = _flooded_round_trips(
            ep, link, home, "big", duration_s
        )
        out["stale_after_forged"] = _stale_after_forged(reader, link, home)
        after = link.health().counters
        out["rejected"] = {
            k: v - before.get(k, 0) for k, v in after.items() if k.startswith("rejected/")
        }
        link.release()
        link.close()
    return out
