"""The header every message carries (robot id, the sender's sequence number, a stamp).

A sender keeps one :class:`Headers` per message stream and unpacks its next header into each
message it makes: ``ArmState(**states.next(), q=...)``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypedDict

from telesdm.protocol.keys import now_ns

__all__ = ["Header", "Headers"]


class Header(TypedDict):
    """The header fields of a :class:`~telesdm.protocol.Message`, as keyword arguments."""

    robot: str
    seq: int
    stamp_ns: int


class Headers:
    """The headers of one sender's message stream: its robot, increasing ``seq``, fresh stamps.

    Args:
        robot: Robot id of every header.
        clock_ns: Source of the stamps, Unix ns (default: the wall clock, :func:`now_ns`).

    Example:
        >>> states = Headers("pa10", clock_ns=lambda: 7)
        >>> states.next()
        {'robot': 'pa10', 'seq': 1, 'stamp_ns': 7}
        >>> states.at(0)["seq"], states.seq
        (0, 1)
    """

    def __init__(self, robot: str, *, clock_ns: Callable[[], int] = now_ns) -> None:
        self.robot = robot
        self._clock = clock_ns
        self._lock = threading.Lock()
        self._seq = 0

    @property
    def seq(self) -> int:
        """The ``seq`` of the last header :meth:`next` gave (0 before the first)."""
        return self._seq

    def next(self) -> Header:
        """The header of the stream's next message: ``seq`` one higher, stamped now.

        Thread-safe: two threads sending on one stream never get the same ``seq``.
        """
        with self._lock:
            self._seq += 1
            seq = self._seq
        return {"robot": self.robot, "seq": seq, "stamp_ns": self._clock()}  # a literal: fast

    def at(self, seq: int) -> Header:
        """A header with the given ``seq``, stamped now; the stream's numbering does not move.

        For a reply that echoes its request's ``seq``, a one-off message (``seq`` 0), or a
        message about another stream's message (the server's health names its last state).
        """
        return {"robot": self.robot, "seq": seq, "stamp_ns": self._clock()}
