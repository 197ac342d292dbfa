"""Seeded synthetic demonstrations for tests, benchmarks and examples.

Each task is a smooth joint-space motion from a common home pose to its own goal through a via
point; each demonstration varies the via point, the timing and a small smooth jitter, as
operators would. Two goals lie close together (like the thesis' *middle object 1a / 1b*).
:func:`scale_demos` is the scale series of 5 / 30 / 100 tasks, three to a shared first half.

>>> X, y = make_tasks(n_per_task=2, n_tasks=3, seed=1)
>>> len(X), X[0].shape[1], sorted(set(map(str, y)))
(6, 6, ['task_0', 'task_1', 'task_2'])
"""

from __future__ import annotations

import numpy as np

from telesdm.intent.arm import Demo

__all__ = ["SCALE_OPERATORS", "make_tasks", "scale_demos", "synthetic_demos", "task_goals"]

HOME = np.array([0.0, 0.6, 1.4, 0.0, 0.9, 0.0])
"""Home pose (rad) of the synthetic six-joint arm."""


def task_goals(n_tasks: int, n_features: int = 6, seed: int = 0) -> np.ndarray:
    """Goal poses of the synthetic tasks, array of shape (n_tasks, n_features), rad."""
    rng = np.random.default_rng(10_000 + seed)
    home = _home(n_features)
    goals = np.empty((n_tasks, n_features))
    for k in range(n_tasks):
        d = rng.normal(size=n_features)
        goals[k] = home + 1.0 * d / np.linalg.norm(d)
    if n_tasks >= 3:  # a close pair: same reach, different wrist
        goals[2] = goals[1].copy()
        goals[2][-2:] += np.array([0.35, -0.35])[: min(2, n_features)]
    return goals


def _home(n_features: int) -> np.ndarray:
    return np.resize(HOME, n_features).astype(float)


