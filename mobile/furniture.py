"""Furniture as compound boxes: one pybullet body per piece, each part with its own colour.

A piece is a list of :class:`Part` s (a box: centre, half extents, colour) in its own frame,
z up from the floor. Tables stand on legs (a laser 0.3 m above the floor sees the legs, not
the top); shelves, counters and machines are solid. :func:`make_body` builds one static body
from the parts; moving the body later (:meth:`OfficeWorld.set_day`) moves all of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["KINDS", "MOBILITY", "Part", "make_body", "parts"]

RGB = tuple[float, float, float]
WOOD: RGB = (0.62, 0.45, 0.28)
METAL: RGB = (0.55, 0.57, 0.6)
DARK: RGB = (0.18, 0.18, 0.2)
WHITE: RGB = (0.92, 0.92, 0.9)


@dataclass(frozen=True)
class Part:
    """One box of a piece: centre (m), half extents (m), colour (RGB in [0, 1])."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]
    rgb: RGB


def _table(lx: float, ly: float, h: float, top: RGB, legs: RGB = DARK) -> list[Part]:
    """A table top of ``lx`` x ``ly`` m at height ``h`` on four 5 cm legs."""
    out = [Part((0, 0, h - 0.015), (lx / 2, ly / 2, 0.015), top)]
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = (sx * (lx / 2 - 0.05), sy * (ly / 2 - 0.05), (h - 0.03) / 2)
            out.append(Part(c, (0.025, 0.025, (h - 0.03) / 2), legs))
    return out


def _solid(lx: float, ly: float, h: float, rgb: RGB) -> list[Part]:
    return [Part((0, 0, h / 2), (lx / 2, ly / 2, h / 2), rgb)]


def _chair() -> list[Part]:
    return [
        Part((0, 0, 0.22), (0.03, 0.03, 0.2), DARK),  # column
        Part((0, 0, 0.03), (0.28, 0.05, 0.03), DARK),  # base, two crossing feet
        Part((0, 0, 0.03), (0.05, 0.28, 0.03), DARK),
        Part((0, 0, 0.46), (0.23, 0.23, 0.04), (0.2, 0.3, 0.55)),
        Part((-0.21, 0, 0.78), (0.03, 0.21, 0.25), (0.2, 0.3, 0.55)),
    ]


def _shelf(lx: float, ly: float, h: float, rgb: RGB, books: bool) -> list[Part]:
    out = [Part((0, 0, h / 2), (lx / 2, ly / 2, h / 2), rgb)]
    if books:  # coloured rows on the front face (the camera sees them, the laser does not)
        colours: list[RGB] = [(0.7, 0.2, 0.2), (0.2, 0.4, 0.7), (0.85, 0.8, 0.3)]
        for k, z in enumerate((0.5, 1.0, 1.5)):
            if z < h:
                out.append(Part((0, -ly / 2 - 0.01, z), (lx / 2.3, 0.01, 0.15), colours[k]))
    return out


def _workbench() -> list[Part]:
    return [*_table(2.0, 0.9, 0.92, WOOD, METAL), Part((0, 0, 0.25), (0.95, 0.4, 0.02), METAL)]


def _bench() -> list[Part]:
    return _table(1.6, 0.45, 0.45, WOOD)


def _plant() -> list[Part]:
    return [
        Part((0, 0, 0.25), (0.2, 0.2, 0.25), (0.5, 0.3, 0.2)),
        Part((0, 0, 0.9), (0.3, 0.3, 0.4), (0.2, 0.5, 0.2)),
    ]


KINDS: dict[str, list[Part]] = {
    "desk": [*_table(1.6, 0.8, 0.74, WOOD), Part((0, 0.37, 0.45), (0.75, 0.02, 0.25), WOOD)],
    "chair": _chair(),
    "table": _table(1.2, 0.8, 0.74, WHITE),
    "shelf": _shelf(0.9, 0.4, 1.9, WOOD, books=True),
    "cabinet": _solid(0.5, 0.6, 1.2, METAL),
    "bench": [*_table(2.4, 0.8, 0.9, WHITE), Part((0.6, 0, 0.4), (0.55, 0.38, 0.4), METAL)],
    "rack": [*_solid(0.6, 0.8, 1.9, DARK), Part((0, -0.41, 1.2), (0.25, 0.01, 0.3), (0.1, 0.6, 0.2))],
    "counter": [*_solid(3.6, 0.6, 0.9, WHITE), Part((0, 0, 0.92), (1.8, 0.3, 0.02), DARK)],
    "fridge": _solid(0.7, 0.7, 1.8, WHITE),
    "workbench": _workbench(),
    "machine": [*_solid(1.8, 0.8, 1.2, (0.35, 0.5, 0.4)), Part((0.5, 0, 1.35), (0.3, 0.3, 0.15), METAL)],
    "sofa": [*_solid(1.8, 0.8, 0.45, (0.35, 0.25, 0.45)), Part((0, 0.3, 0.65), (0.9, 0.1, 0.2), (0.35, 0.25, 0.45))],
    "toolcab": _solid(0.7, 0.5, 1.1, (0.75, 0.15, 0.15)),
    "stack": _shelf(3.0, 0.4, 2.2, METAL, books=True),
    "plant": _plant(),
    "bin": _solid(0.35, 0.35, 0.5, (0.3, 0.3, 0.35)),
    "person": _solid(0.45, 0.3, 1.75, (0.3, 0.3, 0.5)),
}  # fmt: skip
"""The shapes, by the kind names :mod:`telesdm.mobile.layout` uses."""

MOBILITY: dict[str, float] = {
    "chair": 0.45,
    "table": 0.15,
    "desk": 0.08,
    "bench": 0.0,
    "plant": 0.15,
    "bin": 0.3,
}
"""How far (m, standard deviation) a piece moves between days; missing kinds never move."""


def parts(kind: str) -> list[Part]:
    """The parts of ``kind``; a :class:`KeyError` names the unknown kind."""
    return KINDS[kind]


def make_body(client: Any, part_list: Sequence[Part], *, rgb: RGB | None = None) -> int:
    """One static pybullet body of ``part_list`` in ``client`` (a BulletClient).

    Args:
        client: The private pybullet client.
        part_list: The boxes.
        rgb: Colour of every part instead of theirs (people get random clothes).

    Returns:
        The body id.
    """
    n = len(part_list)
    shapes = [client.GEOM_BOX] * n
    half = [list(p.half) for p in part_list]
    centres = [list(p.center) for p in part_list]
    colours = [[*(rgb or p.rgb), 1.0] for p in part_list]
    col = client.createCollisionShapeArray(
        shapes, halfExtents=half, collisionFramePositions=centres
    )
    vis = client.createVisualShapeArray(
        shapes, halfExtents=half, visualFramePositions=centres, rgbaColors=colours
    )
    return int(client.createMultiBody(0, col, vis))
