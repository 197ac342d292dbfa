"""The teleop loop's parts on their own: restart detection, latency matching, the rate loop."""

from __future__ import annotations

import threading
from collections import deque

import pytest

from telesdm.client.rate_loop import RateLoop
from telesdm.client.reconnect import RestartDetector
from telesdm.client.stats import CommandLatency


def test_a_pause_without_missed_states_is_no_restart() -> None:
    """A lockstep server waits for commands: a long pause, but the counter continues."""
    det = RestartDetector(gap_s=0.5)
    for seq, t in ((1, 10.0), (2, 10.01), (3, 15.0)):
        det.arrived(seq, t)
        assert not det.accept(seq, t)


def test_a_gap_with_missed_states_is_a_restart_once() -> None:
    det = RestartDetector(gap_s=0.5)  # times: time.monotonic(), never 0
    det.arrived(1, 10.0)
    assert not det.accept(1, 10.0)
    det.arrived(40, 12.0)  # 2 s of silence, 38 states never seen
    assert det.accept(40, 12.0)
    det.arrived(41, 12.01)
    assert not det.accept(41, 12.01)  # reported once


def test_silence_is_measured_from_the_last_state_used() -> None:
    det = RestartDetector(gap_s=0.5)
    assert not det.silent(100.0)  # no state yet: not "silent", just not connected
    det.accept(1, 1.0)
    assert not det.silent(1.4) and det.silent(1.6)
    assert det.is_new(2) and not det.is_new(1)


def test_latency_matches_the_commands_in_flight_in_order() -> None:
    out: deque[float] = deque()
    lat = CommandLatency("op", out)
    for seq in (1, 2, 3):
        lat.sent(seq, t_sent_s=float(seq))
    lat.on_state("op", cmd_seq=2, now_s=2.5)  # command 1 was superseded: forgotten
    assert list(out) == [pytest.approx(500.0)] and lat.last_sent == 3
    lat.on_state("op", cmd_seq=2, now_s=2.6)  # the same state again: not counted twice
    lat.on_state("other", cmd_seq=3, now_s=3.1)  # another client's command 3
    assert len(out) == 1
    lat.on_state("op", cmd_seq=3, now_s=3.25)
    assert list(out) == [pytest.approx(500.0), pytest.approx(250.0)]
    assert lat.last_sent is None


def test_a_dying_rate_loop_keeps_its_error_and_calls_back() -> None:
    died = threading.Event()
    seen: list[BaseException] = []

    def step() -> None:
        raise ValueError("step 1 failed")

    def on_error(exc: BaseException) -> None:
        seen.append(exc)
        died.set()

    loop = RateLoop(step, rate_hz=100.0, name="test", on_error=on_error)
    loop.start()
    assert died.wait(5.0)
    loop.stop()
    assert not loop.running
    assert isinstance(loop.error, ValueError) and seen == [loop.error]


def test_a_stopped_rate_loop_runs_no_step_until_started() -> None:
    calls: list[int] = []
    loop = RateLoop(lambda: calls.append(1), rate_hz=1000.0)
    loop.stop()
    loop.run(duration_s=0.05)
    assert calls == []
    loop.start()
    loop.stop()
    n = len(calls)
    loop.run(until=lambda: len(calls) >= n + 3)  # a stop() after start() stops run() too
    assert len(calls) == n
