"""The mobile base's contract: its keys and messages (the office scene, thesis Ch. 8).

``telesdm server --scene office`` publishes :class:`BaseState`, :class:`LaserScan` and
:class:`EdgeSlices`; ``telesdm localise`` publishes :class:`RoomBelief`. All travel under
``telesdm/<robot>/base/`` (:class:`MobileKeys`) with the codec of :mod:`~telesdm.protocol.codec`.
See "The mobile base" in ``docs/protocol.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from telesdm.protocol.codec import Message, f32, register
from telesdm.protocol.keys import Keys

__all__ = [
    "MOBILE_MESSAGE_TYPES",
    "N_BEAMS",
    "N_SLICES",
    "BaseState",
    "EdgeSlices",
    "LaserScan",
    "MobileKeys",
    "RoomBelief",
    "beam_angles_deg",
]

N_BEAMS = 722
"""Beams of the 360 deg laser: two 180 deg scanners of 361 beams at 0.5 deg (Sect. 8.2.1)."""

N_SLICES = 36
"""Omni edge slices of tau = 10 deg (Eq. 8.2)."""


def beam_angles_deg() -> np.ndarray:
    """The robot-frame angle of each beam of a :class:`LaserScan`, degrees, shape (722,).

    Beams 0..360 are the front scanner's, -90 to +90 deg; beams 361..721 the back scanner's,
    +90 to +270 deg (counter-clockwise from the robot's heading).

    >>> a = beam_angles_deg()
    >>> [float(a[k]) for k in (0, 360, 361, 721)]
    [-90.0, 90.0, 90.0, 270.0]
    """
    half = np.arange(N_BEAMS // 2) * 0.5
    return np.concatenate([half - 90.0, half + 90.0])


class MobileKeys:
    """Key expressions of a mobile base, all under ``telesdm/<robot>/base/``.

    ==================  =======  =========================================================
    key                 kind     payload
    ==================  =======  =========================================================
    ``base/state``      pub/sub  :class:`BaseState`, base server -> all, every capture
    ``base/scan``       pub/sub  :class:`LaserScan`, base server -> all
    ``base/edges``      pub/sub  :class:`EdgeSlices`, base server -> all (the scan's ``seq``)
    ``base/belief``     pub/sub  :class:`RoomBelief`, localiser -> all, one per scan
    ==================  =======  =========================================================

    Presence uses the robot's ``alive/<role>/<id>`` tokens (roles ``base`` and ``localise``).

    >>> MobileKeys("office").scan
    'telesdm/office/base/scan'
    """

    def __init__(self, robot: str) -> None:
        self._robot_keys = Keys(robot)
        self.robot = robot
        self.base = f"{self._robot_keys.base}/base"
        self.state = f"{self.base}/state"
        self.scan = f"{self.base}/scan"
        self.edges = f"{self.base}/edges"
        self.belief = f"{self.base}/belief"
        self.alive_all = self._robot_keys.alive_all

    def alive(self, role: str, ident: str) -> str:
        """Liveliness token key of one process, e.g. ``telesdm/office/alive/base/b-1a2b``."""
        return self._robot_keys.alive(role, ident)


@dataclass(kw_only=True)
class BaseState(Message):
    """Where the base is, published with every capture (same ``seq`` as its scan).

    Attributes:
        x_m, y_m: Position on the floor, metres (world frame of the office).
        heading_deg: True heading, degrees counter-clockwise from +x.
        room: The place the base is at, as the simulator knows it (the truth a localiser is
            scored against), or ``""`` between places.
        day: The simulated day (furniture, doors, light; Sect. 8.3.2).
    """

    TYPE: ClassVar[str] = "base"
    x_m: float
    y_m: float
    heading_deg: float
    room: str = ""
    day: int = 0


@dataclass(kw_only=True)
class LaserScan(Message):
    """One 360 deg laser scan in the robot frame (beam order of :func:`beam_angles_deg`).

    Attributes:
        ranges: Ranges, metres, float32 of shape (722,); ``max_range_m`` where nothing is hit.
        heading_deg: The heading the robot believes it has (its compass) at the capture: the
            offset that aligns the scan with the compass direction 0 (Eq. 8.1).
        max_range_m: The range reported when a beam hits nothing.
        mount_m: Where the scanners sit on the robot's axis: the front one at ``+mount_m``
            (beams 0..360), the back one at ``-mount_m``; each beam starts at its scanner.
    """

    TYPE: ClassVar[str] = "scan"
    ranges: np.ndarray = field(metadata=f32(N_BEAMS))
    heading_deg: float
    max_range_m: float = 30.0
    mount_m: float = 0.32


@dataclass(kw_only=True)
class EdgeSlices(Message):
    """The omni camera's edge pixels counted in slices (Eq. 8.2, 8.3), with the scan's ``seq``.

    Attributes:
        counts: Edge pixels per slice, float32 of shape (36,); slice 0 starts at the compass
            direction 0 (aligned on the robot with the panorama's 1 deg pixels).
        heading_deg: The compass heading used for the alignment.
        tau_deg: Slice width.
    """

    TYPE: ClassVar[str] = "edges"
    counts: np.ndarray = field(metadata=f32(N_SLICES))
    heading_deg: float
    tau_deg: float = 10.0


@dataclass(kw_only=True)
class RoomBelief(Message):
    """Which room the base is in, by the multi-SDM of Sect. 8.2, for one scan.

    Attributes:
        scan_seq: The ``seq`` of the scan (and edge slices) it was computed from.
        rooms: The rooms the localiser knows (one SDM each), in its ``classes_`` order.
        belief: Eq. 8.5's belief per room, float32 of shape (len(rooms),), summing to 1.
        theta: Each SDM's error (distance of the trigger to its recall), same shape.
        best: The room of the smallest error.
        confidence: ``1 - theta_best / theta_second`` in [0, 1]: 0 when two rooms tie.
        cue: The partial cue read (``crossmodal``, ``laser`` or ``vision``; Sect. 8.2.3).
    """

    TYPE: ClassVar[str] = "room_belief"
    scan_seq: int
    rooms: list[str]
    belief: np.ndarray = field(metadata=f32(None))
    theta: np.ndarray = field(metadata=f32(None))
    best: str
    confidence: float
    cue: str = "crossmodal"


MOBILE_MESSAGE_TYPES: dict[str, type[Message]] = register(
    BaseState, LaserScan, EdgeSlices, RoomBelief
)
"""``{TYPE: class}`` of the mobile base's messages (also in ``telesdm.protocol.MESSAGE_TYPES``)."""
