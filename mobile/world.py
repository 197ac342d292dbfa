"""The office floor in pybullet, and how it differs from one day to the next (Sect. 8.3.2).

:class:`OfficeWorld` builds :data:`~telesdm.mobile.layout.ROOMS` in a private DIRECT client
(never pybullet's default client: other code in the process may use it). :meth:`set_day`
applies one day's variations -- furniture moved, doors open or closed, the lighting -- and
:meth:`visit` puts the robot into a room at a jittered pose and heading, with people (boxes)
standing around. Everything is drawn from ``numpy.random.default_rng([seed, day, ...])``: the
same seed and day give the same world.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet

from telesdm.mobile.furniture import MOBILITY, Part, make_body, parts
from telesdm.mobile.layout import (
    CORRIDOR_HALF_WIDTH_M,
    FLOOR_LENGTH_M,
    ROOMS,
    WALL_HEIGHT_M,
    Decor,
    Room,
)

__all__ = ["BulletWorld", "Lighting", "OfficeWorld", "Pose", "direct_client"]

WALL_M = 0.1
DOOR_HEIGHT_M = 2.05
ROBOT_RADIUS_M = 0.3
N_PEOPLE = 4
PARKED = (0.0, 0.0, -50.0)
WALL_RGB = {
    "office": (0.9, 0.9, 0.87),
    "lab": (0.84, 0.88, 0.9),
    "workshop": (0.72, 0.72, 0.7),
    "archive": (0.87, 0.85, 0.79),
    "kitchen": (0.92, 0.86, 0.7),
    "elevator": (0.8, 0.8, 0.82),
    "hallway": (0.86, 0.84, 0.76),
}
FLOOR_RGB = {
    "workshop": (0.4, 0.42, 0.4),
    "kitchen": (0.7, 0.68, 0.62),
    "hallway": (0.45, 0.45, 0.47),
}


@dataclass(frozen=True)
class Pose:
    """A planar robot pose: position (m) and heading (deg, counter-clockwise from +x)."""

    x_m: float
    y_m: float
    heading_deg: float


@dataclass(frozen=True)
class Lighting:
    """The TinyRenderer light of one day (``getCameraImage``'s light arguments)."""

    direction: tuple[float, float, float] = (0.3, 0.2, 1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.65
    diffuse: float = 0.4


class BulletWorld:
    """A private pybullet DIRECT client: attribute access binds its id to pybullet's functions.

    (``pybullet_utils.bullet_client.BulletClient`` does the same but prints ``argv[0]=`` on
    stdout when it connects, which would land in an eval's output.)
    """

    def __init__(self) -> None:
        self.id = int(pybullet.connect(pybullet.DIRECT))

    def __getattr__(self, name: str) -> Any:
        attribute = getattr(pybullet, name)
        if callable(attribute):
            return functools.partial(attribute, physicsClientId=self.id)
        return attribute

    def disconnect(self) -> None:
        """Disconnect (idempotent)."""
        if self.id >= 0:
            with contextlib.suppress(pybullet.error):
                pybullet.disconnect(physicsClientId=self.id)
            self.id = -1


def direct_client() -> BulletWorld:
    """A private pybullet DIRECT client (its own id; nothing here uses the default client)."""
    return BulletWorld()


def _quat(yaw_deg: float) -> tuple[float, float, float, float]:
    h = np.radians(yaw_deg) / 2
    return (0.0, 0.0, float(np.sin(h)), float(np.cos(h)))


class OfficeWorld:
    """The office floor of Ch. 8 in a private pybullet client (see the module docstring).

    Args:
        seed: Seed of every variation.
        rooms: The rooms to build (default: all 18 of :data:`ROOMS`).
    """

    def __init__(self, seed: int = 0, rooms: tuple[Room, ...] = ROOMS) -> None:
        self.seed = int(seed)
        self.rooms = {r.name: r for r in rooms}
        self.client = direct_client()
        self.lighting = Lighting()
        self.day: int | None = None
        self._furniture: list[tuple[Room, int, float, float, float, float]] = []
        self._doors: list[tuple[Room, int]] = []
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # -- building -----------------------------------------------------------------------------
    def _static(self, part_list: list[Part]) -> int:
        return make_body(self.client, part_list)

    def _build(self) -> None:
        c = self.client
        c.setGravity(0, 0, 0)
        span, depth = FLOOR_LENGTH_M + 2, 20.0
        floor = Part((FLOOR_LENGTH_M / 2, 0, -0.05), (span / 2, depth / 2, 0.05), (0.5, 0.5, 0.5))
        ceiling = Part(
            (FLOOR_LENGTH_M / 2, 0, WALL_HEIGHT_M + 0.05),
            (span / 2, depth / 2, 0.05),
            (0.95, 0.95, 0.95),
        )
        self._floors = {self._static([floor, ceiling])}
        self._corridor()
        for room in self.rooms.values():
            if room.side != "C":
                self._side_room(room)
            for item in room.items:
                x, y = room.to_world(item.u_m, item.v_m)
                yaw = room.yaw_to_world(item.yaw_deg)
                body = make_body(c, parts(item.kind))
                c.resetBasePositionAndOrientation(body, (x, y, 0.0), _quat(yaw))
                self._furniture.append((room, body, x, y, yaw, MOBILITY.get(item.kind, 0.0)))
        self._fillers()
        self._people = [make_body(c, parts("person")) for _ in range(N_PEOPLE)]
        for body in self._people:
            c.resetBasePositionAndOrientation(body, PARKED, _quat(0))
        self.robot = make_body(
            c,
            [
                Part(
                    (0, 0, 0.5), (ROBOT_RADIUS_M * 0.7, ROBOT_RADIUS_M * 0.7, 0.5), (0.3, 0.3, 0.3)
                ),
                Part((0, 0, 1.2), (0.03, 0.03, 0.15), (0.2, 0.2, 0.2)),
            ],
        )
        c.resetBasePositionAndOrientation(self.robot, PARKED, _quat(0))

    def _wall(self, x0: float, y0: float, x1: float, y1: float, rgb, z0: float = 0.0) -> None:
        """A wall of thickness WALL_M from (x0, y0) to (x1, y1) (axis-aligned), z0..ceiling."""
        cx, cy, h = (x0 + x1) / 2, (y0 + y1) / 2, (WALL_HEIGHT_M - z0) / 2
        hx = max(abs(x1 - x0) / 2, WALL_M / 2)
        hy = max(abs(y1 - y0) / 2, WALL_M / 2)
        self._static([Part((cx, cy, z0 + h), (hx, hy, h), rgb)])

    def _front_wall(self, room: Room, y: float, rgb) -> None:
        """The corridor wall of ``room`` with its door opening (and the lintel above it)."""
        x0, x1 = room.x0_m, room.x0_m + room.width_m
        centre = room.x0_m + (room.door_u_m if room.door_u_m is not None else room.width_m / 2)
        a, b = centre - room.door_width_m / 2, centre + room.door_width_m / 2
        for lo, hi in ((x0, a), (b, x1)):
            if hi - lo > 0.01:
                self._wall(lo, y, hi, y, rgb)
        self._wall(a, y, b, y, rgb, z0=DOOR_HEIGHT_M + 0.05)
        if room.door_u_m is not None:
            leaf = make_body(
                self.client,
                [
                    Part(
                        (0, 0, DOOR_HEIGHT_M / 2),
                        (room.door_width_m / 2 - 0.01, 0.02, DOOR_HEIGHT_M / 2),
                        (0.45, 0.32, 0.2),
                    )
                ],
            )
            self._doors.append((room, leaf))

    def _side_room(self, room: Room) -> None:
        rgb = WALL_RGB[room.kind]
        s = 1.0 if room.side == "N" else -1.0
        front = s * CORRIDOR_HALF_WIDTH_M
        back = s * (CORRIDOR_HALF_WIDTH_M + room.depth_m)
        x0, x1 = room.x0_m, room.x0_m + room.width_m
        self._front_wall(room, front, WALL_RGB["hallway"])
        # the corridor side of the front wall keeps the hallway colour; the room side its own
        self._wall(x0, front + s * 0.051, x1, front + s * 0.051, rgb, z0=DOOR_HEIGHT_M + 0.06)
        self._wall(x0, back, x1, back, rgb)
        self._wall(x0, front, x0, back, rgb)
        self._wall(x1, front, x1, back, rgb)
        floor_rgb = FLOOR_RGB.get(room.kind, (0.6, 0.55, 0.5))
        lo, hi = sorted((front, back))
        centre = ((x0 + x1) / 2, (lo + hi) / 2, -0.004)
        self._floors.add(
            self._static([Part(centre, (room.width_m / 2, (hi - lo) / 2, 0.005), floor_rgb)])
        )
        for k in range(max(1, int(room.width_m // 3))):  # ceiling lights
            u = room.width_m * (k + 0.5) / max(1, int(room.width_m // 3))
            self._static(
                [
                    Part(
                        (x0 + u, (lo + hi) / 2, WALL_HEIGHT_M - 0.01),
                        (0.3, 0.6, 0.01),
                        (1.0, 1.0, 0.97),
                    )
                ]
            )
        for d in room.decor:
            self._decor(room, d)

    def _decor(self, room: Room, d: Decor) -> None:
        """A 1 cm panel on the inner face of a wall."""
        t = 0.01
        half_t = WALL_M / 2 + t / 2
        if room.side == "C":
            y_n, y_s = CORRIDOR_HALF_WIDTH_M - half_t, -CORRIDOR_HALF_WIDTH_M + half_t
            centre, half = {
                "north": ((d.at_m, y_n, d.z_m), (d.w_m / 2, t / 2, d.h_m / 2)),
                "south": ((d.at_m, y_s, d.z_m), (d.w_m / 2, t / 2, d.h_m / 2)),
                "west": ((half_t, d.at_m, d.z_m), (t / 2, d.w_m / 2, d.h_m / 2)),
                "east": ((FLOOR_LENGTH_M - half_t, d.at_m, d.z_m), (t / 2, d.w_m / 2, d.h_m / 2)),
            }[d.wall]
        else:
            s = 1.0 if room.side == "N" else -1.0
            back = s * (CORRIDOR_HALF_WIDTH_M + room.depth_m - half_t)
            x0, x1 = room.x0_m + half_t, room.x0_m + room.width_m - half_t
            y_at = s * (CORRIDOR_HALF_WIDTH_M + d.at_m)
            centre, half = {
                "back": ((room.x0_m + d.at_m, back, d.z_m), (d.w_m / 2, t / 2, d.h_m / 2)),
                "west": ((x0, y_at, d.z_m), (t / 2, d.w_m / 2, d.h_m / 2)),
                "east": ((x1, y_at, d.z_m), (t / 2, d.w_m / 2, d.h_m / 2)),
            }[d.wall]
        self._static([Part(centre, half, d.rgb)])

    def _corridor(self) -> None:
        rgb = WALL_RGB["hallway"]
        w = CORRIDOR_HALF_WIDTH_M
        self._wall(0.0, -w, 0.0, w, rgb)
        self._wall(FLOOR_LENGTH_M, -w, FLOOR_LENGTH_M, w, rgb)
        for x in np.arange(2.0, FLOOR_LENGTH_M, 4.0):
            self._static(
                [Part((float(x), 0.0, WALL_HEIGHT_M - 0.01), (0.6, 0.3, 0.01), (1.0, 1.0, 0.97))]
            )
        for room in self.rooms.values():
            for d in room.decor if room.side == "C" else ():
                self._decor(room, d)

    def _fillers(self) -> None:
        """Corridor walls where no room of the set opens (closed meeting rooms, stairs)."""
        for side, s in (("N", 1.0), ("S", -1.0)):
            ends = [r.x0_m + r.width_m for r in self.rooms.values() if r.side == side]
            x0 = max(ends, default=0.0)
            if x0 < FLOOR_LENGTH_M:
                self._wall(
                    x0,
                    s * CORRIDOR_HALF_WIDTH_M,
                    FLOOR_LENGTH_M,
                    s * CORRIDOR_HALF_WIDTH_M,
                    WALL_RGB["hallway"],
                )

    # -- days and visits ------------------------------------------------------------------------
    def set_day(self, day: int) -> None:
        """Apply day ``day``'s furniture, doors and lighting (deterministic in seed and day)."""
        rng = np.random.default_rng([self.seed, int(day), 1])
        c = self.client
        for room, body, x, y, yaw, sigma in self._furniture:
            if sigma > 0:
                dx, dy = rng.normal(0.0, sigma, 2)
                dyaw = rng.uniform(-180, 180) if sigma > 0.3 else rng.normal(0.0, 8.0)
                nx, ny = self._inside(room, x + dx, y + dy)
                c.resetBasePositionAndOrientation(body, (nx, ny, 0.0), _quat(yaw + dyaw))
        for room, leaf in self._doors:
            open_ = rng.random() < (0.8 if room.kind == "kitchen" else 0.5)
            self._place_door(room, leaf, open_)
        az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(30), np.radians(80))
        tint = rng.uniform(0.9, 1.0, 3)
        self.lighting = Lighting(
            direction=(
                float(np.cos(az) * np.cos(el)),
                float(np.sin(az) * np.cos(el)),
                float(np.sin(el)),
            ),
            color=(float(tint[0]), float(tint[1]), float(tint[2])),
            ambient=float(rng.uniform(0.5, 0.8)),
            diffuse=float(rng.uniform(0.25, 0.55)),
        )
        self.day = int(day)

    def _inside(self, room: Room, x: float, y: float, margin: float = 0.35) -> tuple[float, float]:
        if room.side == "C":
            return float(np.clip(x, margin, FLOOR_LENGTH_M - margin)), float(
                np.clip(y, -CORRIDOR_HALF_WIDTH_M + margin, CORRIDOR_HALF_WIDTH_M - margin)
            )
        lo_y, hi_y = sorted((room.to_world(0, 0)[1], room.to_world(0, room.depth_m)[1]))
        return (
            float(np.clip(x, room.x0_m + margin, room.x0_m + room.width_m - margin)),
            float(np.clip(y, lo_y + margin, hi_y - margin)),
        )

    def _place_door(self, room: Room, leaf: int, open_: bool) -> None:
        s = 1.0 if room.side == "N" else -1.0
        assert room.door_u_m is not None
        centre = room.x0_m + room.door_u_m
        y = s * CORRIDOR_HALF_WIDTH_M
        if not open_:
            self.client.resetBasePositionAndOrientation(leaf, (centre, y, 0.0), _quat(0))
            return
        hinge = centre - room.door_width_m / 2  # swung into the room, against its west side
        pos = (hinge + 0.08, y + s * room.door_width_m / 2, 0.0)
        self.client.resetBasePositionAndOrientation(leaf, pos, _quat(90))

    def set_door(self, name: str, open_: bool) -> None:
        """Open or close the door of room ``name`` (a room without a door leaf: nothing)."""
        for room, leaf in self._doors:
            if room.name == name:
                self._place_door(room, leaf, open_)

    def place(self, pose: Pose) -> None:
        """Put the robot at ``pose`` (no collision check: the live tour drives it so)."""
        self.client.resetBasePositionAndOrientation(
            self.robot, (pose.x_m, pose.y_m, 0.0), _quat(pose.heading_deg)
        )

    def clear_people(self) -> None:
        """Take every person (box) off the floor."""
        for body in self._people:
            self.client.resetBasePositionAndOrientation(body, PARKED, _quat(0))

    def door_open(self, name: str) -> bool:
        """Whether the door of room ``name`` stands open today (False for a room without one)."""
        for room, leaf in self._doors:
            if room.name == name:
                (_, _, _), orn = self.client.getBasePositionAndOrientation(leaf)
                return abs(orn[2]) > 0.1
        return False

    def visit(
        self, name: str, visit: int = 0, *, jitter_m: float = 0.3, people: bool = True
    ) -> Pose:
        """Put the robot into room ``name`` for a visit on the current day.

        The pose is the room's capture point moved by up to ``jitter_m`` (twice that along a
        hallway), with a uniformly random heading; up to three people stand in the room.

        Returns:
            The robot's true pose.
        """
        if self.day is None:
            self.set_day(0)
        room = self.rooms[name]
        rng = np.random.default_rng([self.seed, int(self.day or 0), int(visit), _index(name), 2])
        cx, cy = room.capture_xy_m
        c = self.client
        for _ in range(50):
            if room.side == "C":
                x, y = cx + rng.uniform(-2, 2) * jitter_m, cy + rng.uniform(-1, 1) * jitter_m * 0.8
            else:
                r, a = jitter_m * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
                x, y = cx + r * np.cos(a), cy + r * np.sin(a)
            heading = float(rng.uniform(0.0, 360.0))
            c.resetBasePositionAndOrientation(self.robot, (x, y, 0.0), _quat(heading))
            if not self._touching(self.robot, 0.05):
                break
        for k, body in enumerate(self._people):
            n = int(rng.choice(4, p=(0.45, 0.3, 0.15, 0.1))) if people else 0
            if k >= n:
                c.resetBasePositionAndOrientation(body, PARKED, _quat(0))
                continue
            for _ in range(30):
                if room.side == "C":
                    px, py = x + rng.uniform(-5, 5), rng.uniform(-1, 1)
                else:
                    px, py = room.to_world(
                        rng.uniform(0, room.width_m), rng.uniform(0, room.depth_m)
                    )
                px, py = self._inside(room, px, py, 0.3)
                if np.hypot(px - x, py - y) < 0.9:
                    continue
                c.resetBasePositionAndOrientation(body, (px, py, 0.0), _quat(rng.uniform(0, 360)))
                if not self._touching(body, 0.02):
                    break
            else:
                c.resetBasePositionAndOrientation(body, PARKED, _quat(0))
        return Pose(float(x), float(y), heading)

    def _touching(self, body: int, distance: float) -> bool:
        c = self.client
        lo, hi = c.getAABB(body)
        lo = (lo[0] - distance, lo[1] - distance, 0.02)
        hi = (hi[0] + distance, hi[1] + distance, hi[2])
        for other, _ in c.getOverlappingObjects(lo, hi) or ():
            if (
                other != body
                and other not in self._floors
                and c.getClosestPoints(body, other, distance)
            ):
                return True
        return False

    def close(self) -> None:
        """Disconnect the private client (idempotent)."""
        if getattr(self, "client", None) is not None:
            self.client.disconnect()

    def __enter__(self) -> OfficeWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _index(name: str) -> int:
    return sum(ord(ch) * (k + 1) for k, ch in enumerate(name))
