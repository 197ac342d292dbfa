"""The interface shared by the IK solvers: :class:`IKResult` and :class:`IKSolver`.

:meth:`IKSolver.solve` is a cold start (``q_init``, then random restarts, best of all attempts);
:meth:`IKSolver.track` is one control tick (warm start from the last solution extrapolated by
its last step, a small budget, no restarts). Every result's ``q`` lies within the joint limits,
also for an unreachable target (then ``converged`` is False and ``q`` is the closest pose found).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from telesdm.kinematics.model import RobotModel, check_rotation, check_vector


@dataclass(slots=True)
class IKResult:
    """Outcome of one IK call.

    Attributes:
        q: Joint angles within the limits, array of shape (n,), rad.
        pos_err_m: Distance between the reached and the target tip position, m.
        rot_err_rad: Angle between the reached and the target orientation, rad (0 if the
            target had no orientation).
        converged: Both errors within the solver's tolerances.
        iterations: Iterations used over all attempts (one FK + Jacobian each).
        restarts: Random restarts used (0: the first attempt sufficed, or tracking).
        perturbations: Random perturbations r_t applied over all attempts (0 for DLS).
    """

    q: np.ndarray
    pos_err_m: float
    rot_err_rad: float
    converged: bool
    iterations: int
    restarts: int = 0
    perturbations: int = 0


_Raw = tuple[np.ndarray, float, float, int, int]


class IKSolver(ABC):
    """Base of the IK solvers: validation, restarts, warm start, best-so-far bookkeeping.

    Attributes:
        q_last: The last result, array of shape (n,), rad.
        track_extrapolate: :meth:`track` predicts the start from the last two results.

    Subclasses implement :meth:`_attempt` (one compiled descent from one start).

    Args:
        model: The arm.
        seed: Seed of the pseudo-random numbers (restarts, perturbations); a solver built with
            the same seed answers the same sequence of calls identically.
    """

    pos_tol_m: float
    rot_tol_rad: float
    n_restarts: int
    max_iters: int
    track_max_iters: int
    max_time_ms: float | None

    def __init__(self, model: RobotModel, seed: int = 0) -> None:
        self.model = model
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self.q_last: np.ndarray = model.q_home.copy()
        self._q_prev: np.ndarray | None = None
        self.track_extrapolate = True
        self._no_rot = np.eye(3)

    _SHARED_SETTINGS = (
        "pos_tol_m",
        "rot_tol_rad",
        "n_restarts",
        "max_iters",
        "track_max_iters",
        "max_time_ms",
        "track_extrapolate",
    )

    def _use_settings(self, cfg: Any) -> None:
        """Take the settings every solver has (:attr:`_SHARED_SETTINGS`) from its config."""
        for name in self._SHARED_SETTINGS:
            setattr(self, name, getattr(cfg, name))

    def solve(
        self,
        target_pos: np.ndarray,
        target_rot: np.ndarray | None = None,
        q_init: np.ndarray | None = None,
    ) -> IKResult:
        """Cold start with random restarts.

        Args:
            target_pos: Target tip position in the base frame, array of shape (3,), m.
            target_rot: Target tip rotation, array of shape (3, 3); None: position only.
            q_init: First start, array of shape (n,), rad; default ``model.q_home``.

        Returns:
            The best result over the first attempt and up to ``n_restarts`` restarts.

        Raises:
            InvalidInputError: wrong shape or NaN/inf in an argument.
        """
        pos, rot, use_rot, q0 = self._check(target_pos, target_rot, q_init, self.model.q_home)
        t_end = None if self.max_time_ms is None else time.perf_counter() + 1e-3 * self.max_time_ms
        best: _Raw | None = None
        iterations = 0
        restarts = 0
        perturbations = 0
        for attempt in range(self.n_restarts + 1):
            start = q0 if attempt == 0 else self._random_start()
            raw = self._attempt(start, pos, rot, use_rot, self.max_iters)
            iterations += raw[3]
            perturbations += raw[4]
            restarts = attempt
            if best is None or self._score(raw, use_rot) < self._score(best, use_rot):
                best = raw
            if self._converged(best, use_rot):
                break
            if t_end is not None and time.perf_counter() > t_end:
                break
        assert best is not None
        self._q_prev = None  # a jump: the next track() must not extrapolate across it
        return self._result(best, use_rot, iterations, restarts, perturbations)

    def track(
        self,
        target_pos: np.ndarray,
        target_rot: np.ndarray | None = None,
        q_init: np.ndarray | None = None,
    ) -> IKResult:
        """One tracking step: warm start, ``track_max_iters`` iterations, no restarts.

        Args:
            target_pos: Target tip position, array of shape (3,), m.
            target_rot: Target tip rotation, array of shape (3, 3); None: position only.
            q_init: The current configuration, array of shape (n,), rad; default: the last
                result of this solver. When it is that last result (None, or the same
                array values), the solver continues the motion: it starts from the
                extrapolated ``q + (q - q_prev)`` (if ``track_extrapolate``), which carries
                the arm through singularities on the branch it was moving along rather than
                reflecting it onto a mirrored one; any other ``q_init`` starts a new
                trajectory from exactly that configuration.

        Raises:
            InvalidInputError: wrong shape or NaN/inf in an argument.
        """
        pos, rot, use_rot, q0 = self._check(target_pos, target_rot, q_init, self.q_last)
        continuing = q0 is self.q_last or np.array_equal(q0, self.q_last)
        if not continuing:
            self._q_prev = None  # a new trajectory: no velocity to extrapolate
        start = q0
        if continuing and self.track_extrapolate and self._q_prev is not None:
            start = 2.0 * q0 - self._q_prev  # predictor q + (q - q_prev); the kernel clips it
        raw = self._attempt(start, pos, rot, use_rot, self.track_max_iters)
        self._q_prev = q0
        return self._result(raw, use_rot, raw[3], 0, raw[4])

    def warm_up(self) -> None:
        """Run one solve and one tracking step, then :meth:`reset`.

        The compiled kernels are built (or loaded from numba's cache) on their first call: a
        few seconds on a fresh install. A control loop calls this before its first tick, so the
        first stylus motion is not the one that waits.
        """
        pos, rot = self.model.fk(self.model.q_home)
        self.solve(pos, rot, q_init=self.model.q_home)
        self.track(pos, rot)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the last solution (back to ``q_home``) and re-seed the random numbers."""
        self.seed = self.seed if seed is None else seed
        self._rng = np.random.default_rng(self.seed)
        self.q_last = self.model.q_home.copy()
        self._q_prev = None

    # -- internals ----------------------------------------------------------------------------

    @abstractmethod
    def _attempt(
        self, q0: np.ndarray, pos: np.ndarray, rot: np.ndarray, use_rot: bool, max_iters: int
    ) -> _Raw:
        """One descent from ``q0``: ``(q_best, pos_err_m, rot_err_rad, iterations, n_perturb)``."""

    def _check(
        self,
        target_pos: np.ndarray,
        target_rot: np.ndarray | None,
        q_init: np.ndarray | None,
        q_default: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, bool, np.ndarray]:
        pos = check_vector("target_pos", target_pos, 3)
        rot = self._no_rot if target_rot is None else check_rotation("target_rot", target_rot)
        q0 = q_default if q_init is None else check_vector("q_init", q_init, self.model.n_joints)
        return pos, rot, target_rot is not None, q0

    def _random_start(self) -> np.ndarray:
        return self.model.random_configurations(self._rng, 1)[0]

    def _score(self, raw: _Raw, use_rot: bool) -> tuple[bool, float]:
        """Ranking of attempts (lower is better): converged ones first, then by the error, with
        orientation weighted by pos_tol_m / rot_tol_rad metres per radian."""
        error = raw[1] + self.pos_tol_m / self.rot_tol_rad * raw[2]
        return (not self._converged(raw, use_rot), error)

    def _converged(self, raw: _Raw, use_rot: bool) -> bool:
        return raw[1] <= self.pos_tol_m and (not use_rot or raw[2] <= self.rot_tol_rad)

    def _result(
        self, raw: _Raw, use_rot: bool, iterations: int, restarts: int, perturbations: int
    ) -> IKResult:
        q = raw[0]
        self.q_last = q
        return IKResult(
            q=q,
            pos_err_m=float(raw[1]),
            rot_err_rad=float(raw[2]),
            converged=self._converged(raw, use_rot),
            iterations=int(iterations),
            restarts=int(restarts),
            perturbations=int(perturbations),
        )
