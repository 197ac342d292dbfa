"""The IK of the tick pipeline: the full pose if it can, the tool position if not, else nothing.

Each solve is warm-started from the last solution (``GradientDescentIK.track``). A full pose out
of reach from this branch (joint limits, wrist singularity) falls back to the tool position with
the orientation it can have; a result still farther than ``accept_pos_err_m`` is refused, and the
loop keeps its last good command.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from telesdm.client.stats import TeleopStats
from telesdm.errors import TelesdmError

__all__ = ["FallbackIK"]

log = logging.getLogger(__name__)


class FallbackIK:
    """Track tool poses with an IK solver, counting what happened in ``stats``.

    Args:
        ik: A solver with ``track(pos, rot | None, q_init) -> result`` (``q``, ``converged``,
            ``pos_err_m``), e.g. :class:`~telesdm.kinematics.GradientDescentIK`.
        stats: Counts ``ik_position_only`` and ``ik_rejected``, records ``ik_ms``.
        track_orientation: Solve for the full pose first (else the position only).
        accept_pos_err_m: A result without convergence and a position error above this, metres,
            is refused.

    Attributes:
        q_warm: The joint configuration the next solve starts from, shape (n_joints,), rad.
    """

    def __init__(
        self,
        ik: Any,
        stats: TeleopStats,
        track_orientation: bool = True,
        accept_pos_err_m: float = 0.01,
    ) -> None:
        self.ik = ik
        self.stats = stats
        self.track_orientation = track_orientation
        self.accept_pos_err_m = accept_pos_err_m
        self.q_warm: np.ndarray | None = None

    def restart(self, q: np.ndarray) -> None:
        """Start the next solve from ``q`` (the arm's pose after an anchor or a reconnect)."""
        self.q_warm = np.asarray(q, float).copy()

    def solve(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray | None:
        """Joints reaching tool ``pos`` (3,), metres, and ``rot`` (3, 3); ``None`` if refused."""
        t0 = time.perf_counter()
        try:
            res = self.ik.track(pos, rot if self.track_orientation else None, q_init=self.q_warm)
        except TelesdmError as exc:
            self.stats.count("ik_rejected")
            log.warning("IK refused the target: %s", exc)
            return None
        if not res.converged and self.track_orientation:
            res_pos = self.ik.track(pos, None, q_init=self.q_warm)
            if res_pos.converged:
                self.stats.count("ik_position_only")
                res = res_pos
        self.stats.ik_ms.append((time.perf_counter() - t0) * 1e3)
        if not res.converged and res.pos_err_m > self.accept_pos_err_m:
            self.stats.count("ik_rejected")
            return None
        self.q_warm = np.asarray(res.q, float)
        return self.q_warm.copy()
