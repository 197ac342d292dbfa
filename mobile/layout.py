"""The office floor of Ch. 8 as data: 18 rooms of the thesis' kinds along one long hallway.

A corridor runs along x; side rooms open onto it from the north (+y) and the south (-y), each
through a door (the elevator lobby through an open alcove). Six capture points on the corridor
are the hallways of Table 8.1. Furniture and wall decorations are placed in room-local
coordinates ``(u, v)``: ``u`` along the corridor from the room's west wall, ``v`` away from the
corridor; south rooms are mirrored. Similar rooms are similar on purpose (Fig. 8.6): five
offices of one size, two archives, two labs, six hallway points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = [
    "CORRIDOR_HALF_WIDTH_M",
    "FLOOR_LENGTH_M",
    "ROOMS",
    "SIMILAR_ROOMS",
    "WALL_HEIGHT_M",
    "Decor",
    "Item",
    "Room",
    "place_of",
    "room_names",
]

FLOOR_LENGTH_M = 40.0
CORRIDOR_HALF_WIDTH_M = 1.1
WALL_HEIGHT_M = 2.5
DOOR_WIDTH_M = 0.9


@dataclass(frozen=True)
class Item:
    """A piece of furniture, room-local.

    Attributes:
        kind: A shape of :mod:`telesdm.mobile.furniture` (``"desk"``, ``"chair"``, ...).
        u_m, v_m: Centre in room-local coordinates, metres.
        yaw_deg: Rotation about z, room-local (south rooms mirror it).
    """

    kind: str
    u_m: float
    v_m: float
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class Decor:
    """A flat thing on a wall (poster, window, board), seen by the camera only.

    Attributes:
        wall: In a side room ``"back"`` (far from the corridor), ``"west"`` or ``"east"``; on
            the corridor ``"north"``, ``"south"``, ``"west"`` or ``"east"`` (its end walls).
        at_m: Centre along the wall: in a side room metres from its west (or front) end; on
            the corridor the world x (north, south) or y (west, east).
        z_m: Height of the centre, metres.
        w_m, h_m: Width and height, metres.
        rgb: Colour, each in [0, 1].
    """

    wall: str
    at_m: float
    z_m: float
    w_m: float
    h_m: float
    rgb: tuple[float, float, float]


@dataclass(frozen=True)
class Room:
    """One of the 18 places of Table 8.1.

    Attributes:
        name: ``"Office 1"``, ``"Hallway 3"``, ...
        kind: ``"office"``, ``"lab"``, ``"workshop"``, ``"archive"``, ``"kitchen"``,
            ``"elevator"`` or ``"hallway"``.
        side: ``"N"`` or ``"S"`` of the corridor, ``"C"`` for a hallway point.
        x0_m, width_m, depth_m: West edge, width along x and depth away from the corridor.
        door_u_m: Centre of the door along the front wall (room-local u); None: no door leaf
            (an open alcove).
        capture_uv_m: The nominal capture point, room-local (for a hallway: x, y).
        items: Furniture.
        decor: Wall decorations.
        n_train: Training visits (Table 8.1).
    """

    name: str
    kind: str
    side: str
    x0_m: float
    width_m: float
    depth_m: float
    door_u_m: float | None
    capture_uv_m: tuple[float, float]
    items: tuple[Item, ...] = ()
    decor: tuple[Decor, ...] = ()
    n_train: int = 6
    door_width_m: float = field(default=DOOR_WIDTH_M)

    def to_world(self, u: float, v: float) -> tuple[float, float]:
        """Room-local ``(u, v)`` to world ``(x, y)``, metres."""
        if self.side == "C":
            return u, v
        y = CORRIDOR_HALF_WIDTH_M + v if self.side == "N" else -CORRIDOR_HALF_WIDTH_M - v
        return self.x0_m + u, y

    def yaw_to_world(self, yaw_deg: float) -> float:
        """Room-local yaw to world yaw (south rooms are mirrored), degrees."""
        return -yaw_deg if self.side == "S" else yaw_deg

    @property
    def capture_xy_m(self) -> tuple[float, float]:
        """The nominal capture point in world coordinates, metres."""
        return self.to_world(*self.capture_uv_m)


WINDOW = (0.75, 0.85, 0.95)


def _office(
    name: str,
    side: str,
    x0: float,
    door_u: float,
    items: tuple[Item, ...],
    poster: tuple[str, float, tuple[float, float, float]],
    n: int,
) -> Room:
    """A 4 m x 5 m office with a window in its back wall and one poster."""
    wall, at, rgb = poster
    decor = (Decor("back", 2.0, 1.5, 1.8, 1.1, WINDOW), Decor(wall, at, 1.6, 0.8, 0.6, rgb))
    return Room(name, "office", side, x0, 4.0, 5.0, door_u, (2.0, 2.3), items, decor, n)


OFFICES = {
    "Office 1": (  # one desk under the window, a shelf on the west wall
        0.8,
        (
            Item("desk", 2.0, 4.3, 0.0),
            Item("chair", 2.0, 3.6, 180.0),
            Item("shelf", 0.3, 2.6, 90.0),
            Item("cabinet", 3.7, 1.0, 90.0),
        ),
        ("west", 3.8, (0.8, 0.2, 0.2)),
    ),
    "Office 2": (  # two desks face to face in the middle, the door at the east end
        3.2,
        (
            Item("desk", 1.6, 2.9, 0.0),
            Item("desk", 1.6, 3.7, 180.0),
            Item("chair", 1.6, 2.2, 0.0),
            Item("chair", 1.6, 4.4, 180.0),
            Item("shelf", 3.7, 3.6, 90.0),
        ),
        ("west", 2.5, (0.2, 0.3, 0.8)),
    ),
    "Office 3": (  # a desk along the west wall, a small round table at the back
        0.8,
        (
            Item("desk", 0.45, 3.0, 90.0),
            Item("chair", 1.1, 3.0, 0.0),
            Item("table", 2.8, 4.1, 0.0),
            Item("chair", 2.8, 3.4, 0.0),
            Item("shelf", 3.7, 1.5, 90.0),
        ),
        ("east", 3.6, (0.2, 0.7, 0.3)),
    ),
    "Office 4": (  # desks in an L along the east and back walls, two cabinets
        0.8,
        (
            Item("desk", 3.55, 2.6, 90.0),
            Item("desk", 2.0, 4.55, 0.0),
            Item("chair", 2.9, 3.6, 45.0),
            Item("cabinet", 0.3, 3.9, 90.0),
            Item("cabinet", 0.3, 4.5, 90.0),
        ),
        ("west", 2.2, (0.9, 0.7, 0.1)),
    ),
    "Office 5": (  # a desk at the back left, a sofa along the east wall
        0.8,
        (
            Item("desk", 1.0, 4.3, 0.0),
            Item("chair", 1.0, 3.6, 180.0),
            Item("sofa", 3.55, 2.8, 90.0),
            Item("shelf", 2.6, 4.75, 0.0),
        ),
        ("east", 1.8, (0.6, 0.2, 0.6)),
    ),
}
"""Five offices of one size, each furnished its own way: door, desk, table, shelf."""


def _offices(side: str, names_x0: tuple[tuple[str, float, int], ...]) -> tuple[Room, ...]:
    return tuple(_office(name, side, x0, *OFFICES[name], n) for name, x0, n in names_x0)


def _rooms() -> tuple[Room, ...]:
    north = (
        *_offices("N", (("Office 1", 0.0, 3), ("Office 2", 4.0, 3))),
        Room(
            "Lab 1",
            "lab",
            "N",
            8.0,
            7.5,
            6.5,
            1.0,
            (3.8, 3.0),
            (
                Item("bench", 1.8, 5.9, 0.0),
                Item("bench", 5.0, 5.9, 0.0),
                Item("bench", 3.8, 3.6, 0.0),
                Item("rack", 7.1, 4.5, 90.0),
                Item("chair", 3.2, 4.3, 0.0),
                Item("chair", 1.5, 5.2, 180.0),
                Item("table", 6.2, 1.6, 90.0),
            ),
            (
                Decor("back", 2.5, 1.5, 2.4, 1.1, WINDOW),
                Decor("back", 5.8, 1.5, 2.4, 1.1, WINDOW),
                Decor("west", 2.5, 1.4, 1.6, 1.0, (0.95, 0.95, 0.95)),  # whiteboard
            ),
            4,
        ),
        Room(
            "Kitchen",
            "kitchen",
            "N",
            15.5,
            5.0,
            5.0,
            0.7,
            (2.6, 2.2),
            (
                Item("counter", 2.5, 4.7, 0.0),
                Item("fridge", 4.55, 4.6, 0.0),
                Item("table", 2.4, 2.4, 0.0),
                Item("chair", 1.6, 2.4, 90.0),
                Item("chair", 3.2, 2.4, -90.0),
                Item("chair", 2.4, 3.1, 180.0),
            ),
            (
                Decor("back", 1.5, 1.7, 1.2, 0.5, (0.6, 0.4, 0.2)),  # wall cupboard
                Decor("back", 3.2, 1.7, 1.2, 0.5, (0.6, 0.4, 0.2)),
                Decor("east", 2.5, 1.5, 1.2, 1.0, WINDOW),
            ),
            6,
        ),
        *_offices("N", (("Office 3", 20.5, 6), ("Office 4", 24.5, 7))),
        Room(
            "Archive 1",
            "archive",
            "N",
            28.5,
            3.5,
            5.0,
            0.7,
            (1.6, 1.6),
            (
                Item("stack", 2.6, 2.8, 90.0),
                Item("stack", 3.3, 2.8, 90.0),
                Item("stack", 1.4, 4.6, 0.0),
                Item("cabinet", 0.3, 3.2, 90.0),
            ),
            (Decor("west", 1.5, 1.6, 0.5, 0.7, (0.9, 0.9, 0.4)),),
            6,
        ),
    )
    south = (
        Room(
            "Workshop",
            "workshop",
            "S",
            0.0,
            9.0,
            7.0,
            7.8,
            (4.5, 3.4),
            (
                Item("workbench", 1.8, 6.4, 0.0),
                Item("workbench", 4.5, 6.4, 0.0),
                Item("machine", 1.4, 2.8, 90.0),
                Item("machine", 7.5, 4.5, 90.0),
                Item("toolcab", 0.35, 5.2, 90.0),
                Item("toolcab", 6.8, 6.6, 0.0),
                Item("table", 4.2, 1.6, 0.0),
                Item("chair", 4.5, 5.6, 0.0),
            ),
            (
                Decor("back", 3.0, 1.6, 2.0, 1.0, WINDOW),
                Decor("west", 5.0, 1.5, 1.4, 0.9, (0.3, 0.3, 0.3)),  # tool wall
            ),
            5,
        ),
        Room(
            "Elevator",
            "elevator",
            "S",
            9.0,
            3.0,
            3.0,
            None,
            (1.5, 1.2),
            (Item("plant", 0.4, 0.6, 0.0), Item("bin", 2.6, 0.5, 0.0)),
            (
                Decor("back", 0.9, 1.05, 0.95, 2.1, (0.55, 0.55, 0.6)),  # elevator doors
                Decor("back", 2.1, 1.05, 0.95, 2.1, (0.55, 0.55, 0.6)),
                Decor("east", 1.5, 1.3, 0.15, 0.25, (0.2, 0.2, 0.2)),
            ),
            6,
            door_width_m=2.6,
        ),
        Room(
            "Lab 2",
            "lab",
            "S",
            12.0,
            7.5,
            6.5,
            6.4,
            (3.6, 3.1),
            (
                Item("bench", 2.0, 5.9, 0.0),
                Item("bench", 0.5, 3.2, 90.0),
                Item("bench", 4.5, 3.4, 0.0),
                Item("rack", 7.1, 5.5, 90.0),
                Item("rack", 7.1, 4.7, 90.0),
                Item("chair", 4.4, 4.1, 0.0),
                Item("chair", 2.4, 5.2, 180.0),
            ),
            (
                Decor("back", 3.5, 1.5, 2.4, 1.1, WINDOW),
                Decor("east", 3.0, 1.4, 1.6, 1.0, (0.95, 0.95, 0.95)),
            ),
            6,
        ),
        *_offices("S", (("Office 5", 19.5, 4),)),
        Room(
            "Archive 2",
            "archive",
            "S",
            23.5,
            3.5,
            5.0,
            2.8,
            (1.7, 2.4),
            (
                Item("stack", 0.6, 3.0, 90.0),
                Item("stack", 1.3, 3.0, 90.0),
                Item("stack", 2.2, 4.6, 0.0),
                Item("cabinet", 3.2, 1.0, 90.0),
            ),
            (Decor("east", 2.5, 1.6, 0.5, 0.7, (0.4, 0.6, 0.9)),),
            6,
        ),
    )
    hall = (
        ("Hallway 1", 2.2, (Item("plant", 0.4, 0.75), Item("bench", 1.6, -0.8, 0.0)), 6),
        ("Hallway 2", 11.0, (Item("bin", 10.0, 0.85),), 6),
        ("Hallway 3", 18.0, (Item("bench", 18.8, -0.8, 0.0),), 3),
        ("Hallway 4", 23.0, (Item("plant", 22.5, -0.8),), 6),
        ("Hallway 5", 30.0, (Item("bin", 31.0, -0.85),), 3),
        ("Hallway 6", 36.5, (Item("plant", 39.5, 0.75), Item("bench", 37.5, 0.8, 0.0)), 5),
    )
    corridor_decor = {
        "Hallway 1": (Decor("west", 0.0, 1.3, 1.6, 1.6, WINDOW),),  # west window
        "Hallway 2": (Decor("north", 13.0, 1.5, 1.4, 0.9, (0.8, 0.6, 0.3)),),  # notice board
        "Hallway 3": (Decor("south", 17.0, 1.0, 0.3, 0.5, (0.85, 0.1, 0.1)),),  # extinguisher
        "Hallway 4": (Decor("north", 26.5, 1.5, 1.0, 0.8, (0.2, 0.5, 0.7)),),
        "Hallway 5": (Decor("south", 33.0, 1.5, 1.4, 0.9, (0.8, 0.6, 0.3)),),
        "Hallway 6": (Decor("east", 0.0, 1.1, 1.2, 2.1, (0.3, 0.6, 0.3)),),  # fire door
    }
    halls = tuple(
        Room(
            name, "hallway", "C", 0.0, FLOOR_LENGTH_M, 2 * CORRIDOR_HALF_WIDTH_M, None,
            (x, 0.0), items, corridor_decor[name], n,
        )
        for name, x, items, n in hall
    )  # fmt: skip
    return north + south + halls


ROOMS: tuple[Room, ...] = _rooms()


SIMILAR_ROOMS: tuple[str, ...] = (
    "Office 1",
    "Office 3",
    "Office 4",
    "Archive 1",
    "Archive 2",
    "Hallway 2",
    "Hallway 4",
    "Lab 1",
)
"""Eight rooms, most with a look-alike among them: a small floor for quick runs and tests."""


def room_names() -> list[str]:
    """The 18 room names, sorted (the order of ``classes_``)."""
    return sorted(r.name for r in ROOMS)


HALLWAY_REACH_M = 1.0
"""How far along the corridor from a hallway's capture point the base is still at it (its
training visits lie within 0.6 m)."""


def place_of(x_m: float, y_m: float, rooms: tuple[Room, ...] = ROOMS) -> str:
    """The place of Table 8.1 at ``(x_m, y_m)``: the side room it lies in, the hallway point
    within :data:`HALLWAY_REACH_M` along the corridor, or ``""`` (between places).

    >>> place_of(2.2, 0.3), place_of(6.0, 0.0)
    ('Hallway 1', '')
    """
    if abs(y_m) <= CORRIDOR_HALF_WIDTH_M:
        halls = [r for r in rooms if r.side == "C"]
        best = min(halls, key=lambda r: abs(r.capture_xy_m[0] - x_m), default=None)
        if best is not None and abs(best.capture_xy_m[0] - x_m) <= HALLWAY_REACH_M:
            return best.name
        return ""
    for r in rooms:
        if r.side == "C" or not r.x0_m <= x_m <= r.x0_m + r.width_m:
            continue
        v = y_m - CORRIDOR_HALF_WIDTH_M if r.side == "N" else -CORRIDOR_HALF_WIDTH_M - y_m
        if 0.0 <= v <= r.depth_m:
            return r.name
    return ""
