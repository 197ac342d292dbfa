"""One progress line for a long job (``telesdm record``): run k/N, time spent, time left.

On a terminal :class:`ProgressLine` redraws a single line in place, and log records printed to
the same stream meanwhile go above it (the line is cleared, the record printed, the line drawn
again), so they never break it. Elsewhere (a pipe, a log file) it logs a line every ``every``
steps instead.
"""

from __future__ import annotations

import logging
import sys
import time
from typing import Any, TextIO

__all__ = ["ProgressLine", "duration"]

log = logging.getLogger(__name__)


def duration(seconds: float) -> str:
    """``seconds`` as ``m:ss`` (or ``h:mm:ss``).

    Example:
        >>> duration(75.4), duration(3725)
        ('1:15', '1:02:05')
    """
    s = round(max(0.0, seconds))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressLine:
    """``what k/N · note · m:ss spent · ~m:ss left``, kept on one line.

    Args:
        total: Steps in all (N).
        done: Steps already done before this one started (a resumed job): counted in k, not in
            the time left.
        what: What a step is, e.g. ``"recording run"``.
        stream: Where the line goes (default: ``sys.stderr``).
        tty: Redraw in place (default: whether ``stream`` is a terminal); else log a line
            every ``every`` steps.
        every: Steps between two log lines when not on a terminal.

    A context manager: on exit the line is finished with a newline and the log handlers are
    as they were.
    """

    def __init__(
        self,
        total: int,
        done: int = 0,
        what: str = "step",
        stream: TextIO | None = None,
        tty: bool | None = None,
        every: int = 10,
    ) -> None:
        self.total, self.done, self.what = int(total), int(done), what
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(self.stream.isatty()) if tty is None else tty
        self.every = max(1, int(every))
        self._first = self.done
        self._t0 = time.monotonic()
        self._text = ""
        self._patched: list[tuple[logging.Handler, Any]] = []
        if self.tty:
            self._keep_log_records_above()

    def __enter__(self) -> ProgressLine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def text(self, note: str = "") -> str:
        """The line now (``note``: what the last step was)."""
        spent = time.monotonic() - self._t0
        steps = self.done - self._first
        left = (
            "" if steps == 0 else f" · ~{duration(spent / steps * (self.total - self.done))} left"
        )
        note = f" · {note}" if note else ""
        return f"{self.what} {self.done}/{self.total}{note} · {duration(spent)} spent{left}"

    def update(self, done: int | None = None, note: str = "") -> None:
        """One more step done (or ``done`` in all); redraw (or log) the line."""
        self.done = self.done + 1 if done is None else int(done)
        self._text = self.text(note)
        if self.tty:
            self._draw()
        elif self.done % self.every == 0 or self.done == self.total:
            log.info("%s", self._text)

    def close(self) -> None:
        """Finish the line and give the log handlers back."""
        for handler, emit in self._patched:
            handler.emit = emit  # type: ignore[method-assign]
        self._patched.clear()
        if self.tty and self._text:
            self.stream.write("\n")
            self.stream.flush()
            self._text = ""

    def _draw(self) -> None:
        self.stream.write("\r\x1b[K" + self._text)
        self.stream.flush()

    def _keep_log_records_above(self) -> None:
        """Make every root log handler that writes to our stream clear the line first and draw
        it again after the record."""
        for handler in logging.getLogger().handlers:
            if getattr(handler, "stream", None) is not self.stream:
                continue
            emit = handler.emit

            def emit_above(record: logging.LogRecord, emit: Any = emit) -> None:
                if self._text:
                    self.stream.write("\r\x1b[K")
                emit(record)
                if self._text:
                    self._draw()

            handler.emit = emit_above  # type: ignore[method-assign]
            self._patched.append((handler, emit))
