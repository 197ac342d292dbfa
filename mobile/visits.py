"""Visits "across days" (Sect. 8.3.2) turned into the crossmodal vectors of Eq. 8.4.

A visit is one capture in one room on one day: the world set to that day
(:meth:`~telesdm.mobile.world.OfficeWorld.set_day`), the robot placed with its jitter
(:meth:`~telesdm.mobile.world.OfficeWorld.visit`), a laser scan and an omni panorama taken, and
both aligned with the heading the robot believes it has (its compass, with a small error).
:func:`collect` returns them as ``X`` of shape (n_visits, 722 + 36) and room labels ``y``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from telesdm.mobile.layout import room_names
from telesdm.mobile.sensors import Laser360, OmniCamera, align_scan, edge_slices
from telesdm.mobile.world import OfficeWorld, Pose

__all__ = [
    "Capture",
    "Sensing",
    "Visit",
    "capture",
    "collect",
    "crossmodal_vector",
    "modality_blocks",
]


@dataclass(frozen=True, kw_only=True)
class Sensing:
    """How the base senses: its two sensors and the feature settings.

    Attributes:
        laser: The 360 deg laser.
        camera: The omni camera.
        tau_deg: Slice width of Eq. 8.2.
        edge_threshold: Sobel magnitude of an edge pixel (grey levels).
        compass_noise_deg: Standard deviation of the heading the robot believes it has.
    """

    laser: Laser360 = field(default_factory=Laser360)
    camera: OmniCamera = field(default_factory=OmniCamera)
    tau_deg: float = 10.0
    edge_threshold: float = 40.0
    compass_noise_deg: float = 1.0

    @property
    def n_laser(self) -> int:
        return self.laser.n_beams

    @property
    def n_vision(self) -> int:
        return round(360.0 / self.tau_deg)


def modality_blocks(sensing: Sensing) -> dict[str, slice]:
    """Where each modality lies in the crossmodal vector (Eq. 8.4)."""
    return {
        "laser": slice(0, sensing.n_laser),
        "vision": slice(sensing.n_laser, sensing.n_laser + sensing.n_vision),
    }


@dataclass(frozen=True)
class Visit:
    """One capture: where it was taken and what the robot sensed.

    Attributes:
        room: Room name (the label).
        day: Day of the capture.
        pose: The robot's true pose.
        heading_deg: The heading the robot believed (compass), used for the alignment.
        x: The crossmodal vector of Eq. 8.4, shape (n_laser + n_vision,).
    """

    room: str
    day: int
    pose: Pose
    heading_deg: float
    x: NDArray[np.float64]


@dataclass(frozen=True)
class Capture:
    """What the base senses at one pose, as its sensors give it (the live side publishes it).

    Attributes:
        ranges: Laser ranges in the robot frame, metres, shape (n_beams,).
        heading_deg: The heading the robot believes it has (compass).
        slices: Edge pixels per slice, aligned to the compass direction 0, shape (n_slices,).
    """

    ranges: NDArray[np.float64]
    heading_deg: float
    slices: NDArray[np.float64]


def capture(
    world: OfficeWorld, sensing: Sensing, pose: Pose, rng: np.random.Generator | None
) -> Capture:
    """Put the robot at ``pose``, take a scan and a panorama, and count the edge slices."""
    world.place(pose)
    ranges, _ = sensing.laser.scan(world.client, pose, rng)
    pano = sensing.camera.panorama(world.client, pose, world.lighting, rng)
    noise = rng.normal(0.0, sensing.compass_noise_deg) if rng is not None else 0.0
    heading = float(pose.heading_deg + noise)
    slices = edge_slices(pano, heading, tau_deg=sensing.tau_deg, threshold=sensing.edge_threshold)
    return Capture(ranges, heading, slices)


def crossmodal_vector(
    sensing: Sensing, ranges: NDArray[np.float64], heading_deg: float, slices: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Eq. 8.4's vector from a raw scan, its compass heading and the aligned edge slices."""
    laser = align_scan(np.asarray(ranges, np.float64), sensing.laser.angles_deg, heading_deg)
    return np.concatenate([laser, np.asarray(slices, np.float64)])


def sense(world: OfficeWorld, sensing: Sensing, room: str, day: int, visit: int = 0) -> Visit:
    """Set ``day`` (if not already set), visit ``room`` and return the capture."""
    if world.day != day:
        world.set_day(day)
    pose = world.visit(room, visit)
    rng = np.random.default_rng([world.seed, day, visit, 3, room_names().index(room)])
    ranges, _ = sensing.laser.scan(world.client, pose, rng)
    pano = sensing.camera.panorama(world.client, pose, world.lighting, rng)
    heading = pose.heading_deg + rng.normal(0.0, sensing.compass_noise_deg)
    laser = align_scan(ranges, sensing.laser.angles_deg, heading)
    vision = edge_slices(pano, heading, tau_deg=sensing.tau_deg, threshold=sensing.edge_threshold)
    return Visit(room, day, pose, float(heading), np.concatenate([laser, vision]))


def collect(
    world: OfficeWorld,
    sensing: Sensing,
    days_per_room: Mapping[str, Sequence[int]],
) -> tuple[NDArray[np.float64], NDArray[np.str_], list[Visit]]:
    """Visit every room on each of its days (day by day, as a robot would).

    Args:
        world: The office.
        sensing: Sensors and feature settings.
        days_per_room: Room name -> the days it is visited.

    Returns:
        ``(X, y, visits)``: vectors of shape (n_visits, n_features), room labels of shape
        (n_visits,), and the visits themselves.
    """
    plan = sorted((d, room) for room, days in days_per_room.items() for d in days)
    visits = [sense(world, sensing, room, d) for d, room in plan]
    X = (
        np.stack([v.x for v in visits])
        if visits
        else np.zeros((0, sensing.n_laser + sensing.n_vision))
    )
    y = np.array([v.room for v in visits])
    return X, y, visits
