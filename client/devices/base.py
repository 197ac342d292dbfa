"""The stylus device interface every input device implements (shaped like LeRobot's teleoperators).

A device yields :class:`StylusSample` s -- the stylus tip's pose in the *device frame* and its
buttons -- and renders a force: ``connect``, ``read``, ``send_feedback``, ``disconnect``, a
context manager, one config dataclass per device. The arm follows the stylus only while the
*enable* (deadman) button is held and the *clutch* is not (:data:`BUTTON_ENABLE`,
:data:`BUTTON_CLUTCH`): how a PHANToM operator re-indexes inside its small workspace.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from types import TracebackType
from typing import ClassVar, Literal, Self

import numpy as np

from telesdm.errors import TelesdmError

# One implementation for the whole project: validated (a zero or NaN quaternion raises
# InvalidInputError), re-exported here for the devices.
from telesdm.kinematics.rotations import matrix_to_quat, quat_to_matrix

__all__ = [
    "BUTTON_CLUTCH",
    "BUTTON_ENABLE",
    "DeviceConfig",
    "DeviceError",
    "DeviceNotConnectedError",
    "StylusDevice",
    "StylusSample",
    "matrix_to_quat",
    "quat_to_matrix",
]

BUTTON_ENABLE = 1
"""Bit 0: the enable (deadman) button. Commands flow only while it is held."""

BUTTON_CLUTCH = 2
"""Bit 1: the clutch (indexing) button. While held, the stylus moves without moving the arm."""


class DeviceError(TelesdmError):
    """A device failed or was used wrongly.

    Attributes:
        device: The device's registered name.
    """

    def __init__(self, device: str, reason: str) -> None:
        super().__init__(f"{device}: {reason}")
        self.device = device
        self.reason = reason


class DeviceNotConnectedError(DeviceError, ConnectionError):
    """``read`` or ``send_feedback`` on a device that is not connected (as LeRobot's)."""

    def __init__(self, device: str) -> None:
        super().__init__(device, "not connected; call connect() or use it as a context manager")


@dataclass(frozen=True, slots=True)
class StylusSample:
    """One reading of the stylus.

    Attributes:
        t: Device time stamp, seconds (monotonic for one device; not wall-clock).
        pos: Stylus tip position in the device frame, array of shape (3,), metres.
        quat: Stylus orientation in the device frame, quaternion (w, x, y, z), shape (4,).
        buttons: Button bit mask (:data:`BUTTON_ENABLE`, :data:`BUTTON_CLUTCH`).
    """

    t: float
    pos: np.ndarray
    quat: np.ndarray
    buttons: int = BUTTON_ENABLE

    @property
    def enabled(self) -> bool:
        """The deadman button is held."""
        return bool(self.buttons & BUTTON_ENABLE)

    @property
    def clutched(self) -> bool:
        """The clutch button is held (stylus decoupled from the arm)."""
        return bool(self.buttons & BUTTON_CLUTCH)

    @property
    def engaged(self) -> bool:
        """The arm follows the stylus: enabled and not clutched."""
        return self.enabled and not self.clutched

    def invalid_reason(self) -> str:
        """Why this sample cannot be used (``""`` when it can): NaN/inf, shapes, zero quaternion."""
        pos = np.asarray(self.pos)
        quat = np.asarray(self.quat)
        if pos.shape != (3,):
            return f"pos has shape {pos.shape}, expected (3,)"
        if quat.shape != (4,):
            return f"quat has shape {quat.shape}, expected (4,)"
        if not math.isfinite(self.t):
            return f"t={self.t} is not finite"
        if not np.isfinite(pos).all():
            return f"pos={pos.tolist()} is not finite"
        if not np.isfinite(quat).all():
            return f"quat={quat.tolist()} is not finite"
        if float(np.linalg.norm(quat)) < 1e-6:
            return "quat has zero norm"
        return ""

    @property
    def rot(self) -> np.ndarray:
        """Orientation as a rotation matrix, array of shape (3, 3)."""
        return quat_to_matrix(self.quat)


@dataclass(frozen=True, kw_only=True)
class DeviceConfig:
    """Settings common to every device. Each device subclasses this with its own fields."""

    name: ClassVar[str] = ""
    max_force_n: float = field(
        default=7.9, metadata={"help": "largest force the device renders (PHANToM Desktop: 7.9 N)"}
    )


class StylusDevice(abc.ABC):
    """Abstract input device: a stylus pose source and a force sink.

    Subclasses set :attr:`name` and :attr:`config_class` and implement the four ``_``-methods;
    this base class does the connection bookkeeping, so ``read`` before ``connect`` raises
    :class:`DeviceNotConnectedError` in every device alike.
    """

    name: ClassVar[str] = ""
    config_class: ClassVar[type[DeviceConfig]] = DeviceConfig
    takeover_gesture: ClassVar[Literal["motion", "press"]] = "motion"
    """How the operator takes control back from the assistance (see
    :mod:`telesdm.client.takeover`): ``"motion"``, moving the stylus by more than
    ``TeleopConfig.takeover_m`` with enable held (a pointer, a file, a script), or
    ``"press"``, a fresh press of the enable button (a hand-held stylus, which always
    drifts)."""

    def __init__(self, config: DeviceConfig | None = None) -> None:
        self.config = config if config is not None else self.config_class()
        self._connected = False
        self.last_force = np.zeros(3)

    @property
    def is_connected(self) -> bool:
        """Whether :meth:`connect` has been called (and :meth:`disconnect` not since)."""
        return self._connected

    def connect(self) -> None:
        """Open the device. Idempotent."""
        if not self._connected:
            self._connect()
            self._connected = True

    def read(self) -> StylusSample | None:
        """The newest stylus sample, or ``None`` when the device has nothing new (stopped)."""
        if not self._connected:
            raise DeviceNotConnectedError(self.name)
        return self._read()

    def send_feedback(self, force: np.ndarray) -> None:
        """Render ``force`` (device frame, array of shape (3,), newtons), clamped to the maximum."""
        if not self._connected:
            raise DeviceNotConnectedError(self.name)
        f = np.asarray(force, dtype=float).reshape(3)
        if not np.isfinite(f).all():
            f = np.zeros(3)
        norm = float(np.linalg.norm(f))
        if norm > self.config.max_force_n:
            f = f * (self.config.max_force_n / norm)
        self.last_force = f
        self._send_feedback(f)

    def observe(self, tool_pos: np.ndarray, tool_rot: np.ndarray) -> None:  # noqa: B027
        """See the arm's actual tool pose (world frame), as an operator sees the screen.

        The teleop loop calls it on every state. Physical devices have nothing to do with it
        (the person looks at the viewer); scripted operators plan their motion from it.
        """

    def disconnect(self) -> None:
        """Close the device. Idempotent; zeroes the force first."""
        if self._connected:
            try:
                self._send_feedback(np.zeros(3))
            finally:
                self._disconnect()
                self._connected = False

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.disconnect()

    @abc.abstractmethod
    def _connect(self) -> None: ...

    @abc.abstractmethod
    def _read(self) -> StylusSample | None: ...

    @abc.abstractmethod
    def _send_feedback(self, force: np.ndarray) -> None: ...

    @abc.abstractmethod
    def _disconnect(self) -> None: ...
