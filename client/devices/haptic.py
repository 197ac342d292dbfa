"""A physical haptic stylus (PHANToM Desktop / Touch class) and its simulated stand-in.

:class:`HapticDevice` adapts a *backend* (stylus pose and buttons in, a force out) to a
:class:`StylusDevice`. Backends: ``openhaptics`` (:class:`OpenHapticsBackend`: 3D Systems' HD
API through ``pyOpenHaptics``, the vendor driver and a device; tests marked ``hardware`` use it
when ``TELESDM_HAPTIC`` is set) and ``fake`` (:class:`FakeHapticBackend`: a tip on a
spring-damper to a moving hand, pushed off the hand's path by the feedback force).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Protocol

import numpy as np

from telesdm.client.devices.base import (
    BUTTON_CLUTCH,
    BUTTON_ENABLE,
    DeviceConfig,
    DeviceError,
    StylusDevice,
    StylusSample,
    matrix_to_quat,
)

__all__ = [
    "FakeHapticBackend",
    "FakeHapticDevice",
    "HapticBackend",
    "HapticConfig",
    "HapticDevice",
    "OpenHapticsBackend",
]


class HapticBackend(Protocol):
    """What :class:`HapticDevice` needs from a haptic device driver."""

    def open(self) -> None:
        """Start the device (and its servo loop)."""

    def read(self) -> tuple[float, np.ndarray, np.ndarray, int] | None:
        """``(t_s, pos (3,) m, rot (3, 3), buttons)`` of the newest servo tick, or ``None``."""

    def set_force(self, force: np.ndarray) -> None:
        """Render ``force`` (3,), newtons, device frame, from the next servo tick on."""

    def close(self) -> None:
        """Stop the servo loop and release the device."""


@dataclass(frozen=True, kw_only=True)
class HapticConfig(DeviceConfig):
    """Settings of the haptic stylus."""

    name: ClassVar[str] = "haptic"
    backend: Literal["openhaptics", "fake"] = field(
        default="openhaptics", metadata={"help": "device driver"}
    )
    device_name: str = field(default="Default Device", metadata={"help": "OpenHaptics device name"})
    fake_dt_s: float = field(default=0.01, metadata={"help": "fake backend: time per read"})
    fake_amplitude_m: float = field(
        default=0.03, metadata={"help": "fake backend: amplitude of the hand's circle"}
    )


class HapticDevice(StylusDevice):
    """Adapter from a :class:`HapticBackend` to the :class:`StylusDevice` interface.

    Args:
        config: Device settings; ``config.backend`` picks the backend.
        backend: A backend instance to use instead (tests, other drivers).
    """

    name: ClassVar[str] = "haptic"
    config_class: ClassVar[type[DeviceConfig]] = HapticConfig
    takeover_gesture: ClassVar[Literal["motion", "press"]] = "press"

    def __init__(self, config: DeviceConfig | None = None, backend: HapticBackend | None = None):
        super().__init__(config)
        self.cfg: HapticConfig = self.config  # type: ignore[assignment]
        self.backend = backend

    def _connect(self) -> None:
        if self.backend is None:
            if self.cfg.backend == "fake":
                self.backend = FakeHapticBackend(
                    dt_s=self.cfg.fake_dt_s, amplitude_m=self.cfg.fake_amplitude_m
                )
            else:
                self.backend = OpenHapticsBackend(self.cfg.device_name)
        self.backend.open()

    def _read(self) -> StylusSample | None:
        assert self.backend is not None
        raw = self.backend.read()
        if raw is None:
            return None
        t, pos, rot, buttons = raw
        rot = np.asarray(rot, float)
        # A non-finite transform becomes a NaN quaternion: the loop ignores the sample.
        quat = matrix_to_quat(rot) if np.isfinite(rot).all() else np.full(4, np.nan)
        return StylusSample(t=t, pos=np.asarray(pos, float), quat=quat, buttons=int(buttons))

    def _send_feedback(self, force: np.ndarray) -> None:
        assert self.backend is not None
        self.backend.set_force(force)

    def _disconnect(self) -> None:
        if self.backend is not None:
            self.backend.close()


@dataclass(frozen=True, kw_only=True)
class FakeHapticConfig(HapticConfig):
    """The haptic stylus with the simulated backend."""

    name: ClassVar[str] = "fake-haptic"
    backend: Literal["openhaptics", "fake"] = "fake"


class FakeHapticDevice(HapticDevice):
    """:class:`HapticDevice` on :class:`FakeHapticBackend` (registered as ``fake-haptic``).

    Example:
        >>> with FakeHapticDevice() as dev:
        ...     s = dev.read(); dev.send_feedback([0.0, 0.0, 1.0])
        >>> s.pos.shape
        (3,)
    """

    name: ClassVar[str] = "fake-haptic"
    config_class: ClassVar[type[DeviceConfig]] = FakeHapticConfig


class FakeHapticBackend:
    """A simulated hand-held stylus: a tip of mass ``mass_kg`` tied to the hand by a spring.

    The hand moves on a slow horizontal circle of radius ``amplitude_m``; the rendered force
    pushes the tip away from the hand, so a test can see feedback act (``x'' = (k (hand - x) -
    c x' + F) / m``, integrated with semi-implicit Euler, ``dt_s`` per read). Buttons: enabled.

    Args:
        dt_s: Simulated time per :meth:`read`, seconds.
        amplitude_m: Radius of the hand's circle, metres.
        period_s: Period of the hand's circle, seconds.
        stiffness_n_per_m, damping_n_s_per_m, mass_kg: The hand-stylus coupling.
    """

    def __init__(
        self,
        dt_s: float = 0.01,
        amplitude_m: float = 0.03,
        period_s: float = 4.0,
        stiffness_n_per_m: float = 300.0,
        damping_n_s_per_m: float = 8.0,
        mass_kg: float = 0.1,
    ) -> None:
        self.dt_s = dt_s
        self.amplitude_m = amplitude_m
        self.period_s = period_s
        self.k = stiffness_n_per_m
        self.c = damping_n_s_per_m
        self.m = mass_kg
        self.t = 0.0
        self.x = np.zeros(3)
        self.v = np.zeros(3)
        self.force = np.zeros(3)
        self.buttons = BUTTON_ENABLE
        self.is_open = False

    def hand(self, t: float) -> np.ndarray:
        """Where the hand holds the stylus at time ``t``, (3,), metres."""
        w = 2 * np.pi * t / self.period_s
        return self.amplitude_m * np.array([np.sin(w), 0.0, 1.0 - np.cos(w)])

    def open(self) -> None:
        self.is_open = True
        self.t, self.x, self.v = 0.0, self.hand(0.0), np.zeros(3)

    def read(self) -> tuple[float, np.ndarray, np.ndarray, int] | None:
        if not self.is_open:
            return None
        # Substeps keep the stiff spring stable whatever dt the caller picks.
        n_sub = max(1, int(np.ceil(self.dt_s / 0.001)))
        h = self.dt_s / n_sub
        for _ in range(n_sub):
            self.t += h
            acc = (self.k * (self.hand(self.t) - self.x) - self.c * self.v + self.force) / self.m
            self.v = self.v + h * acc
            self.x = self.x + h * self.v
        return self.t, self.x.copy(), np.eye(3), self.buttons

    def set_force(self, force: np.ndarray) -> None:
        self.force = np.asarray(force, dtype=float).copy()

    def close(self) -> None:
        self.is_open = False
        self.force = np.zeros(3)


class OpenHapticsBackend:
    """OpenHaptics HD API through ``pyOpenHaptics`` (not a dependency; install it yourself).

    The HD scheduler calls :meth:`_servo` at 1 kHz: it copies the device transform (column-major
    4 x 4, millimetres) and buttons under a lock and sets the latest force.

    pyOpenHaptics hands the ctypes trampoline of the servo callback to
    ``hdScheduleAsynchronous`` without keeping a reference, so this backend keeps it
    (:attr:`_servo_cb`) until the scheduler is stopped; a freed trampoline would be called by
    the scheduler thread (a crash). pyOpenHaptics also reports a failed initialisation only by
    printing: :meth:`open` checks the device handle and waits for the first servo tick.

    Args:
        device_name: The OpenHaptics device name (``"Default Device"``: the configured one).
        first_tick_timeout_s: How long :meth:`open` waits for the first servo tick, seconds.
        stale_s: :meth:`read` returns ``None`` when the servo loop has not run for this long
            (the scheduler stopped or a callback failed), seconds.
    """

    def __init__(
        self,
        device_name: str = "Default Device",
        first_tick_timeout_s: float = 1.0,
        stale_s: float = 0.05,
    ) -> None:
        self.device_name = device_name
        self.first_tick_timeout_s = first_tick_timeout_s
        self.stale_s = stale_s
        self._lock = threading.Lock()
        self._ticked = threading.Condition(self._lock)
        self._latest: tuple[float, np.ndarray, np.ndarray, int] | None = None
        self._latest_mono = 0.0
        self._force = np.zeros(3)
        self._device: Any = None
        self._servo_cb: Any = None
        self._hd: Any = None
        self._t = 0.0

    def open(self) -> None:
        try:
            import pyOpenHaptics.hd as hd  # optional: the vendor wrapper, not a dependency
            from pyOpenHaptics.hd_callback import hd_callback  # optional
            from pyOpenHaptics.hd_device import HapticDevice as HDDevice  # optional
        except ImportError as exc:
            raise DeviceError(
                "haptic", "pyOpenHaptics is not installed (pip install pyOpenHaptics)"
            ) from exc
        self._hd = hd
        with self._lock:
            self._latest, self._force, self._t = None, np.zeros(3), 0.0

        def servo() -> None:
            self._servo()

        # Kept on self: the scheduler calls it from C until close() stops the scheduler.
        self._servo_cb = hd_callback(servo)
        try:
            device = HDDevice(device_name=self.device_name, callback=self._servo_cb)
        except Exception as exc:  # the driver raises its own errors
            self._servo_cb = None
            raise DeviceError("haptic", f"cannot open {self.device_name!r}: {exc}") from exc
        handle = getattr(device, "id", None)
        if handle is None or handle == getattr(hd, "HD_BAD_HANDLE", 0xFFFFFFFF):
            self._servo_cb = None
            raise DeviceError(
                "haptic", f"cannot open {self.device_name!r}: no device handle (driver, cable?)"
            )
        self._device = device
        with self._ticked:
            ok = self._ticked.wait_for(
                lambda: self._latest is not None, timeout=self.first_tick_timeout_s
            )
        if not ok:
            self.close()
            raise DeviceError(
                "haptic",
                f"{self.device_name!r}: no servo tick within {self.first_tick_timeout_s:g} s",
            )

    def _servo(self) -> None:
        hd = self._hd
        transform = np.asarray(hd.get_transform(), dtype=float).reshape(4, 4).T
        raw_buttons = int(hd.get_buttons())
        buttons = (BUTTON_ENABLE if raw_buttons & 1 else 0) | (
            BUTTON_CLUTCH if raw_buttons & 2 else 0
        )
        now = time.monotonic()
        with self._ticked:
            self._t += 0.001
            self._latest = (self._t, transform[:3, 3] / 1000.0, transform[:3, :3], buttons)
            self._latest_mono = now
            force = self._force
            self._ticked.notify_all()
        hd.set_force(force.tolist())

    def read(self) -> tuple[float, np.ndarray, np.ndarray, int] | None:
        with self._lock:
            if self._latest is None or time.monotonic() - self._latest_mono > self.stale_s:
                return None  # the servo loop is not running: no pose to trust
            return self._latest

    def set_force(self, force: np.ndarray) -> None:
        with self._lock:
            self._force = np.asarray(force, dtype=float).copy()

    def close(self) -> None:
        """Render zero force for a few servo ticks, stop the scheduler, release the device."""
        if self._device is None:
            return
        self.set_force(np.zeros(3))
        time.sleep(0.005)  # ~5 servo ticks render the zero force before the loop stops
        try:
            self._device.close()
        finally:
            self._device = None
            self._servo_cb = None  # the scheduler no longer calls it
