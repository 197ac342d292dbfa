"""The browser stylus: the viewer's transform gizmo as a :class:`StylusDevice`.

Dragging the gizmo in the driving tab calls :meth:`BrowserStylus.set_pose`; the teleop loop
reads the newest pose at its own rate. The gizmo lives in the world frame: use
:func:`browser_mapping_config` (scale 1, identity axes, no clamp). *Enable* is held while a tab
drives; there is no clutch. A pose older than ``stale_s`` is not read (``read`` -> ``None``), so
the loop stops sending and the watchdog holds the arm; the lease stays, and the next drag
resumes from the gizmo's pose without a jump.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from telesdm.client.devices.base import BUTTON_ENABLE, DeviceConfig, StylusDevice, StylusSample
from telesdm.errors import ConfigError
from telesdm.kinematics import MappingConfig

__all__ = ["BrowserConfig", "BrowserStylus", "browser_mapping_config"]


@dataclass(frozen=True, kw_only=True)
class BrowserConfig(DeviceConfig):
    """Settings of the browser stylus."""

    name: ClassVar[str] = "browser"
    stale_s: float = field(
        default=1.0,
        metadata={"help": "stop sending after this long without a gizmo update (0: never), s"},
    )

    def __post_init__(self) -> None:
        if not self.stale_s >= 0:
            raise ConfigError("stale_s", self.stale_s, "must be >= 0")


def browser_mapping_config() -> Any:
    """The :class:`~telesdm.kinematics.MappingConfig` for a gizmo in the world frame."""

    eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    return MappingConfig(scale=1.0, device_to_robot=eye, clamp_to_workspace=False)


class BrowserStylus(StylusDevice):
    """A stylus whose pose is set by the viewer's gizmo (thread-safe)."""

    name: ClassVar[str] = "browser"
    config_class: ClassVar[type[DeviceConfig]] = BrowserConfig

    def __init__(self, config: DeviceConfig | None = None) -> None:
        super().__init__(config)
        self.cfg: BrowserConfig = self.config  # type: ignore[assignment]
        self._lock = threading.Lock()
        self._pos: np.ndarray | None = None
        self._quat = np.array([1.0, 0.0, 0.0, 0.0])
        self._enabled = True
        self._t_update = 0.0
        self.n_updates = 0

    def set_pose(self, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """The gizmo moved: new stylus pose, (3,) m and (4,) wxyz, world frame."""
        with self._lock:
            self._pos = np.asarray(pos, float).copy()
            self._quat = np.asarray(quat_wxyz, float).copy()
            self._t_update = time.monotonic()
            self.n_updates += 1

    def place(self, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Put the stylus at a pose without a drag (e.g. at the tool after *Home*): the pose
        the next drag starts from; :attr:`idle_s` and staleness are left as they were."""
        with self._lock:
            self._pos = np.asarray(pos, float).copy()
            self._quat = np.asarray(quat_wxyz, float).copy()

    def set_enabled(self, enabled: bool) -> None:
        """Hold (True) or release (False) the enable button."""
        with self._lock:
            self._enabled = bool(enabled)

    @property
    def idle_s(self) -> float:
        """Seconds since the gizmo last moved (since :meth:`connect` before the first move)."""
        with self._lock:
            return time.monotonic() - self._t_update

    @property
    def pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The latest pose, or None before the first."""
        with self._lock:
            return None if self._pos is None else (self._pos.copy(), self._quat.copy())

    def _connect(self) -> None:
        self._t_update = time.monotonic()

    def _read(self) -> StylusSample | None:
        with self._lock:
            if self._pos is None:
                return None
            now = time.monotonic()
            if self.cfg.stale_s > 0 and now - self._t_update > self.cfg.stale_s:
                return None
            return StylusSample(
                t=now,
                pos=self._pos.copy(),
                quat=self._quat.copy(),
                buttons=BUTTON_ENABLE if self._enabled else 0,
            )

    def _send_feedback(self, force: np.ndarray) -> None:
        # A browser cannot push back: the viewer draws the force as an arrow instead.
        self.last_force = force

    def _disconnect(self) -> None:
        with self._lock:
            self._enabled = False
