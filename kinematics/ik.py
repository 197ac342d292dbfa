"""Gradient-descent inverse kinematics after Jockel (2009), App. B.2, Eq. B.1 and B.2.

Each iteration steps against the gradient of the weighted pose error, plus a perturbation when
the search stalls: ``q_{t+1} = clip(q_t - c_t grad e(q_t) + r_t)``, c_t a Levenberg-Marquardt
matrix (``"gauss-newton"``, the default) or a scalar line search (``"none"``); ``"literal"`` is
Eq. B.2 as written (fixed c, r_t at every iteration). See ``docs/kinematics.md``.

>>> model = RobotModel.pa10()
>>> GradientDescentIK(model, seed=0).solve(model.fk(model.q_home + 0.2)[0]).converged
True
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from telesdm.errors import ConfigError
from telesdm.kinematics import _descent
from telesdm.kinematics.model import RobotModel
from telesdm.kinematics.solver import IKResult, IKSolver, _Raw

__all__ = ["GDConfig", "GradientDescentIK", "IKResult"]

Preconditioner = Literal["gauss-newton", "none", "literal"]


@dataclass(frozen=True, kw_only=True)
class GDConfig:
    """Parameters of :class:`GradientDescentIK` (defaults in parentheses in the docs)."""

    pos_tol_m: float = field(default=1e-4, metadata={"help": "position tolerance, m"})
    rot_tol_rad: float = field(default=1e-3, metadata={"help": "orientation tolerance, rad"})
    rot_weight_m_per_rad: float = field(
        default=0.1, metadata={"help": "orientation weight w in the cost, m/rad"}
    )
    preconditioner: Preconditioner = field(
        default="gauss-newton",
        metadata={"help": "step c_t: gauss-newton, none (line search) or literal (Eq. B.2)"},
    )
    literal_c: float = field(
        default=0.5, metadata={"help": "fixed step c of the literal Eq. B.2, rad^2/m^2"}
    )
    literal_eps_rad: float = field(
        default=1e-5, metadata={"help": "epsilon of r_t drawn at every literal iteration, rad"}
    )
    max_iters: int = field(default=40, metadata={"help": "iterations per cold-start attempt"})
    track_max_iters: int = field(default=20, metadata={"help": "iterations per tracking call"})
    track_extrapolate: bool = field(
        default=True, metadata={"help": "tracking starts from q + (q - q_prev)"}
    )
    settle_iters: int = field(
        default=8, metadata={"help": "final iterations without perturbation (epsilon = 0)"}
    )
    eps_rad: float = field(default=0.1, metadata={"help": "perturbation amplitude epsilon, rad"})
    max_perturbations: int = field(default=10, metadata={"help": "perturbations per attempt"})
    damping: float = field(default=1e-3, metadata={"help": "initial mu_0 of the metric, m^2"})
    damping_min: float = field(default=1e-6, metadata={"help": "floor of mu, m^2"})
    damping_max: float = field(default=1e2, metadata={"help": "mu above which a step stalls"})
    stall_ratio: float = field(
        default=1e-3, metadata={"help": "relative cost decrease below which a step stalls"}
    )
    n_restarts: int = field(default=30, metadata={"help": "random restarts of a cold start"})
    max_time_ms: float | None = field(
        default=None, metadata={"help": "stop restarting after this time, ms (None: no limit)"}
    )

    def __post_init__(self) -> None:
        positive = (
            "pos_tol_m",
            "rot_tol_rad",
            "rot_weight_m_per_rad",
            "damping",
            "damping_min",
            "damping_max",
            "literal_c",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"GDConfig.{name}", getattr(self, name), "must be > 0")
        for name in ("max_iters", "track_max_iters"):
            if getattr(self, name) < 1:
                raise ConfigError(f"GDConfig.{name}", getattr(self, name), "must be >= 1")
        for name in ("settle_iters", "max_perturbations", "n_restarts"):
            if getattr(self, name) < 0:
                raise ConfigError(f"GDConfig.{name}", getattr(self, name), "must be >= 0")
        for name in ("eps_rad", "literal_eps_rad"):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"GDConfig.{name}", getattr(self, name), "must be >= 0")
        if self.preconditioner not in ("gauss-newton", "none", "literal"):
            raise ConfigError(
                "GDConfig.preconditioner",
                self.preconditioner,
                "must be 'gauss-newton', 'none' or 'literal'",
            )

    @classmethod
    def eq_b2(cls, **overrides: object) -> GDConfig:
        """Eq. B.2 as written (``preconditioner="literal"``) with budgets it needs: a fixed
        step converges in hundreds to thousands of iterations, not tens."""
        settings: dict[str, object] = {
            "preconditioner": "literal",
            "max_iters": 3000,
            "track_max_iters": 300,
            "n_restarts": 5,
        }
        settings.update(overrides)
        return cls(**settings)  # type: ignore[arg-type]


class GradientDescentIK(IKSolver):
    """Gradient-descent IK (Eq. B.2) with an adaptive step, perturbation and restarts.

    ``GDConfig.eq_b2()`` selects Eq. B.2 as written instead (a fixed step c and the random
    term r_t at every iteration); it converges far more slowly (docs/kinematics.md).

    Args:
        model: The arm.
        config: Parameters; default :class:`GDConfig()`.
        seed: Seed of the perturbations and restarts (deterministic per seed).
    """

    def __init__(self, model: RobotModel, config: GDConfig | None = None, seed: int = 0) -> None:
        super().__init__(model, seed=seed)
        self.config = config or GDConfig()
        cfg = self.config
        self._use_settings(cfg)
        self._noise_pool = np.empty((0, model.n_joints))  # (rows, n) rad, see _noise
        self._noise_used = 0
        self._precond = (
            _descent.PRECOND_GAUSS_NEWTON
            if cfg.preconditioner == "gauss-newton"
            else _descent.PRECOND_NONE
        )

    def _attempt(
        self, q0: np.ndarray, pos: np.ndarray, rot: np.ndarray, use_rot: bool, max_iters: int
    ) -> _Raw:
        cfg, model = self.config, self.model
        head = (q0, model.q_min, model.q_max, *model.chain, pos, rot, use_rot)
        tols = (cfg.rot_weight_m_per_rad, cfg.pos_tol_m, cfg.rot_tol_rad, max_iters)
        raw: _Raw
        if cfg.preconditioner == "literal":
            noise = self._noise(max_iters, cfg.literal_eps_rad)
            raw = _descent.steepest_descent_literal(*head, *tols, cfg.literal_c, noise)
        else:
            noise = self._noise(cfg.max_perturbations if cfg.eps_rad > 0.0 else 0, cfg.eps_rad)
            raw = _descent.gradient_descent(
                *head,
                *tols,
                min(cfg.settle_iters, max_iters),
                self._precond,
                cfg.damping,
                cfg.damping_min,
                cfg.damping_max,
                cfg.stall_ratio,
                noise,
            )
        self._noise_used += raw[4]
        return raw

    def _noise(self, rows: int, eps: float) -> np.ndarray:
        """The next ``rows`` unused perturbations r_t in [-eps, eps], array of shape (rows, n).

        Drawn in blocks from the solver's generator (drawing per call would cost more than a
        tracking step); only the rows a descent actually used are consumed, so the sequence
        is deterministic for a seed. One solver draws with one epsilon (its configuration's).
        """
        if self._noise_used + rows > self._noise_pool.shape[0]:
            n = self.model.n_joints
            self._noise_pool = self._rng.uniform(-eps, eps, size=(max(1024, rows), n))
            self._noise_used = 0
        return self._noise_pool[self._noise_used : self._noise_used + rows]

    def reset(self, seed: int | None = None) -> None:
        """Forget the last solution and the drawn perturbations; re-seed (see IKSolver.reset)."""
        super().reset(seed)
        self._noise_pool = np.empty((0, self.model.n_joints))
        self._noise_used = 0
