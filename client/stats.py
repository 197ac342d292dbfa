"""What a teleop loop did: its counters, IK times, tick gaps, and the command -> state latency.

The latency of a command is the time from sending it to the first state whose ``controller`` is
this client and whose ``cmd_seq`` is the command's; states of another client's commands, which
carry that client's ``cmd_seq``, are not counted.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np

__all__ = ["LATE_PERIODS", "CommandLatency", "TeleopStats"]

LATE_PERIODS = 2.0
"""A tick that begins more than this many control periods after the one before is late."""


@dataclass
class TeleopStats:
    """What the loop did, for the viewer, the health message and the tests.

    Attributes:
        counters: ``ticks``, ``sent``, ``no_sample``, ``invalid_sample``, ``deadman``,
            ``clutched``, ``ik_position_only`` (full pose out of reach: position tracked),
            ``ik_rejected``, ``no_lease``, ``reconnects``, ``state_gaps`` (a silence of the
            states that was no restart: the same server, the lease held), ``takeover_tries``
            (cancel + acquire sent), ``takeovers`` (lease taken back); overload:
            ``late_ticks`` (a tick began more than :data:`LATE_PERIODS` periods after the one
            before), ``overruns`` (a tick's work took longer than its period).
        latency_ms: Recent command -> state latencies, milliseconds.
        ik_ms: Recent IK solve times, milliseconds.
        tick_gap_ms: Recent times from one tick's start to the next one's, milliseconds.
        max_tick_gap_ms: The longest of them since the start, milliseconds.
        last_invalid: Reason the last invalid sample was ignored.
        connected: States are arriving.
    """

    counters: dict[str, int] = field(default_factory=dict)
    latency_ms: deque[float] = field(default_factory=lambda: deque(maxlen=1000))
    ik_ms: deque[float] = field(default_factory=lambda: deque(maxlen=1000))
    tick_gap_ms: deque[float] = field(default_factory=lambda: deque(maxlen=1000))
    max_tick_gap_ms: float = 0.0
    last_invalid: str = ""
    connected: bool = False

    def count(self, name: str, n: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + n

    def overload(self) -> str:
        """One line on how overloaded the loop was (``""`` while at most one tick in a hundred
        was late and at most one in a hundred overran: a first plan, a hiccup).

        >>> stats = TeleopStats(counters={"ticks": 200, "late_ticks": 12, "overruns": 3})
        >>> stats.max_tick_gap_ms = 180.0
        >>> stats.overload()
        'overloaded: 12 of 200 ticks late, 3 overruns, longest gap 180 ms'
        """
        late, over = self.counters.get("late_ticks", 0), self.counters.get("overruns", 0)
        ticks = self.counters.get("ticks", 0)
        if max(late, over) <= max(1, ticks // 100):
            return ""
        return (
            f"overloaded: {late} of {ticks} ticks late, {over} overruns, "
            f"longest gap {self.max_tick_gap_ms:.0f} ms"
        )

    def latency_p50_ms(self) -> float:
        """Median of the recent latencies (NaN before the first)."""
        return float(np.median(self.latency_ms)) if self.latency_ms else float("nan")


class CommandLatency:
    """Match the states to this client's commands in flight and record the latencies.

    :meth:`sent` runs on the loop's thread, :meth:`on_state` on the link's state thread: the
    commands in flight are a lock-protected deque, oldest first.

    Args:
        client_id: This client's id (the ``controller`` of the states of its commands).
        out: Where the latencies go, milliseconds (``TeleopStats.latency_ms``).
        max_in_flight: Commands remembered; older ones are forgotten unanswered.

    Example:
        >>> lat = CommandLatency("op", deque())
        >>> lat.sent(7, t_sent_s=1.0)
        >>> lat.on_state("someone-else", cmd_seq=7, now_s=1.002)  # not our command
        >>> lat.on_state("op", cmd_seq=7, now_s=1.002)
        >>> [round(ms, 3) for ms in lat.out]
        [2.0]
    """

    def __init__(self, client_id: str, out: deque[float], max_in_flight: int = 200) -> None:
        self.client_id = client_id
        self.out = out
        self._in_flight: deque[tuple[int, float]] = deque(maxlen=max_in_flight)  # (seq, t_sent_s)
        self._lock = threading.Lock()

    @property
    def last_sent(self) -> int | None:
        """Sequence number of the newest command in flight, or ``None``."""
        with self._lock:
            return self._in_flight[-1][0] if self._in_flight else None

    def sent(self, seq: int, t_sent_s: float) -> None:
        """Command ``seq`` left at ``t_sent_s`` (``time.perf_counter()``, seconds)."""
        with self._lock:
            self._in_flight.append((seq, t_sent_s))

    def on_state(self, controller: str, cmd_seq: int, now_s: float) -> None:
        """A state arrived at ``now_s`` reflecting ``controller``'s command ``cmd_seq``."""
        if controller != self.client_id:
            return  # cmd_seq counts another client's commands
        t_sent = None
        with self._lock:
            while self._in_flight and self._in_flight[0][0] <= cmd_seq:
                seq, t = self._in_flight.popleft()
                if seq == cmd_seq:
                    t_sent = t
        if t_sent is not None:
            self.out.append((now_s - t_sent) * 1e3)
