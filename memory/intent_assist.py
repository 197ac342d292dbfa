"""Streaming a completion to the robot: smooth, velocity-limited, interruptible.

:func:`plan_path` turns the SDM's completion (keyframes in joint space) into a dense joint
path at the control rate: the polyline from the current pose through the keyframes is followed
at a speed that ramps up and down (a trapezoidal profile along the arc length) and never lets
any joint exceed ``v_max``. :class:`AssistRun` sends that path through a
:class:`~telesdm.server.link.RobotLink` that holds the lease, one target per received state,
and stops early when asked to (cancel, the operator taking over).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["AssistRun", "plan_path"]


def plan_path(
    q_start: np.ndarray,
    keyframes: np.ndarray,
    v_max: np.ndarray,
    dt_s: float,
    accel_time_s: float = 0.4,
) -> np.ndarray:
    """A dense joint path from ``q_start`` through ``keyframes``.

    Args:
        q_start: Current joint angles, shape (n_joints,), rad.
        keyframes: Completion keyframes, shape (n, n_joints), rad.
        v_max: Joint speed limits, shape (n_joints,), rad/s (use a fraction of the robot's).
        dt_s: Control period, s.
        accel_time_s: Time to ramp the speed up (and down).

    Returns:
        Targets, one per control period, array of shape (n_steps, n_joints); the last row is
        the last keyframe.
    """
    pts = np.vstack([q_start[None], keyframes])
    seg = np.diff(pts, axis=0)
    # Time each segment needs at full speed: the slowest joint decides.
    seg_t = np.max(np.abs(seg) / v_max, axis=1)
    total = float(seg_t.sum())
    if total <= 0:
        return pts[-1:].copy()
    ramp = min(accel_time_s, total / 2)
    duration = total + ramp  # trapezoid: same area as the full-speed time
    t = np.arange(dt_s, duration + dt_s, dt_s)
    # Progress in "full-speed seconds" along the path (integral of the trapezoidal speed).
    s = np.where(
        t < ramp,
        0.5 * t**2 / ramp,
        np.where(t < duration - ramp, t - 0.5 * ramp, total - 0.5 * (duration - t) ** 2 / ramp),
    )
    s = np.clip(s, 0.0, total)
    knots = np.concatenate([[0.0], np.cumsum(seg_t)])
    out = np.stack([np.interp(s, knots, pts[:, j]) for j in range(pts.shape[1])], axis=1)
    out[-1] = pts[-1]
    return out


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
