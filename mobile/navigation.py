"""View-sequence navigation (Ch. 6): teach a route once, then follow it from the memory alone.

The teacher drives LIZARD along :data:`ROUTE` (55 decision points) and grabs an image at each;
each image is stored with its ``seq_id``, index, timestamp and the motion that followed it
(Eq. 6.1). An autonomous run starts near the start, grabs an image, addresses the memory with
it alone, aligns itself when the image is shifted sideways against the recalled one (Sect.
6.2: "slightly turning to the left or to the right"), performs the recalled motion, and so on
until the memory says ``S``. A prediction error is a step back in the sequence (Sect. 6.4).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from telesdm.mobile.arena import Arena, Slip
from telesdm.mobile.view_memory import Record, ViewSequenceMemory
from telesdm.mobile.world import Pose

__all__ = [
    "ROUTE",
    "START",
    "Run",
    "TaughtRoute",
    "follow",
    "horizontal_shift",
    "path_deviation",
    "teach",
]

ROUTE = "F" * 10 + "LLL" + "F" * 8 + "LLL" + "F" * 6 + "RRR" + "F" * 8 + "RRR" + "F" * 10 + "S"
"""The taught route: 55 motions, an S-bend across the arena (Fig. 6.2's blue line)."""
START = Pose(-1.2, -0.7, 0.0)
T0 = 1_230_000_000  # the teacher run's Unix time, s (LIZARD's 2009)


@dataclass(frozen=True)
class TaughtRoute:
    """A teacher run: the records (Eq. 6.1), the poses they were grabbed at, and three extra
    images grabbed at the start to measure the noise level."""

    records: list[Record]
    poses: list[Pose]
    noise_images: list[NDArray[np.uint8]]

    @property
    def path(self) -> NDArray[np.float64]:
        """The taught positions, shape (n, 2), metres."""
        return np.array([(p.x_m, p.y_m) for p in self.poses])


def teach(
    arena: Arena, route: str = ROUTE, start: Pose = START, *, seq_id: int = 1, seed: int = 0
) -> TaughtRoute:
    """The supervised run: the instructor's motions are performed exactly (remote control)."""
    rng = np.random.default_rng([seed, 61])
    noise_images = [arena.grab(start, rng) for _ in range(3)]
    pose, records, poses = start, [], []
    for i, motion in enumerate(route):
        records.append(Record(arena.grab(pose, rng), seq_id, i, T0 + 2 * i, motion))
        poses.append(pose)
        pose = arena.move(pose, motion)
    return TaughtRoute(records, poses, noise_images)


def horizontal_shift(current: NDArray, stored: NDArray, max_px: int = 10) -> int:
    """The column shift ``s`` that best maps ``stored`` onto ``current``
    (``current[:, j] ~ stored[:, j - s]``); positive when the view turned left."""
    cur, ref = current.astype(np.float64), stored.astype(np.float64)
    w = cur.shape[1]
    best, best_err = 0, np.inf
    for s in range(-max_px, max_px + 1):
        a = cur[:, max(0, s) : w + min(0, s)]
        b = ref[:, max(0, -s) : w - max(0, s)]
        err = float(np.mean(np.abs(a - b)))
        if err < best_err - 1e-9:
            best, best_err = s, err
    return best


@dataclass
class Run:
    """One autonomous run.

    Attributes:
        poses: Where the robot was at each decision point.
        indices: The sequence index each read returned.
        errors: Prediction errors (steps back in the sequence).
        stopped: True when the memory said ``S``; False after ``max_steps`` or a wall.
        left_arena: True when the robot hit a wall.
        recalls: Distances of each read: (closest, second, mean).
    """

    poses: list[Pose] = field(default_factory=list)
    indices: list[int] = field(default_factory=list)
    errors: int = 0
    stopped: bool = False
    left_arena: bool = False
    recalls: list[tuple[float, float, float]] = field(default_factory=list)

    @property
    def path(self) -> NDArray[np.float64]:
        return np.array([(p.x_m, p.y_m) for p in self.poses])


def follow(
    arena: Arena,
    memory: ViewSequenceMemory,
    start: Pose,
    *,
    rng: np.random.Generator,
    max_steps: int = 165,
    align_px: int = 2,
    align_iterations: int = 3,
    slip: Slip | None = None,
) -> Run:
    """An autonomous run from ``start`` guided by ``memory`` (see the module docstring)."""
    run = Run()
    pose = start
    ambient = 0.7 + rng.normal(0.0, 0.02)  # this run's light
    deg_per_px = arena.hfov_deg / arena.image_px[0]
    for _ in range(max_steps):
        image = arena.grab(pose, rng, ambient)
        got = memory.recall(image)
        run.poses.append(pose)
        run.recalls.append((got.closest, got.second, got.mean))
        if run.indices and got.i < run.indices[-1]:
            run.errors += 1
        run.indices.append(got.i)
        if got.motion == "S":
            run.stopped = True
            break
        for _ in range(align_iterations):
            shift = horizontal_shift(image, got.image)
            if abs(shift) < align_px:
                break
            pose = _turn(pose, -shift * deg_per_px, rng, slip)
            image = arena.grab(pose, rng, ambient)
        pose = arena.move(pose, got.motion, rng, slip)
        if not arena.inside(pose):
            run.left_arena = True
            run.poses.append(pose)
            break
    return run


def _turn(pose: Pose, angle_deg: float, rng: np.random.Generator, slip: Slip | None) -> Pose:
    s = slip or Slip()
    return Pose(pose.x_m, pose.y_m, pose.heading_deg + angle_deg * (1 + rng.normal(0.0, s.turn)))


def path_deviation(path: NDArray[np.float64], taught: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance of each point of ``path`` (n, 2) to the taught polyline (m, 2): shape (n,)."""
    a, b = taught[:-1], taught[1:]
    ab = b - a
    length2 = np.maximum((ab**2).sum(axis=1), 1e-12)
    t = np.clip(((path[:, None, :] - a[None]) * ab[None]).sum(axis=2) / length2[None], 0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    return np.sqrt(((path[:, None, :] - nearest) ** 2).sum(axis=2)).min(axis=1)
