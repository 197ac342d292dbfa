"""Tell a robot server restart from the state stream the loop receives.

A pause in arrival alone is no outage (a stalled client, or a lockstep server waiting for
commands, misses no state): a gap longer than ``gap_s`` with states missed, or a state counter
going backwards, is. The loop then re-anchors at the new arm pose; the link re-acquires the lease.
"""

from __future__ import annotations

__all__ = ["RestartDetector"]


class RestartDetector:
    """Watch the state counter (``ArmState.seq``) and its arrival times.

    Args:
        gap_s: A silence longer than this, with states missed, means the server went away.
            Times are ``time.monotonic()`` seconds; 0 stands for "never".

    Example:
        >>> det = RestartDetector(gap_s=0.5)
        >>> det.arrived(1, now_s=0.0), det.accept(1, now_s=0.0)
        (None, False)
        >>> det.arrived(2, now_s=0.1), det.accept(2, now_s=0.1)  # the next state: no restart
        (None, False)
        >>> det.arrived(1, now_s=0.2), det.accept(1, now_s=0.2)  # the counter went back
        (None, True)
    """

    def __init__(self, gap_s: float) -> None:
        self.gap_s = gap_s
        self._last_rx_s = 0.0
        self._last_rx_seq = 0
        self._gap = False
        self._last_seq = -1
        self._last_accept_s = 0.0

    def arrived(self, seq: int, now_s: float) -> None:
        """Every state as it arrives (the link's state thread)."""
        missed = seq > self._last_rx_seq + 1
        if self._last_rx_s and now_s - self._last_rx_s > self.gap_s and missed:
            self._gap = True
        self._last_rx_s, self._last_rx_seq = now_s, seq

    def is_new(self, seq: int) -> bool:
        """Whether state ``seq`` has not been accepted yet."""
        return seq != self._last_seq

    def accept(self, seq: int, now_s: float) -> bool:
        """The loop uses state ``seq``. Returns whether the server restarted since the last one
        it used (never on the first state, nor on the same state again)."""
        restarted = seq < self._last_seq or self._gap
        self._gap = False
        seen = self._last_seq != -1
        is_new = self.is_new(seq)
        self._last_seq, self._last_accept_s = seq, now_s
        return seen and restarted and is_new

    def silent(self, now_s: float) -> bool:
        """No state used for longer than ``gap_s`` (after a first one)."""
        return bool(self._last_accept_s) and now_s - self._last_accept_s > self.gap_s
