"""Operator populations written from the motor-control literature, unlike :mod:`.operators`.

Each plans one touch task as the :class:`~.operators.ToolPath` that :class:`~.scripted.ScriptedDevice`
plays. The transfer is a superposition of overlapping minimum-jerk sub-movements (Flash & Hogan
1985; Flash & Henis 1991) whose end points scatter with signal-dependent noise (Harris & Wolpert
1998) and are corrected by further sub-movements until within tolerance (Meyer et al. 1988);
durations follow Fitts' law. ``submovements`` is that model; ``random_start`` starts it from a
random arm pose (:func:`start_joints`); ``hesitant`` first heads for another object and then
re-targets in flight (double step) or stops and hesitates, and pauses on the way.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from telesdm.client.devices.base import matrix_to_quat
from telesdm.client.devices.operators import ToolPath, minimum_jerk, slerp
from telesdm.errors import ConfigError
from telesdm.kinematics import RobotModel
from telesdm.protocol.scene import Scene

__all__ = [
    "POPULATIONS",
    "PopulationOperator",
    "PopulationProfile",
    "profile_of",
    "start_joints",
    "sub_movement_count",
]


@dataclass(frozen=True, kw_only=True)
class PopulationProfile:
    """How one population moves; ranges ``(low, high)`` are drawn per subject or per run.

    Attributes:
        name: Population name (a key of :data:`POPULATIONS`).
        fitts_a_s, fitts_b_s: Fitts' law ``T = a + b log2(2 D / W)``, seconds and s/bit.
        target_width_m: ``W`` of Fitts' law: the tolerance the subject aims for, metres.
        sdn_gain: Standard deviation of a sub-movement's end point per metre of its amplitude
            (signal-dependent noise; along the movement, 0.6 of it across).
        primary_gain: Share of the distance the primary sub-movement covers (undershoot).
        overlap: A corrective sub-movement starts at this share of the previous one's duration.
        max_corrections: Most corrective sub-movements before the last, exact one.
        bow: Curvature of a sub-movement: sideways bulge as a share of its amplitude.
        path_noise: Motor noise during the motion: velocity noise per m/s of speed.
        random_start: Start each run from a random arm pose (:func:`start_joints`).
        distractor_p: Probability of heading for another object first.
        retarget_p: Given a distractor, probability of re-targeting in flight (else: stop,
            hesitate, go on).
        hesitate_s: Length of a hesitation in front of the distractor, seconds.
        pauses: Number of pauses between sub-movements on the way to the target.
        pause_s: Length of one pause, seconds.
        lineup_m: The transfer ends this far in front of the stand-off point, on the normal.
        standoff_m: Distance from the surface where the final approach starts, metres.
        push_m: How far past the surface the final target lies (the tip stops on contact).
        approach_s: Duration of the final approach, seconds.
        hold_s: Time the stylus stays at the final target.
    """

    name: str
    fitts_a_s: float = 0.45
    fitts_b_s: float = 0.38
    target_width_m: float = 0.05
    sdn_gain: tuple[float, float] = (0.05, 0.09)
    primary_gain: tuple[float, float] = (0.86, 0.97)
    overlap: tuple[float, float] = (0.55, 0.85)
    max_corrections: int = 3
    bow: tuple[float, float] = (0.02, 0.10)
    path_noise: float = 0.01
    random_start: bool = False
    distractor_p: float = 0.0
    retarget_p: float = 0.5
    hesitate_s: tuple[float, float] = (0.3, 1.0)
    pauses: tuple[int, int] = (0, 0)
    pause_s: tuple[float, float] = (0.2, 0.7)
    lineup_m: float = 0.05
    standoff_m: float = 0.08
    push_m: float = 0.02
    approach_s: tuple[float, float] = (1.2, 1.8)
    hold_s: float = 0.6


POPULATIONS: dict[str, PopulationProfile] = {
    "submovements": PopulationProfile(name="submovements"),
    "random_start": PopulationProfile(
        name="random_start", random_start=True, sdn_gain=(0.04, 0.07), max_corrections=2
    ),
    "hesitant": PopulationProfile(
        name="hesitant", distractor_p=0.8, pauses=(1, 2), sdn_gain=(0.04, 0.08)
    ),
}
"""The populations by name: what ``ScriptedConfig.population`` and ``telesdm record
--population`` select."""


def profile_of(population: str) -> PopulationProfile:
    """The profile of the population called ``population``.

    Raises:
        ConfigError: No such population (the error names the known ones).
    """
    if population not in POPULATIONS:
        raise ConfigError("population", population, f"choose from {sorted(POPULATIONS)}")
    return POPULATIONS[population]


_START_AMPLITUDE_RAD = np.array([0.7, 0.35, 0.35, 0.8, 0.45, 0.8])


def _bell(tau: np.ndarray) -> np.ndarray:
    """A bump ``64 τ³ (1 − τ)³`` on [0, 1], zero with zero slope at both ends, 1 at τ = 0.5."""
    s = np.clip(tau, 0.0, 1.0)
    return 64.0 * s**3 * (1.0 - s) ** 3


@dataclass(frozen=True)
class _Sub:
    """One minimum-jerk sub-movement: starts at ``t0`` (s), lasts ``dur`` (s), moves by
    ``delta`` (m), bulging sideways by ``bow`` (m) at its middle."""

    t0: float
    dur: float
    delta: np.ndarray
    bow: np.ndarray

    @property
    def t1(self) -> float:
        return self.t0 + self.dur

    def displacement(self, ts: np.ndarray) -> np.ndarray:
        tau = (ts - self.t0) / self.dur
        return minimum_jerk(tau)[:, None] * self.delta + _bell(tau)[:, None] * self.bow


class PopulationOperator:
    """A subject of one population performing one touch task.

    Args:
        task: Task name (a key of the scene's tasks).
        population: A key of :data:`POPULATIONS`, or a :class:`PopulationProfile`.
        seed: Run number / random seed; with ``operator`` and ``task`` it fixes the path.
        scene: The task scene (default: :meth:`Scene.load`).
        operator: The subject's name; fixes the personal style (speed, noise, curvature).

    Example:
        >>> op = PopulationOperator("bottom_object", "hesitant", seed=3, operator="H1")
        >>> path = op.plan(np.array([0.64, 0.0, 0.3]), np.diag([1.0, -1.0, -1.0]))
        >>> path.pos.shape[1], path.strategy
        (3, 'hesitant')
    """

    def __init__(
        self,
        task: str,
        population: str | PopulationProfile = "submovements",
        seed: int = 0,
        scene: Scene | None = None,
        operator: str = "S1",
    ) -> None:
        if not isinstance(population, PopulationProfile):
            population = profile_of(population)
        self.profile = population
        self.scene = scene if scene is not None else Scene.load()
        self.task = self.scene.task(task)
        self.seed, self.operator = int(seed), operator
        style = np.random.default_rng(zlib.crc32(f"{self.profile.name}/{operator}".encode()))
        p = self.profile
        self._speed = float(np.exp(style.normal(0.0, 0.15)))  # personal tempo
        self._gain = float(style.uniform(*p.sdn_gain))  # personal motor noise
        self._bow = float(style.uniform(*p.bow)) * float(style.choice([-1.0, 1.0]))
        key = f"{self.profile.name}/{operator}/{self.task.name}".encode()
        self.rng = np.random.default_rng([zlib.crc32(key), self.seed])

    # ---------------------------------------------------------------------------------------
    def plan(self, start_pos: np.ndarray, start_rot: np.ndarray, dt_s: float = 0.01) -> ToolPath:
        """This subject's run, from where the tool is now.

        Args:
            start_pos: The tool tip now (world frame, metres), shape (3,).
            start_rot: The tool's rotation now, shape (3, 3).
            dt_s: Time between two samples of the path, seconds.

        Returns:
            The :class:`ToolPath` (stylus held past the surface at the end);
            ``meta["sub_movements"]`` counts the transfer's sub-movements and
            ``meta["distractor"]`` names the object it headed for first ("" if none).
        """
        p, rng = self.profile, self.rng
        start = np.asarray(start_pos, float)
        point, direction = self.scene.touch_point(self.task)
        normal = -direction
        standoff = point + normal * p.standoff_m
        lineup = standoff + normal * p.lineup_m
        final = point - normal * p.push_m

        subs: list[_Sub] = []
        aim, t = start.copy(), 0.0
        distractor = ""
        if rng.random() < p.distractor_p:
            distractor, aim, t = self._head_for_distractor(subs, start, lineup)
        aim, paused = self._reach(subs, aim, lineup, t)
        t_transfer = max(s.t1 for s in subs)
        for _ in range(paused):  # pauses not spent between corrections: at the line-up point
            t_transfer += float(rng.uniform(*p.pause_s))
        # The last, exact sub-movements: onto the stand-off point, then the approach.
        dur = self._fitts(float(np.linalg.norm(standoff - aim)))
        subs.append(_Sub(t_transfer, dur, standoff - aim, np.zeros(3)))
        t_standoff = t_transfer + dur
        approach = float(rng.uniform(*p.approach_s)) / self._speed
        subs.append(_Sub(t_standoff, approach, final - standoff, np.zeros(3)))
        t_end = t_standoff + approach + p.hold_s

        ts = np.arange(0.0, t_end + 1e-9, dt_s)
        pos = start + sum(s.displacement(ts) for s in subs)
        pos = pos + self._motor_noise(ts, pos, t_transfer)
        before = ts < t_standoff
        pos[before] = self._above_fixtures(pos[before])
        frac = (p.standoff_m) / (p.standoff_m + p.push_m)
        t_contact = t_standoff + approach * _time_at(frac)
        goal_rot = _aligned(np.asarray(start_rot, float), direction)
        quat = slerp(
            matrix_to_quat(start_rot),
            matrix_to_quat(goal_rot),
            minimum_jerk(ts / max(t_standoff, dt_s)),
        )
        return ToolPath(
            t=ts,
            pos=pos,
            quat=quat,
            strategy=p.name,
            waypoints=start + np.cumsum([np.zeros(3), *[s.delta for s in subs]], axis=0),
            t_contact=t_contact,
            dt_s=dt_s,
            meta={
                "task": self.task.name,
                "operator": self.operator,
                "population": p.name,
                "sub_movements": len(subs) - 2,
                "distractor": distractor,
            },
        )

    # ---------------------------------------------------------------------------------------
    def _fitts(self, distance_m: float) -> float:
        """Fitts' law duration of a sub-movement of ``distance_m``, at the subject's tempo."""
        p = self.profile
        bits = np.log2(max(2.0 * distance_m / p.target_width_m, 1.0) + 1.0)
        return float(p.fitts_a_s + p.fitts_b_s * bits) / self._speed

    def _scatter(self, delta: np.ndarray) -> np.ndarray:
        """Signal-dependent end-point noise of a sub-movement of ``delta`` (SD ∝ amplitude)."""
        amp = float(np.linalg.norm(delta))
        if amp < 1e-9:
            return np.zeros(3)
        along = delta / amp
        noise = self.rng.normal(scale=self._gain * amp * 0.6, size=3)
        noise += along * self.rng.normal(scale=self._gain * amp * 0.8)
        return noise

    def _bow_of(self, delta: np.ndarray) -> np.ndarray:
        """The sideways bulge of a sub-movement: horizontal, perpendicular to ``delta``."""
        side = np.cross(np.array([0.0, 0.0, 1.0]), delta)
        n = float(np.linalg.norm(side))
        if n < 1e-9:
            return np.zeros(3)
        jitter = self.rng.normal(1.0, 0.3)
        return side / n * self._bow * jitter * float(np.linalg.norm(delta))

    def _reach(
        self, subs: list[_Sub], aim: np.ndarray, target: np.ndarray, t: float
    ) -> tuple[np.ndarray, int]:
        """A primary sub-movement towards ``target`` at ``t`` and corrections while it is
        missed by more than half the target width; returns the planned end point and the
        number of pauses still to be made (pauses are made between corrections)."""
        p, rng = self.profile, self.rng
        delta = (target - aim) * rng.uniform(*p.primary_gain)
        delta = delta + self._scatter(delta)
        sub = _Sub(t, self._fitts(float(np.linalg.norm(delta))), delta, self._bow_of(delta))
        subs.append(sub)
        aim = aim + delta
        n_pauses = int(rng.integers(p.pauses[0], p.pauses[1] + 1))
        used = 0
        for _ in range(p.max_corrections):
            error = target - aim
            if float(np.linalg.norm(error)) < 0.5 * p.target_width_m:
                break
            if used < n_pauses:  # a pause: this correction waits until the last one has ended
                start = sub.t1 + float(rng.uniform(*p.pause_s))
                used += 1
            else:  # overlapping: it starts while the last one is still under way
                start = sub.t0 + float(rng.uniform(*p.overlap)) * sub.dur
            delta = error + self._scatter(error)
            sub = _Sub(start, self._fitts(float(np.linalg.norm(delta))), delta, np.zeros(3))
            subs.append(sub)
            aim = aim + delta
        return aim, n_pauses - used

    def _head_for_distractor(
        self, subs: list[_Sub], start: np.ndarray, lineup: np.ndarray
    ) -> tuple[str, np.ndarray, float]:
        """Head for another object's line-up point; re-target in flight or stop and hesitate.

        Returns:
            The distractor's object name, the planned point where the reach to the target
            begins, and its start time.
        """
        p, rng = self.profile, self.rng
        others = [t for t in self.scene.tasks if t.object != self.task.object]
        if not others:
            return "", start, 0.0
        other = others[int(rng.integers(len(others)))]
        o_point, o_dir = self.scene.touch_point(other)
        o_lineup = o_point - o_dir * (p.standoff_m + p.lineup_m)
        delta = o_lineup - start
        dur = self._fitts(float(np.linalg.norm(delta)))
        if rng.random() < p.retarget_p:
            # Double step (Flash & Henis 1991): the movement to the distractor runs on, and a
            # second one, from the distractor to the target, is added on top of it.
            subs.append(_Sub(0.0, dur, delta, self._bow_of(delta)))
            t_switch = float(rng.uniform(0.3, 0.6)) * dur
            return other.object, o_lineup, t_switch
        share = float(rng.uniform(0.4, 0.75))
        part = _Sub(0.0, dur * share**0.5, delta * share, self._bow_of(delta * share))
        subs.append(part)
        return other.object, start + part.delta, part.t1 + float(rng.uniform(*p.hesitate_s))

    def _motor_noise(self, ts: np.ndarray, pos: np.ndarray, t_end: float) -> np.ndarray:
        """Noise in proportion to the speed (signal-dependent), low-passed, zero at ``t_end``."""
        dt = float(ts[1] - ts[0]) if len(ts) > 1 else 0.01
        speed = np.linalg.norm(np.gradient(pos, dt, axis=0), axis=1)
        kicks = self.rng.normal(size=pos.shape) * (self.profile.path_noise * speed * dt)[:, None]
        kicks[0] = 0.0  # it starts at the actual pose
        walk = np.cumsum(kicks, axis=0)
        alpha = min(1.0, dt / 0.15)
        for i in range(1, len(walk)):  # a first-order low-pass of the walk
            walk[i] = walk[i - 1] + alpha * (walk[i] - walk[i - 1])
        k_end = int(np.searchsorted(ts, t_end))
        if k_end == 0:
            return np.zeros_like(pos)
        ramp = np.clip(ts / max(t_end, dt), 0.0, 1.0)[:, None]
        walk = walk - ramp * walk[min(k_end, len(walk) - 1)]
        walk[k_end:] = 0.0
        return walk

    def _above_fixtures(self, pos: np.ndarray, margin_m: float = 0.04) -> np.ndarray:
        """Lift points of the transfer that would pass under the floor or through a box."""
        out = pos.copy()
        floor = self.scene.floor_z + margin_m
        out[:, 2] = np.where(out[:, 2] < floor, floor, out[:, 2])
        for box in (f for f in self.scene.fixtures if f.shape == "box"):
            lo = np.asarray(box.center) - 0.5 * np.asarray(box.size) - margin_m
            hi = np.asarray(box.center) + 0.5 * np.asarray(box.size) + margin_m
            inside = np.all((out[:, :2] >= lo[:2]) & (out[:, :2] <= hi[:2]), axis=1)
            out[:, 2] = np.where(inside & (out[:, 2] < hi[2]), hi[2], out[:, 2])
        return out


def _aligned(rot: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """``rot`` turned by the smallest rotation that takes its z axis (the tool) to ``direction``."""
    z = rot[:, 2] / np.linalg.norm(rot[:, 2])
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    axis = np.cross(z, d)
    s, c = float(np.linalg.norm(axis)), float(np.dot(z, d))
    if s < 1e-9:
        if c > 0:
            return rot.copy()
        axis, s = rot[:, 0] / np.linalg.norm(rot[:, 0]), 0.0  # half a turn about the tool's x
    else:
        axis = axis / s
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    turn = np.eye(3) + s * k + (1.0 - c) * (k @ k)  # Rodrigues
    return turn @ rot


def _time_at(fraction: float) -> float:
    """The normalised time at which a minimum-jerk profile has covered ``fraction``."""
    grid = np.linspace(0.0, 1.0, 2001)
    return float(np.interp(fraction, minimum_jerk(grid), grid))


def start_joints(
    population: str, operator: str, task: str, seed: int, q_home: np.ndarray, scene: Scene
) -> np.ndarray:
    """Where a run of ``population`` starts, joint angles (6,) rad: ``q_home`` unless the
    population starts from random poses; then a seeded pose around it whose tool tip is clear
    of the floor, the fixtures and every object (by at least 0.15 m), pointing downwards-ish.
    """
    q_home = np.asarray(q_home, float)
    if not profile_of(population).random_start:
        return q_home.copy()
    model = RobotModel.pa10()
    key = f"start/{population}/{operator}/{task}".encode()
    rng = np.random.default_rng([zlib.crc32(key), int(seed)])
    centres = np.array([o.center for o in scene.objects])
    for _ in range(200):
        q = model.clip(q_home + rng.uniform(-1.0, 1.0, size=6) * _START_AMPLITUDE_RAD)
        pos, rot = model.fk(q)
        clear = float(np.min(np.linalg.norm(centres - pos, axis=1))) > 0.15
        above = pos[2] > 0.05 and pos[0] > 0.3 and rot[2, 2] < -0.2
        if clear and above:
            return q
    return q_home.copy()


def sub_movement_count(speed: np.ndarray, min_share: float = 0.15) -> int:
    """Peaks of a speed profile (n,) that rise by ``min_share`` of its maximum above the
    trough before them: a count of the sub-movements a motion is made of.

    >>> sub_movement_count(np.array([0, 1, 2, 1, 0.2, 1.5, 0.1, 0]))
    2
    """
    v = np.asarray(speed, float)
    if v.size < 3 or v.max() <= 0:
        return 0
    thr = min_share * float(v.max())
    count, rising, ref = 0, False, float(v[0])
    for x in map(float, v):
        if not rising:
            ref = min(ref, x)
            if x - ref > thr:
                count, rising, ref = count + 1, True, x
        else:
            ref = max(ref, x)
            if ref - x > thr:
                rising, ref = False, x
    return count
