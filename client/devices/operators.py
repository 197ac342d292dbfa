"""Scripted operators: synthetic people who perform the touch tasks through the stylus.

A :class:`ScriptedOperator` plans the tool motion a person would produce for one task, as
tool-tip poses in the world frame (a :class:`ToolPath`); :mod:`.scripted` turns it into stylus
poses. Skill profiles follow the thesis' subjects (Sect. 7.5): the **skilled** operator (A)
moves directly and smoothly in minimum-jerk sub-movements; the **unskilled** ones (B-E)
hesitate, correct, overshoot, tremble and vary their strategy (:data:`STRATEGIES`). All
randomness comes from a generator seeded by ``(operator, task, seed)``: same arguments, same
path. ``docs/client.md`` has the profiles' figures.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from telesdm.client.devices.base import matrix_to_quat
from telesdm.errors import ConfigError
from telesdm.protocol.scene import Scene

__all__ = [
    "SKILLS",
    "STRATEGIES",
    "ScriptedOperator",
    "SkillProfile",
    "ToolPath",
    "minimum_jerk",
    "slerp",
]

Skill = Literal["skilled", "unskilled"]
STRATEGIES = ("direct", "elbow_up", "elbow_down", "wide", "other_side")


@dataclass(frozen=True, kw_only=True)
class SkillProfile:
    """How an operator of one skill level moves. Ranges are ``(low, high)``, drawn per run.

    Attributes:
        speed_m_s: Mean speed of a transfer sub-movement, m/s.
        approach_speed_m_s: Mean speed of the final approach along the side's normal, m/s.
        via_jitter_m: Random displacement of via points (consistency: small = consistent).
        tremor_m: Tremor amplitude at the tool, metres (0: none).
        drift_m: Slow wandering amplitude at the tool, metres.
        hesitations: Number of pauses per run.
        hesitation_s: Length of one pause, seconds.
        corrections: Number of corrective sub-movements (aim off, then correct) per run.
        correction_m: How far off a corrective sub-movement aims, metres.
        overshoot_m: How far past the stand-off point the operator overshoots, metres.
        strategies: Strategies to choose from, with ``strategy_p`` their probabilities.
        standoff_m: Distance in front of the required side where the final approach starts.
        push_m: How far past the surface the final target lies (the tip stops on contact).
        hold_s: Time the stylus stays at the final target.
    """

    name: str
    speed_m_s: tuple[float, float]
    approach_speed_m_s: tuple[float, float]
    via_jitter_m: float
    tremor_m: tuple[float, float]
    drift_m: tuple[float, float]
    hesitations: tuple[int, int]
    hesitation_s: tuple[float, float]
    corrections: tuple[int, int]
    correction_m: tuple[float, float]
    overshoot_m: tuple[float, float]
    strategies: tuple[str, ...]
    strategy_p: tuple[float, ...]
    standoff_m: float = 0.08
    push_m: float = 0.02
    hold_s: float = 0.6


SKILLS: dict[str, SkillProfile] = {
    "skilled": SkillProfile(
        name="skilled",
        speed_m_s=(0.28, 0.32),
        approach_speed_m_s=(0.07, 0.08),
        via_jitter_m=0.01,
        tremor_m=(0.0, 0.0),
        drift_m=(0.0, 0.001),
        hesitations=(0, 0),
        hesitation_s=(0.0, 0.0),
        corrections=(0, 0),
        correction_m=(0.0, 0.0),
        overshoot_m=(0.0, 0.0),
        strategies=("direct",),
        strategy_p=(1.0,),
    ),
    "unskilled": SkillProfile(
        name="unskilled",
        speed_m_s=(0.14, 0.26),
        approach_speed_m_s=(0.04, 0.07),
        via_jitter_m=0.05,
        tremor_m=(0.001, 0.003),
        drift_m=(0.004, 0.012),
        hesitations=(1, 3),
        hesitation_s=(0.2, 0.8),
        corrections=(1, 2),
        correction_m=(0.03, 0.07),
        overshoot_m=(0.02, 0.05),
        strategies=STRATEGIES,
        strategy_p=(0.3, 0.2, 0.2, 0.15, 0.15),
    ),
}


@dataclass(kw_only=True)
class ToolPath:
    """A planned tool-tip motion in the world frame, sampled every ``dt_s``.

    Attributes:
        t: Times, array of shape (n,), seconds from the start.
        pos: Tool-tip positions, array of shape (n, 3), metres.
        quat: Tool orientations, quaternions (w, x, y, z), array of shape (n, 4).
        strategy: The strategy this run used (one of :data:`STRATEGIES`).
        waypoints: The key points of the plan, array of shape (m, 3) (for plots and tests).
        t_contact: Time the plan reaches the surface of the object, seconds.
    """

    t: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    strategy: str
    waypoints: np.ndarray
    t_contact: float
    dt_s: float = 0.01
    meta: dict[str, object] = field(default_factory=dict)


def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling ``10 τ³ − 15 τ⁴ + 6 τ⁵`` of ``tau`` clipped to [0, 1].

    >>> minimum_jerk(np.array([0.0, 0.5, 1.0])).tolist()
    [0.0, 0.5, 1.0]
    """
    s = np.clip(tau, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical interpolation of quaternions (w, x, y, z); ``s`` of shape (n,) -> (n, 4)."""
    q0 = np.asarray(q0, float) / np.linalg.norm(q0)
    q1 = np.asarray(q1, float) / np.linalg.norm(q1)
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    s = np.asarray(s, float)[:, None]
    if dot > 0.9995:
        out = q0 + s * (q1 - q0)
    else:
        theta = np.arccos(dot)
        out = (np.sin((1 - s) * theta) * q0 + np.sin(s * theta) * q1) / np.sin(theta)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _pointing_rotation(direction: np.ndarray, like: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``direction`` and whose x axis is closest to ``like``'s x."""
    z = direction / np.linalg.norm(direction)
    x = like[:, 0] - np.dot(like[:, 0], z) * z
    if np.linalg.norm(x) < 1e-3:
        x = like[:, 1] - np.dot(like[:, 1], z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


class ScriptedOperator:
    """A synthetic operator performing one touch task.

    Args:
        task: Task name (a key of the scene's tasks).
        skill: ``"skilled"`` or ``"unskilled"`` (:data:`SKILLS`), or a :class:`SkillProfile`.
        seed: Run number / random seed; with ``operator`` and ``task`` it fixes the path.
        scene: The task scene (default: :meth:`Scene.load`).
        operator: The subject's name (``"A"`` .. ``"E"``); fixes the personal style.

    Example:
        >>> op = ScriptedOperator("bottom_object", skill="unskilled", seed=3, operator="B")
        >>> path = op.plan(np.array([0.5, 0.0, 0.6]), np.eye(3))
        >>> path.pos.shape[1], path.strategy in STRATEGIES
        (3, True)
    """

    def __init__(
        self,
        task: str,
        skill: Skill | SkillProfile = "skilled",
        seed: int = 0,
        scene: Scene | None = None,
        operator: str = "A",
    ) -> None:
        self.scene = scene if scene is not None else Scene.load()
        self.task = self.scene.task(task)
        if isinstance(skill, SkillProfile):
            self.profile = skill
        elif skill in SKILLS:
            self.profile = SKILLS[skill]
        else:
            raise ConfigError("skill", skill, f"choose from {sorted(SKILLS)}")
        self.skill = self.profile.name
        self.seed = int(seed)
        self.operator = operator
        key = f"{operator}/{self.task.name}/{self.skill}".encode()
        self._style = np.random.default_rng(zlib.crc32(operator.encode()))
        self.rng = np.random.default_rng([zlib.crc32(key), self.seed])

    # ---------------------------------------------------------------------------------------
    def plan(self, start_pos: np.ndarray, start_rot: np.ndarray, dt_s: float = 0.01) -> ToolPath:
        """Plan the run from the current tool pose.

        Args:
            start_pos: Current tool-tip position, array of shape (3,), metres, world frame.
            start_rot: Current tool orientation, array of shape (3, 3).
            dt_s: Sampling period of the path, seconds.

        Returns:
            The sampled :class:`ToolPath`, ending with the stylus held past the surface.
        """
        p = self.profile
        rng = self.rng
        style_speed = 1.0 + (0.15 * self._style.standard_normal() if self.skill != "skilled" else 0)
        point, direction = self.scene.touch_point(self.task)  # surface point, tool pointing (in)
        normal = -direction
        standoff = point + normal * p.standoff_m
        final = point - normal * p.push_m
        start_pos = np.asarray(start_pos, float)
        strategy = str(rng.choice(p.strategies, p=p.strategy_p))

        points: list[np.ndarray] = [start_pos]
        pauses: list[float] = [0.0]
        for via in self._vias(strategy, start_pos, standoff, normal):
            points.append(via)
            pauses.append(0.0)
        # Corrective sub-movements: aim off somewhere along the way, then correct.
        n_corr = int(rng.integers(p.corrections[0], p.corrections[1] + 1))
        for _ in range(n_corr):
            k = int(rng.integers(1, len(points) + 1))
            a = points[k - 1]
            b = points[k] if k < len(points) else standoff
            off = rng.normal(size=3)
            off -= np.dot(off, normal) * normal * 0.5
            off *= rng.uniform(*p.correction_m) / np.linalg.norm(off)
            points.insert(k, a + rng.uniform(0.4, 0.8) * (b - a) + off)
            pauses.insert(k, 0.0)
        # Line up in front of the required side, so the last transfer arrives along its normal.
        points.append(standoff + normal * 0.06 + rng.normal(scale=0.2 * p.via_jitter_m, size=3))
        pauses.append(0.0)
        # Overshoot the stand-off point sideways (never towards the object), then come back.
        overshoot = rng.uniform(*p.overshoot_m)
        if overshoot > 0:
            move = standoff - points[-1]
            lateral = move - np.dot(move, normal) * normal
            if np.linalg.norm(lateral) < 1e-3:
                lateral = np.cross(normal, rng.normal(size=3))
            points.append(standoff + overshoot * lateral / np.linalg.norm(lateral))
            pauses.append(0.0)
        points.append(standoff)
        pauses.append(0.0)
        # Hesitations: pauses at random key points (not at the start, not at the end).
        n_hes = int(rng.integers(p.hesitations[0], p.hesitations[1] + 1))
        for _ in range(n_hes):
            k = int(rng.integers(1, len(points)))
            pauses[k] += rng.uniform(*p.hesitation_s)
        # Time-stamp the key points (transfer sub-movements at the operator's speed).
        speed = rng.uniform(*p.speed_m_s) * style_speed
        t_key = [0.0]
        segs: list[tuple[float, float, np.ndarray, np.ndarray]] = []
        t = 0.0
        for a, b, pause in zip(points[:-1], points[1:], pauses[1:], strict=True):
            dur = max(0.5, float(np.linalg.norm(b - a)) / (speed * rng.uniform(0.85, 1.15)))
            segs.append((t, t + dur, a, b))
            t += dur
            if pause > 0:
                segs.append((t, t + pause, b, b))
                t += pause
            t_key.append(t)
        t_standoff = t
        approach = max(0.8, (p.standoff_m + p.push_m) / rng.uniform(*p.approach_speed_m_s))
        segs.append((t, t + approach, standoff, final))
        t_contact = t + approach * float(_time_at(p.standoff_m / (p.standoff_m + p.push_m)))
        t += approach
        segs.append((t, t + p.hold_s, final, final))
        t += p.hold_s

        ts = np.arange(0.0, t + 1e-9, dt_s)
        pos = np.empty((ts.size, 3))
        for t0, t1, a, b in segs:
            m = (ts >= t0) & (ts <= t1)
            pos[m] = a + minimum_jerk((ts[m] - t0) / max(t1 - t0, 1e-9))[:, None] * (b - a)
        pos += self._noise(ts, t_standoff)
        pos[ts < t_standoff] = self._clear_fixtures(pos[ts < t_standoff])

        # Orientation: turn smoothly towards the approach direction, there by the stand-off.
        rot_goal = _pointing_rotation(direction, np.asarray(start_rot, float))
        q0, q1 = matrix_to_quat(start_rot), matrix_to_quat(rot_goal)
        quat = slerp(q0, q1, minimum_jerk(ts / max(t_standoff, dt_s)))
        return ToolPath(
            t=ts,
            pos=pos,
            quat=quat,
            strategy=strategy,
            waypoints=np.array([*points, final]),
            t_contact=t_contact,
            dt_s=dt_s,
            meta={"task": self.task.name, "operator": self.operator, "skill": self.skill},
        )

    # ---------------------------------------------------------------------------------------
    def _vias(
        self, strategy: str, start: np.ndarray, standoff: np.ndarray, normal: np.ndarray
    ) -> list[np.ndarray]:
        """Via points between the start and the stand-off point for ``strategy``."""
        rng = self.rng
        jit = self.profile.via_jitter_m
        mid = 0.5 * (start + standoff)
        # A natural via point: lifted off the straight line and pulled out along the normal,
        # so the tool arrives at the stand-off point from in front of the side.
        natural = mid + 0.5 * self.profile.standoff_m * normal + np.array([0.0, 0.0, 0.05])
        natural = natural + rng.normal(scale=jit, size=3)
        if strategy == "direct":
            return [natural]
        if strategy == "elbow_up":
            return [mid + np.array([0.0, 0.0, rng.uniform(0.15, 0.25)]) + 0.1 * normal]
        if strategy == "elbow_down":
            low = mid * np.array([0.75, 0.75, 1.0]) + np.array([0.0, 0.0, -rng.uniform(0.1, 0.2)])
            low[2] = max(low[2], self.scene.floor_z + 0.25)
            return [low, natural]
        if strategy == "wide":
            side = np.cross(np.array([0.0, 0.0, 1.0]), standoff - start)
            if np.linalg.norm(side) < 1e-6:
                side = np.array([0.0, 1.0, 0.0])
            side /= np.linalg.norm(side)
            return [mid + side * rng.choice([-1.0, 1.0]) * rng.uniform(0.12, 0.2)]
        if strategy == "other_side":
            return self._other_side_vias(normal)
        raise ConfigError("strategy", strategy, f"choose from {list(STRATEGIES)}")

    def _other_side_vias(self, normal: np.ndarray) -> list[np.ndarray]:
        """Hover in front of another side of the object, then go round to the required one."""
        obj = self.scene.object(self.task.object)
        centre = np.asarray(obj.center)
        candidates = [
            name
            for name, d in self.scene.sides.items()
            if name in ("front", "left", "right", "top")
            and abs(float(np.dot(d, normal))) < 0.5
            and centre[2] + obj.radius * d[2] > self.scene.floor_z + 0.1
        ]
        if not candidates:
            return [centre + (obj.radius + 0.2) * normal + np.array([0.0, 0.0, 0.1])]
        wrong = self.scene.side_direction(str(self.rng.choice(candidates)))
        hover = centre + wrong * (obj.radius + self.profile.standoff_m + 0.02)
        corner = normal + wrong
        corner /= np.linalg.norm(corner)
        around = centre + corner * (obj.radius + self.profile.standoff_m + 0.06)
        return [hover, around]

    def _clear_fixtures(self, pos: np.ndarray, margin_m: float = 0.04) -> np.ndarray:
        """Keep transfer motion ``margin_m`` above the floor and above every box fixture."""
        out = pos.copy()
        out[:, 2] = np.maximum(out[:, 2], self.scene.floor_z + margin_m)
        for fx in self.scene.fixtures:
            if fx.shape != "box":
                continue
            c, half = np.asarray(fx.center), 0.5 * np.asarray(fx.size)
            over = np.all(np.abs(out[:, :2] - c[:2]) <= half[:2] + margin_m, axis=1)
            out[over, 2] = np.maximum(out[over, 2], c[2] + half[2] + margin_m)
        return out

    def _noise(self, ts: np.ndarray, t_standoff: float) -> np.ndarray:
        """Tremor (8-11 Hz) and slow drift, array of shape (n, 3); drift fades on approach."""
        p, rng = self.profile, self.rng
        out = np.zeros((ts.size, 3))
        tremor = rng.uniform(*p.tremor_m)
        if tremor > 0:
            f = rng.uniform(8.0, 11.0, size=3)
            ph = rng.uniform(0, 2 * np.pi, size=3)
            out += tremor * np.sin(2 * np.pi * f[None, :] * ts[:, None] + ph[None, :])
        drift = rng.uniform(*p.drift_m)
        if drift > 0:
            f = rng.uniform(0.2, 0.6, size=3)
            ph = rng.uniform(0, 2 * np.pi, size=3)
            fade = np.clip((t_standoff - ts) / 1.0, 0.0, 1.0)[:, None]
            out += drift * fade * np.sin(2 * np.pi * f[None, :] * ts[:, None] + ph[None, :])
        return out * np.clip(ts / 0.5, 0.0, 1.0)[:, None]  # starts at the actual pose


def _time_at(fraction: float) -> float:
    """The normalised time at which a minimum-jerk profile has covered ``fraction``."""
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if float(minimum_jerk(np.array([mid]))[0]) < fraction:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
