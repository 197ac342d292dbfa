"""Streaming a completion to the robot, one target per control period, interruptible.

:func:`~telesdm.intent.assist.path.plan_path` (re-exported here) makes the joint path,
velocity- and acceleration-limited. :class:`AssistRun` sends it through a
:class:`~telesdm.protocol.robot_link.RobotLink` that holds the lease, one target per received state,
and stops early when asked to (cancel, lease lost). :class:`CompletionPlan` records what one
completion streams.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from telesdm.intent.assist.path import plan_path

__all__ = ["AssistRun", "CompletionPlan", "plan_path"]


@dataclass(frozen=True)
class CompletionPlan:
    """What one completion streams.

    Attributes:
        task: The task completed.
        q_start: The joints it starts from, shape (n_joints,), rad.
        keyframes: The memory's completion, clipped to the joint limits, shape (n, n_joints).
        path: The targets from :func:`plan_path`, shape (n_steps, n_joints), one per period.
        dt_s: The control period, s.
    """

    task: str
    q_start: np.ndarray
    keyframes: np.ndarray
    path: np.ndarray
    dt_s: float


class AssistRun:
    """One completion run in its own thread.

    Args:
        send_and_wait: Sends one target and waits for the next state; returns that state's
            joints (n_joints,) or ``None`` if none came.
        path: Targets from :func:`plan_path`, shape (n_steps, n_joints).
        settle_steps: Extra periods the last target is held (the tool settles on the object).
        on_state: Called with every state received (the caller checks contact there).
        should_stop: Polled every period; a reason (str) ends the run early.
        period_s: Control period: one target per period, paced by the clock (a server may
            answer each command with a state at once).
    """

    def __init__(
        self,
        send_and_wait: Callable[[np.ndarray], Any],
        path: np.ndarray,
        settle_steps: int,
        on_state: Callable[[Any], bool],
        should_stop: Callable[[], str | None],
        period_s: float = 0.01,
    ) -> None:
        self._send = send_and_wait
        self.path = path
        self.settle_steps = settle_steps
        self._on_state = on_state
        self._should_stop = should_stop
        self.period_s = float(period_s)
        self.result: str = "running"
        self.detail = ""
        self._thread = threading.Thread(target=self._run, name="assist", daemon=True)

    def start(self) -> AssistRun:
        """Start streaming."""
        self._thread.start()
        return self

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for the run to end."""
        self._thread.join(timeout_s)

    @property
    def running(self) -> bool:
        """Whether the run is still streaming."""
        return self._thread.is_alive()

    def _run(self) -> None:
        targets = list(self.path) + [self.path[-1]] * self.settle_steps
        misses = 0
        next_t = time.monotonic()
        for i, q in enumerate(targets):
            next_t += self.period_s
            time.sleep(max(0.0, next_t - time.monotonic()))
            why = self._should_stop()
            if why:
                self.result, self.detail = "cancelled", why
                return
            st = self._send(q)
            if st is None:
                misses += 1
                if misses > 20:
                    self.result, self.detail = "failed", "no state from the server"
                    return
                continue
            misses = 0
            if self._on_state(st) and i >= len(self.path) - 1:
                break
        self.result = "done"
