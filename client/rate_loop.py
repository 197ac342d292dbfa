"""Call a function at a fixed rate, in the caller's thread or a background one.

A late call does not make the next ones hurry: after an overrun the schedule restarts from now.
A background thread that dies keeps its exception in :attr:`RateLoop.error` and hands it to a
clean-up callback (the teleop loop releases the lease and zeroes the force there).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

__all__ = ["RateLoop"]

log = logging.getLogger(__name__)


class RateLoop:
    """Run ``step`` at ``rate_hz``.

    Args:
        step: Called once per period.
        rate_hz: Calls per second.
        name: Name of the background thread (and of the log line when it dies).
        on_error: Called in the dying thread with the exception that ended it.

    Attributes:
        error: Why the background thread died (``None`` while it runs or after a clean stop).

    Example:
        >>> calls = []
        >>> RateLoop(lambda: calls.append(1), rate_hz=1000.0).run(until=lambda: len(calls) == 3)
        >>> len(calls)
        3
    """

    def __init__(
        self,
        step: Callable[[], object],
        rate_hz: float,
        name: str = "loop",
        on_error: Callable[[BaseException], None] | None = None,
    ) -> None:
        self.step = step
        self.rate_hz = rate_hz
        self.name = name
        self.on_error = on_error
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def run(self, duration_s: float | None = None, until: Callable[[], bool] | None = None) -> None:
        """Run in this thread until :meth:`stop`, ``duration_s`` passed or ``until()``."""
        period = 1.0 / self.rate_hz
        t_end = None if duration_s is None else time.monotonic() + duration_s
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.step()
            if until is not None and until():
                return
            if t_end is not None and time.monotonic() >= t_end:
                return
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.monotonic()

    def start(self) -> None:
        """Run in a background (daemon) thread until :meth:`stop`."""
        self.error = None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the loop (a later :meth:`run` returns at once until :meth:`start`)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None

    @property
    def running(self) -> bool:
        """Whether the background thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        try:
            self.run()
        except Exception as exc:
            log.exception("%s loop died", self.name)
            self.error = exc
            if self.on_error is not None:
                self.on_error(exc)
