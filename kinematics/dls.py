"""Damped-least-squares IK (Wampler 1986; Nakamura & Hanafusa 1986), the comparison solver.

Each iteration steps ``dq = J^T W^1/2 (W^1/2 J J^T W^1/2 + lambda^2 I)^-1 W^1/2 err`` (fixed
lambda, at most ``max_step_rad``, clipped into the limits); the :class:`IKSolver` interface.

>>> model = RobotModel.pa10()
>>> DampedLeastSquaresIK(model).solve(model.fk(model.q_home + 0.1)[0]).converged
True
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from telesdm.errors import ConfigError
from telesdm.kinematics import _descent
from telesdm.kinematics.model import RobotModel
from telesdm.kinematics.solver import IKSolver, _Raw

__all__ = ["DLSConfig", "DampedLeastSquaresIK"]


@dataclass(frozen=True, kw_only=True)
class DLSConfig:
    """Parameters of :class:`DampedLeastSquaresIK`."""

    pos_tol_m: float = field(default=1e-4, metadata={"help": "position tolerance, m"})
    rot_tol_rad: float = field(default=1e-3, metadata={"help": "orientation tolerance, rad"})
    rot_weight_m_per_rad: float = field(default=0.1, metadata={"help": "orientation weight, m/rad"})
    damping_m: float = field(default=0.01, metadata={"help": "damping lambda, m"})
    max_step_rad: float = field(default=0.5, metadata={"help": "largest joint step, rad"})
    max_iters: int = field(default=40, metadata={"help": "iterations per cold-start attempt"})
    track_max_iters: int = field(default=20, metadata={"help": "iterations per tracking call"})
    track_extrapolate: bool = field(
        default=True, metadata={"help": "tracking starts from q + (q - q_prev)"}
    )
    n_restarts: int = field(default=30, metadata={"help": "random restarts of a cold start"})
    max_time_ms: float | None = field(default=None, metadata={"help": "restart time limit, ms"})

    def __post_init__(self) -> None:
        for name in (
            "pos_tol_m",
            "rot_tol_rad",
            "rot_weight_m_per_rad",
            "damping_m",
            "max_step_rad",
        ):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"DLSConfig.{name}", getattr(self, name), "must be > 0")
        for name in ("max_iters", "track_max_iters"):
            if getattr(self, name) < 1:
                raise ConfigError(f"DLSConfig.{name}", getattr(self, name), "must be >= 1")
        if self.n_restarts < 0:
            raise ConfigError("DLSConfig.n_restarts", self.n_restarts, "must be >= 0")


class DampedLeastSquaresIK(IKSolver):
    """Damped-least-squares IK behind the :class:`IKSolver` interface.

    Args:
        model: The arm.
        config: Parameters; default :class:`DLSConfig()`.
        seed: Seed of the random restarts.
    """

    def __init__(self, model: RobotModel, config: DLSConfig | None = None, seed: int = 0) -> None:
        super().__init__(model, seed=seed)
        self.config = config or DLSConfig()
        self._use_settings(self.config)

    def _attempt(
        self, q0: np.ndarray, pos: np.ndarray, rot: np.ndarray, use_rot: bool, max_iters: int
    ) -> _Raw:
        cfg, model = self.config, self.model
        return _descent.damped_least_squares(  # type: ignore[no-any-return]
            q0,
            model.q_min,
            model.q_max,
            *model.chain,
            pos,
            rot,
            use_rot,
            cfg.rot_weight_m_per_rad,
            cfg.pos_tol_m,
            cfg.rot_tol_rad,
            max_iters,
            cfg.damping_m,
            cfg.max_step_rad,
        )
