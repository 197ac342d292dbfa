"""How late a message from another machine arrives, without trusting that machine's clock.

Two clocks differ by an unknown offset, so ``receive - stamp`` is that offset plus the
latency, not an age. :class:`DelayFloor` keeps the lowest ``receive - stamp`` of one sender
(its offset plus the latency floor) and reports each message's lateness above it: a constant
offset cancels out. Only the lease holder's authenticated messages feed it; a stamp far ahead
lowers it only when the next ones agree. See "Clocks across machines" in ``docs/server.md``.
"""

from __future__ import annotations

from collections import deque

__all__ = ["CONFIRM_MESSAGES", "DRIFT_PPM", "MAX_DROP_NS", "SMALL_DROP_NS", "DelayFloor"]

DRIFT_PPM = 500.0
"""How fast the floor may rise, parts per million of elapsed time: above the rate error of an
undisciplined quartz clock (tens of ppm); after a 1 s stall it has risen by only 0.5 ms."""

SMALL_DROP_NS = 1_000_000
"""How far one message alone may lower the floor (1 ms: latency jitter)."""

CONFIRM_MESSAGES = 3
"""A larger drop needs this many consecutive messages below the floor; it goes to the highest
of their delays, the level they all support (a clock that stepped forward)."""

MAX_DROP_NS = 50_000_000
"""How far one message may lower the floor even then (50 ms): a clock step of a second is
followed within about 20 messages; the sender's own wild stamps, six in a row, lower it by
at most 2 ms + 4 x 50 ms, less than the 500 ms that make a command stale."""


class DelayFloor:
    """The lowest ``receive - stamp`` of one sender's messages, and each message's lateness.

    Args:
        drift_ppm: How fast the floor may rise, parts per million of elapsed receive time.
        max_drop_ns: How far one message may lower the floor, ns, once confirmed.
        small_drop_ns: How far one message may lower it alone, ns.
        confirm: Consecutive early messages that confirm a larger drop.

    Example:
        >>> floor = DelayFloor(drift_ppm=0.0)
        >>> floor.lateness_ns(recv_ns=5_000_000_000, stamp_ns=15_000_000_000)  # 10 s ahead
        0
        >>> floor.lateness_ns(recv_ns=5_020_000_000, stamp_ns=15_010_000_000)  # 10 ms later
        10000000
    """

    def __init__(
        self,
        *,
        drift_ppm: float = DRIFT_PPM,
        max_drop_ns: int = MAX_DROP_NS,
        small_drop_ns: int = SMALL_DROP_NS,
        confirm: int = CONFIRM_MESSAGES,
    ) -> None:
        self.drift = drift_ppm * 1e-6
        self.max_drop_ns = max_drop_ns
        self.small_drop_ns = small_drop_ns
        self._floor_ns: int | None = None
        self._at_ns = 0
        self._recent: deque[int] = deque(maxlen=confirm)  # delays of the latest messages

    @property
    def floor_ns(self) -> int | None:
        """The current floor (sender offset + latency floor), ns; ``None`` before a message."""
        return self._floor_ns

    def reset(self) -> None:
        """Forget the sender (a new lease, possibly another machine)."""
        self._floor_ns = None
        self._recent.clear()

    def lateness_ns(self, recv_ns: int, stamp_ns: int) -> int:
        """How much later than the floor a message arrives, ns, and update the floor with it.

        Args:
            recv_ns: When it was received, on the receiver's monotonic clock, ns.
            stamp_ns: The sender's stamp, on the sender's clock, ns.

        Returns:
            Its lateness: ``(recv_ns - stamp_ns) - floor``; 0 for the first message (it
            defines the floor), negative for a message faster than all before it.
        """
        delay = recv_ns - stamp_ns
        self._recent.append(delay)
        if self._floor_ns is None:
            self._floor_ns, self._at_ns = delay, recv_ns
            return 0
        floor = self._floor_ns + int(self.drift * max(recv_ns - self._at_ns, 0))
        lowest = floor - self.small_drop_ns  # alone, a message moves the floor by jitter only
        if len(self._recent) == self._recent.maxlen and max(self._recent) < floor:
            lowest = min(lowest, max(max(self._recent), floor - self.max_drop_ns))
        self._floor_ns = max(min(floor, delay), lowest)
        self._at_ns = recv_ns
        return delay - floor
