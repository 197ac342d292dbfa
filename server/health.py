"""Health: named counters, and loop figures (publish lateness = jitter, loop work time, CPU).

:class:`Counters` counts events by name (commands accepted, rejected by reason, ...).
:class:`LoopStats` keeps a bounded window of per-tick figures and turns them into the
``figures`` of a :class:`~telesdm.protocol.Health` message.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque

import numpy as np

__all__ = ["Counters", "LoopStats"]


class Counters:
    """Thread-safe named counters (``accepted``, ``rejected/<reason>``, ``overruns``, ...)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._c: Counter[str] = Counter()

    def add(self, name: str, n: int = 1) -> None:
        """Add ``n`` to counter ``name``."""
        with self._lock:
            self._c[name] += n

    def get(self, name: str) -> int:
        """Current value of ``name`` (0 if never counted)."""
        with self._lock:
            return self._c[name]

    def snapshot(self) -> dict[str, int]:
        """A copy of all counters."""
        with self._lock:
            return dict(self._c)

    def rejected(self) -> dict[str, int]:
        """Rejections by reason."""
        with self._lock:
            return {k[9:]: v for k, v in self._c.items() if k.startswith("rejected/")}


class LoopStats:
    """Rolling statistics of the server loop.

    Args:
        window: How many recent ticks the percentiles cover.
    """

    def __init__(self, window: int = 2000) -> None:
        self.lateness_s: deque[float] = deque(maxlen=window)
        self.work_s: deque[float] = deque(maxlen=window)
        self.reset()

    def reset(self, states_published: int = 0) -> None:
        """Forget everything; call from the loop thread when it starts (its CPU clock)."""
        self.lateness_s.clear()
        self.work_s.clear()
        self._wall0 = time.perf_counter()
        self._cpu0 = time.process_time()
        self._thread_cpu0 = time.thread_time()
        self._states0 = states_published

    def tick(self, lateness_s: float, work_s: float) -> None:
        """Record one periodic tick: how late it woke and how long its work took (s)."""
        self.lateness_s.append(lateness_s)
        self.work_s.append(work_s)

    def figures(self, states_published: int) -> dict[str, float]:
        """Figures since the previous call (CPU, rate) and over the window (percentiles).

        Must be called from the loop thread (``loop_cpu_percent`` is that thread's CPU time).
        """
        wall, cpu, tcpu = time.perf_counter(), time.process_time(), time.thread_time()
        dt = max(wall - self._wall0, 1e-9)
        out = {
            "process_cpu_percent": 100.0 * (cpu - self._cpu0) / dt,
            "loop_cpu_percent": 100.0 * (tcpu - self._thread_cpu0) / dt,
            "state_rate_hz": (states_published - self._states0) / dt,
        }
        self._wall0, self._cpu0, self._thread_cpu0 = wall, cpu, tcpu
        self._states0 = states_published
        if self.lateness_s:
            late_ms = np.asarray(self.lateness_s) * 1e3
            work_ms = np.asarray(self.work_s) * 1e3
            out |= {
                "publish_jitter_p50_ms": float(np.percentile(late_ms, 50)),
                "publish_jitter_p99_ms": float(np.percentile(late_ms, 99)),
                "publish_jitter_max_ms": float(late_ms.max()),
                "loop_work_p50_ms": float(np.percentile(work_ms, 50)),
                "loop_work_p99_ms": float(np.percentile(work_ms, 99)),
            }
        return out
