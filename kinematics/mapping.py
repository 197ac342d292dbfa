"""Stylus-to-robot mapping (thesis' PHANToM setup): the scaled stylus motion moves the tool.

Releasing the clutch holds the tool; engaging it again re-anchors, so the command never jumps:

>>> m, x = StylusMapping(), np.array([0.05, 0.0, 0.0])
>>> p0, _ = m.map(np.zeros(3), np.eye(3), clutch_engaged=True)
>>> _ = m.map(x, np.eye(3), clutch_engaged=False)  # the stylus moves, the tool holds
>>> bool(np.allclose(p0, m.map(x, np.eye(3), clutch_engaged=True)[0]))
True
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from telesdm.errors import ConfigError
from telesdm.kinematics.model import check_vector
from telesdm.kinematics.rotations import as_rotation_matrix

__all__ = ["PHANTOM_TO_ROBOT", "MappingConfig", "StylusMapping", "StylusWorkspace"]

PHANTOM_TO_ROBOT = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Device-to-robot rotation M for a PHANToM frame (x right, y up, z towards the operator) and an
operator who faces the way the robot faces (robot x forward, y left, z up)."""

_TOOL_DOWN = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


def _rot_checked(name: str, rot: np.ndarray) -> np.ndarray:
    r = as_rotation_matrix(name, rot)
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-5):
        raise ConfigError(name, r.tolist(), "not a rotation matrix")
    return r


@dataclass(frozen=True, kw_only=True)
class StylusWorkspace:
    """The box the stylus tip moves in, in the device frame (PHANToM Desktop-like).

    Attributes:
        size_m: Edge lengths (x, y, z), m.
        center_m: Box centre, m.
    """

    size_m: tuple[float, float, float] = field(
        default=(0.16, 0.12, 0.12), metadata={"help": "box edge lengths x, y, z, m"}
    )
    center_m: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0), metadata={"help": "box centre in the device frame, m"}
    )

    def __post_init__(self) -> None:
        if len(self.size_m) != 3 or min(self.size_m) <= 0.0:
            raise ConfigError("StylusWorkspace.size_m", self.size_m, "three lengths > 0")
        if len(self.center_m) != 3:
            raise ConfigError("StylusWorkspace.center_m", self.center_m, "three coordinates")

    @property
    def lower(self) -> np.ndarray:
        """Lower corner, array of shape (3,), m."""
        return np.asarray(self.center_m) - 0.5 * np.asarray(self.size_m)

    @property
    def upper(self) -> np.ndarray:
        """Upper corner, array of shape (3,), m."""
        return np.asarray(self.center_m) + 0.5 * np.asarray(self.size_m)

    def contains(self, pos: np.ndarray) -> bool:
        """True if ``pos`` (3,) lies inside the box."""
        p = np.asarray(pos, dtype=np.float64)
        return bool(np.all(p >= self.lower) and np.all(p <= self.upper))

    def clamp(self, pos: np.ndarray) -> np.ndarray:
        """``pos`` (3,) clamped into the box."""
        return np.clip(np.asarray(pos, dtype=np.float64), self.lower, self.upper)


@dataclass(frozen=True, kw_only=True)
class MappingConfig:
    """Parameters of :class:`StylusMapping`.

    Attributes:
        scale: Robot displacement per stylus displacement (m/m).
        tool_offset_m: Tool position commanded while the stylus is at the workspace centre,
            before any clutching or :meth:`StylusMapping.reset` (default: the PA10 home tip).
        tool_rot: Tool rotation at the same moment, row-major 3x3 (default: pointing down).
        device_to_robot: Rotation M from the device frame to the robot base frame, row-major
            3x3 (default :data:`PHANTOM_TO_ROBOT`; identity if the device already reports
            robot-aligned axes).
        map_orientation: Apply the stylus' rotation to the tool; False keeps the anchored tool
            orientation (position-only teleoperation).
        clamp_to_workspace: Clamp stylus positions into :attr:`workspace` first.
        workspace: The stylus workspace.
    """

    scale: float = field(default=3.0, metadata={"help": "robot m per stylus m"})
    tool_offset_m: tuple[float, float, float] = field(
        default=(0.6407, 0.0, 0.2967), metadata={"help": "tool position at the stylus centre, m"}
    )
    tool_rot: tuple[tuple[float, float, float], ...] = field(
        default=tuple(tuple(row) for row in _TOOL_DOWN), metadata={"help": "initial tool rotation"}
    )
    device_to_robot: tuple[tuple[float, float, float], ...] = field(
        default=tuple(tuple(row) for row in PHANTOM_TO_ROBOT),
        metadata={"help": "rotation from the device frame to the robot base frame"},
    )
    map_orientation: bool = field(default=True, metadata={"help": "map the stylus rotation"})
    clamp_to_workspace: bool = field(default=True, metadata={"help": "clamp stylus into the box"})
    workspace: StylusWorkspace = field(default_factory=StylusWorkspace)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.scale) and self.scale > 0.0):
            raise ConfigError("MappingConfig.scale", self.scale, "must be finite and > 0")
        if np.asarray(self.tool_offset_m).shape != (3,):
            raise ConfigError("MappingConfig.tool_offset_m", self.tool_offset_m, "3 coordinates")
        _rot_checked("MappingConfig.tool_rot", np.asarray(self.tool_rot))
        m = _rot_checked("MappingConfig.device_to_robot", np.asarray(self.device_to_robot))
        if np.linalg.det(m) < 0.0:
            raise ConfigError("MappingConfig.device_to_robot", self.device_to_robot, "det < 0")