def _min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def make_tasks(
    n_per_task: int = 10,
    n_tasks: int = 5,
    n_features: int = 6,
    *,
    seed: int = 0,
    skill: float = 1.0,
    goals: np.ndarray | None = None,
    home: np.ndarray | None = None,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Demonstrations of ``n_tasks`` synthetic reaching tasks.

    Args:
        n_per_task: Demonstrations per task.
        n_tasks: Number of tasks.
        n_features: Joints of the synthetic arm.
        seed: Seed of the variations (the goals depend only on ``n_tasks``/``n_features``).
        skill: 1 = skilled (small variation); larger = less skilled (more variation).
        goals: Goal poses to use instead of :func:`task_goals`, shape (n_tasks, n_features).
        home: Start pose of every demonstration, shape (n_features,) (default :data:`HOME`).

    Returns:
        ``(X, y)``: the trajectories, each of shape (n_steps_i, n_features) in rad at 50 Hz,
        and their labels ``"task_<k>"``, array of shape (n_tasks * n_per_task,).
    """
    rng = np.random.default_rng(seed)
    home = _home(n_features) if home is None else np.asarray(home, dtype=float)
    goals = task_goals(n_tasks, n_features) if goals is None else np.asarray(goals, dtype=float)
    X: list[np.ndarray] = []
    y: list[str] = []
    for k in range(len(goals)):
        for _ in range(n_per_task):
            X.append(_demo(rng, home, goals[k], skill))
            y.append(f"task_{k}")
    return X, np.array(y)


def _demo(rng: np.random.Generator, home: np.ndarray, goal: np.ndarray, skill: float) -> np.ndarray:
    n = int(rng.integers(120, 260) * (1.0 + 0.3 * (skill - 1.0)))
    pause = int(rng.integers(0, 15))
    s = np.linspace(0.0, 1.0, n)
    warp = rng.uniform(0.7, 1.4)
    s = s**warp  # time warp
    d = goal - home
    perp = rng.normal(size=home.shape)
    perp -= perp.dot(d) / d.dot(d) * d
    via = 0.5 * (home + goal) + 0.05 * skill * perp
    m = _min_jerk(s)[:, None]
    line = home + m * d
    bump = np.sin(np.pi * s)[:, None] * (via - 0.5 * (home + goal))
    jitter = np.cumsum(rng.normal(scale=0.002 * skill, size=(n, home.size)), axis=0)
    jitter -= np.linspace(0, 1, n)[:, None] * jitter[-1]  # end exactly at the goal
    traj = line + bump + jitter
    traj[-1] = goal + rng.normal(scale=0.01 * skill, size=home.size)
    return np.concatenate([np.repeat(home[None], pause, axis=0), traj], axis=0)


def synthetic_demos(seed: int = 0, n_tasks: int = 5) -> list[Demo]:
    """A synthetic set shaped like Table 7.1: operator A skilled (20 per task), B-E unskilled
    (5 per task), each operator with its own small bias of the via points (a "strategy")."""
    goals = task_goals(n_tasks)
    out: list[Demo] = []
    plan = [("A", True, 20)] + [(op, False, 5) for op in "BCDE"]
    for i, (op, skilled, n) in enumerate(plan):
        rng = np.random.default_rng(seed * 100 + i)
        bias = rng.normal(scale=0.03, size=goals.shape)
        X, y = make_tasks(
            n,
            n_tasks,
            goals.shape[1],
            seed=seed * 100 + i,
            skill=1.0 if skilled else 1.6,
            goals=goals + bias,
        )
        out += [Demo(x, str(lab), op, skilled) for x, lab in zip(X, y, strict=True)]
    return out


SCALE_OPERATORS: tuple[tuple[str, bool, int], ...] = (
    ("A", True, 2),
    ("B", False, 2),
    ("C", False, 2),
    ("D", False, 1),
    ("E", False, 1),
)
"""Operators of :func:`scale_demos`: (name, skilled, demonstrations per task). A-C teach 6 per
task, D and E are the users (2 per task)."""


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    d = rng.normal(size=n)
    return d / np.linalg.norm(d)


def scale_demos(n_tasks: int, seed: int = 0, n_features: int = 6) -> list[Demo]:
    """The synthetic scale series: ``n_tasks`` tasks in groups of three that share the first
    half of their path (home to the group's via point, where the tasks part).

    Each demonstration goes from home to the via point and on to its goal in two minimum-jerk
    strokes of 80-130 samples in all, with the operator's own bias of the via point (a
    strategy), a time warp and a smooth jitter; :data:`SCALE_OPERATORS` says who demonstrates
    how often.

    Returns:
        Demonstrations of shape (n_steps, n_features), rad; tasks ``task_<k>``.

    Example:
        >>> demos = scale_demos(5, seed=1)
        >>> len(demos), len({d.task for d in demos}), demos[0].x.shape[1]
        (40, 5, 6)
    """
    layout = np.random.default_rng(20_000 + n_tasks)
    home = _home(n_features)
    vias = [home + 0.55 * _unit(layout, n_features) for _ in range((n_tasks + 2) // 3)]
    goals = [vias[k // 3] + 0.5 * _unit(layout, n_features) for k in range(n_tasks)]
    out: list[Demo] = []
    for i, (op, skilled, n_demos) in enumerate(SCALE_OPERATORS):
        rng = np.random.default_rng([seed, n_tasks, i])
        skill = 1.0 if skilled else 1.6
        bias = [rng.normal(scale=0.03, size=n_features) for _ in vias]
        for k, goal in enumerate(goals):
            for _ in range(n_demos):
                via = vias[k // 3] + bias[k // 3] + rng.normal(scale=0.02 * skill, size=n_features)
                x = _two_strokes(rng, home, via, goal, skill)
                out.append(Demo(x, f"task_{k}", op, skilled))
    return out


def _two_strokes(
    rng: np.random.Generator, home: np.ndarray, via: np.ndarray, goal: np.ndarray, skill: float
) -> np.ndarray:
    n = int(rng.integers(80, 131))
    s = np.linspace(0.0, 1.0, n) ** rng.uniform(0.8, 1.25)
    first = _min_jerk(np.clip(2 * s, 0, 1))[:, None] * (via - home)
    second = _min_jerk(np.clip(2 * s - 1, 0, 1))[:, None] * (goal - via)
    jitter = np.cumsum(rng.normal(scale=0.002 * skill, size=(n, home.size)), axis=0)
    jitter -= np.linspace(0, 1, n)[:, None] * jitter[-1]
    return home + first + second + jitter
