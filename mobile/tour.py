"""A scripted tour of the office: the live base's route through the rooms (``--scene office``).

:class:`Tour` drives along the corridor's centre line, through each room's door to its capture
point, turns once on the spot there (the aligned vectors do not depend on the heading, so the
turn shows it) and leaves the way it came; the hallway points are turned at on the corridor.
It is a function of time: :meth:`Tour.pose_at` gives the pose ``t_s`` seconds into the tour,
which repeats. Moves at ``speed_m_s``, turns at ``turn_deg_s``; no physics, no collisions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from telesdm.errors import ConfigError
from telesdm.mobile.layout import CORRIDOR_HALF_WIDTH_M, Room
from telesdm.mobile.world import Pose

__all__ = ["Leg", "Tour"]

INSIDE_M = 0.7
"""How far past the door the base goes straight before it heads for the capture point."""


@dataclass(frozen=True)
class Leg:
    """One piece of the tour: a straight move (heading fixed) or a turn on the spot.

    Attributes:
        t0_s: Start time within the tour.
        duration_s: How long it takes.
        start, end: Poses at its start and end (a turn's end heading may exceed 360 deg).
        spin_at: The room whose capture point this turn is at, else ``""``.
    """

    t0_s: float
    duration_s: float
    start: Pose
    end: Pose
    spin_at: str = ""

    def pose(self, t_s: float) -> Pose:
        """The pose ``t_s`` seconds into the tour (inside this leg)."""
        f = 1.0 if self.duration_s <= 0 else min(max((t_s - self.t0_s) / self.duration_s, 0), 1)
        a, b = self.start, self.end
        heading = (a.heading_deg + f * (b.heading_deg - a.heading_deg)) % 360.0
        return Pose(a.x_m + f * (b.x_m - a.x_m), a.y_m + f * (b.y_m - a.y_m), heading)


class Tour:
    """A round trip through ``rooms`` (in the order given), repeated forever.

    Args:
        rooms: The places to visit (side rooms and hallway points).
        speed_m_s: Driving speed.
        turn_deg_s: Turning rate on the spot.
        spin_deg: How far the base turns at each capture point (0: not at all).

    >>> from telesdm.mobile.layout import ROOMS
    >>> tour = Tour([r for r in ROOMS if r.name in ("Office 1", "Hallway 2")])
    >>> [leg.spin_at for leg in tour.legs if leg.spin_at]
    ['Office 1', 'Hallway 2']
    >>> tour.pose_at(0.0) == tour.pose_at(tour.duration_s)
    True
    """

    def __init__(
        self,
        rooms: Sequence[Room],
        *,
        speed_m_s: float = 0.5,
        turn_deg_s: float = 45.0,
        spin_deg: float = 360.0,
    ) -> None:
        if not rooms:
            raise ConfigError("rooms", list(rooms), "a tour needs at least one room")
        if not speed_m_s > 0:
            raise ConfigError("speed_m_s", speed_m_s, "must be > 0")
        if not turn_deg_s > 0:
            raise ConfigError("turn_deg_s", turn_deg_s, "must be > 0")
        if not spin_deg >= 0:
            raise ConfigError("spin_deg", spin_deg, "must be >= 0")
        self.rooms = tuple(rooms)
        self.speed_m_s = float(speed_m_s)
        self.turn_deg_s = float(turn_deg_s)
        self.spin_deg = float(spin_deg)
        self.legs: list[Leg] = []
        first = self.entry(self.rooms[0])
        self._pose = Pose(first[0], first[1], 0.0)
        self._t = 0.0
        for room in self.rooms:
            self._visit(room)
        self._go(first)  # back to the start: the tour repeats
        self._turn_to(0.0)
        self.duration_s = self._t

    # -- building ------------------------------------------------------------------------------
    @staticmethod
    def entry(room: Room) -> tuple[float, float]:
        """Where on the corridor's centre line the visit of ``room`` begins."""
        if room.side == "C":
            return room.capture_xy_m[0], 0.0
        return room.x0_m + (room.door_u_m if room.door_u_m is not None else room.width_m / 2), 0.0

    def _add(self, end: Pose, duration_s: float, spin_at: str = "") -> None:
        if duration_s > 0:
            self.legs.append(Leg(self._t, duration_s, self._pose, end, spin_at))
            self._t += duration_s
        self._pose = Pose(end.x_m, end.y_m, end.heading_deg % 360.0)

    def _turn_to(self, heading_deg: float) -> None:
        h0 = self._pose.heading_deg
        delta = (heading_deg - h0 + 180.0) % 360.0 - 180.0  # the short way round
        p = self._pose
        self._add(Pose(p.x_m, p.y_m, h0 + delta), abs(delta) / self.turn_deg_s)

    def _go(self, xy: tuple[float, float]) -> None:
        p = self._pose
        dx, dy = xy[0] - p.x_m, xy[1] - p.y_m
        dist = math.hypot(dx, dy)
        if dist < 1e-9:
            return
        self._turn_to(math.degrees(math.atan2(dy, dx)))
        h = self._pose.heading_deg
        self._add(Pose(xy[0], xy[1], h), dist / self.speed_m_s)

    def _spin(self, name: str) -> None:
        p = self._pose
        end = Pose(p.x_m, p.y_m, p.heading_deg + self.spin_deg)
        self._add(end, self.spin_deg / self.turn_deg_s, spin_at=name)

    def _visit(self, room: Room) -> None:
        entry = self.entry(room)
        self._go(entry)
        if room.side == "C":
            self._go(room.capture_xy_m)
            self._spin(room.name)
            return
        s = 1.0 if room.side == "N" else -1.0
        inside = (entry[0], s * (CORRIDOR_HALF_WIDTH_M + INSIDE_M))
        self._go(inside)
        self._go(room.capture_xy_m)
        self._spin(room.name)
        self._go(inside)
        self._go(entry)

    # -- reading -------------------------------------------------------------------------------
    def leg_at(self, t_s: float) -> Leg:
        """The leg under way ``t_s`` seconds into the tour (the tour repeats)."""
        t = t_s % self.duration_s if self.duration_s > 0 else 0.0
        lo, hi = 0, len(self.legs) - 1
        while lo < hi:  # the last leg starting at or before t
            mid = (lo + hi + 1) // 2
            if self.legs[mid].t0_s <= t:
                lo = mid
            else:
                hi = mid - 1
        return self.legs[lo]

    def pose_at(self, t_s: float) -> Pose:
        """The base's pose ``t_s`` seconds into the tour."""
        if not self.legs:
            return self._pose
        t = t_s % self.duration_s
        return self.leg_at(t).pose(t)