class StylusMapping:
    """Maps stylus poses (device frame) to tool poses (robot base frame), with a clutch.

    From the anchor (``p_stylus0, R_stylus0``) <-> (``p_tool0, R_tool0``), with M the rotation
    from the device frame to the robot base frame::

        p_tool = p_tool0 + scale * M (p_stylus - p_stylus0)
        R_tool = (M R_stylus R_stylus0^T M^T) R_tool0

    Args:
        config: Parameters; default :class:`MappingConfig()`.
    """

    def __init__(self, config: MappingConfig | None = None) -> None:
        self.config = config or MappingConfig()
        self._m = np.asarray(self.config.device_to_robot, dtype=np.float64)  # (3, 3)
        self.tool_pos = np.asarray(self.config.tool_offset_m, dtype=np.float64).copy()
        self.tool_rot = np.asarray(self.config.tool_rot, dtype=np.float64).copy()
        self._engaged = True
        self.reset(
            self.tool_pos, self.tool_rot, np.asarray(self.config.workspace.center_m), np.eye(3)
        )

    @property
    def engaged(self) -> bool:
        """Whether the clutch was engaged at the last :meth:`map` call."""
        return self._engaged

    def reset(
        self,
        tool_pos: np.ndarray,
        tool_rot: np.ndarray,
        stylus_pos: np.ndarray,
        stylus_rot: np.ndarray,
    ) -> None:
        """Anchor the current stylus pose to a tool pose (the next :meth:`map` returns it).

        Args:
            tool_pos: Tool position, array of shape (3,), m.
            tool_rot: Tool rotation (3, 3) or (w, x, y, z) quaternion (4,).
            stylus_pos: Stylus position in the device frame, array of shape (3,), m.
            stylus_rot: Stylus rotation (3, 3) or quaternion (4,).
        """
        self._tool0_pos = check_vector("tool_pos", tool_pos, 3).copy()
        self._tool0_rot = as_rotation_matrix("tool_rot", tool_rot).copy()
        self._stylus0_pos = self._stylus_pos(stylus_pos)
        self._stylus0_rot = as_rotation_matrix("stylus_rot", stylus_rot).copy()
        self.tool_pos = self._tool0_pos.copy()
        self.tool_rot = self._tool0_rot.copy()

    def map(
        self, stylus_pos: np.ndarray, stylus_rot: np.ndarray, clutch_engaged: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """Commanded tool pose for a stylus pose.

        Args:
            stylus_pos: Stylus tip position in the device frame, array of shape (3,), m.
            stylus_rot: Stylus rotation (3, 3) or (w, x, y, z) quaternion (4,).
            clutch_engaged: False: the arm holds its pose while the stylus moves; the next
                engaged call re-anchors there (no jump).

        Returns:
            Tool position (3,), m, and rotation (3, 3) in the robot base frame (copies).

        Raises:
            InvalidInputError: wrong shape or NaN/inf.
        """
        pos = self._stylus_pos(stylus_pos)
        rot = as_rotation_matrix("stylus_rot", stylus_rot)
        if not clutch_engaged:
            self._engaged = False
            return self.tool_pos.copy(), self.tool_rot.copy()
        if not self._engaged:
            self.reset(self.tool_pos, self.tool_rot, pos, rot)
            self._engaged = True
        m = self._m
        self.tool_pos = self._tool0_pos + self.config.scale * (m @ (pos - self._stylus0_pos))
        if self.config.map_orientation:
            delta = m @ (rot @ self._stylus0_rot.T) @ m.T  # (3, 3) stylus rotation, robot axes
            self.tool_rot = _orthonormalise(delta @ self._tool0_rot)
        return self.tool_pos.copy(), self.tool_rot.copy()

    def to_device(self, vector: np.ndarray) -> np.ndarray:
        """A robot-frame vector (3,) (e.g. a feedback force) expressed in the device frame."""
        return self._m.T @ check_vector("vector", vector, 3)

    def _stylus_pos(self, stylus_pos: np.ndarray) -> np.ndarray:
        pos = check_vector("stylus_pos", stylus_pos, 3)
        return self.config.workspace.clamp(pos) if self.config.clamp_to_workspace else pos


def _orthonormalise(rot: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (removes drift from non-unit input quaternions / round-off)."""
    u, _, vt = np.linalg.svd(rot)
    return u @ vt  # type: ignore[no-any-return]
