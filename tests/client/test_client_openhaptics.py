"""The OpenHaptics backend against a stand-in for ``pyOpenHaptics`` (no device, no libHD).

The stand-in behaves as the real package does where it matters: ``hd_callback`` wraps the
servo function in a ctypes ``CFUNCTYPE`` trampoline, ``HapticDevice`` hands it to a scheduler
without keeping a reference (the scheduler below holds only a weak one, where the real
``hdScheduleAsynchronous`` holds a raw C pointer), and a failed initialisation only prints and
leaves ``id`` unset.
"""

from __future__ import annotations

import ctypes
import gc
import sys
import threading
import time
import types
import weakref
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from telesdm.client.devices import BUTTON_CLUTCH, BUTTON_ENABLE, DeviceError
from telesdm.client.devices.haptic import HapticDevice, OpenHapticsBackend

HD_BAD_HANDLE = 0xFFFFFFFF
_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_void_p))


class _Driver:
    """The fake device's state: what the servo reads and the forces it rendered."""

    def __init__(self) -> None:
        self.transform = np.eye(4)
        self.transform[:3, 3] = [10.0, -20.0, 30.0]  # millimetres
        self.buttons = 1
        self.forces: list[list[float]] = []
        self.freed = False  # the scheduler found its callback freed
        self.ticking = True


def _fake_package(driver: _Driver) -> dict[str, types.ModuleType]:
    hd = types.ModuleType("pyOpenHaptics.hd")
    hd.HD_BAD_HANDLE = HD_BAD_HANDLE  # type: ignore[attr-defined]
    hd.get_transform = lambda: list(driver.transform.T.reshape(-1))  # type: ignore[attr-defined]
    hd.get_buttons = lambda: driver.buttons  # type: ignore[attr-defined]
    hd.set_force = lambda f: driver.forces.append(list(f))  # type: ignore[attr-defined]

    cb_mod = types.ModuleType("pyOpenHaptics.hd_callback")

    def hd_callback(fn: Callable[[], None]) -> Any:
        @_CALLBACK
        def _callback(user_data: Any) -> int:
            fn()
            return 1

        return _callback

    cb_mod.hd_callback = hd_callback  # type: ignore[attr-defined]

    dev_mod = types.ModuleType("pyOpenHaptics.hd_device")

    class FakeHDDevice:
        """Like pyOpenHaptics' HapticDevice: starts the scheduler, keeps no callback."""

        def __init__(self, callback: Any, device_name: str = "Default Device") -> None:
            self.id = None if device_name == "missing" else 1
            if self.id is None:
                print("Unable to initialize the device. Check the connection!")
                return
            self._stop = threading.Event()
            ref = weakref.ref(callback)
            self._thread = threading.Thread(target=self._schedule, args=(ref,), daemon=True)
            self._thread.start()

        def _schedule(self, ref: Any) -> None:
            while not self._stop.wait(0.001):
                cb = ref()
                if cb is None:
                    driver.freed = True
                    return
                if driver.ticking:
                    cb(None)
                del cb

        def close(self) -> None:
            self._stop.set()
            self._thread.join(timeout=1.0)

    dev_mod.HapticDevice = FakeHDDevice  # type: ignore[attr-defined]
    pkg = types.ModuleType("pyOpenHaptics")
    return {
        "pyOpenHaptics": pkg,
        "pyOpenHaptics.hd": hd,
        "pyOpenHaptics.hd_callback": cb_mod,
        "pyOpenHaptics.hd_device": dev_mod,
    }


@pytest.fixture
def driver(monkeypatch: pytest.MonkeyPatch) -> Iterator[_Driver]:
    drv = _Driver()
    for name, module in _fake_package(drv).items():
        monkeypatch.setitem(sys.modules, name, module)
    yield drv


def test_the_servo_callback_stays_alive_and_renders_the_force(driver: _Driver) -> None:
    dev = HapticDevice(backend=OpenHapticsBackend())
    with dev:
        gc.collect()  # the open() frame and its locals are gone
        time.sleep(0.05)
        assert not driver.freed, "the servo trampoline was freed while scheduled"
        s = dev.read()
        assert s is not None and s.enabled and not s.clutched
        assert np.allclose(s.pos, [0.010, -0.020, 0.030])  # mm -> m
        driver.buttons = 3
        dev.send_feedback(np.array([0.0, 0.0, 2.0]))
        time.sleep(0.02)
        s = dev.read()
        assert s is not None and s.buttons == BUTTON_ENABLE | BUTTON_CLUTCH
        assert driver.forces[-1] == [0.0, 0.0, 2.0]
    assert driver.forces[-1] == [0.0, 0.0, 0.0]  # zero force rendered before the stop
    assert not driver.freed


def test_a_servo_loop_that_stops_reads_as_no_sample(driver: _Driver) -> None:
    with HapticDevice(backend=OpenHapticsBackend()) as dev:
        assert dev.read() is not None
        driver.ticking = False  # the scheduler stopped calling back (an HD error)
        time.sleep(0.1)
        assert dev.read() is None


def test_a_device_that_does_not_open_is_an_error(driver: _Driver) -> None:
    with pytest.raises(DeviceError, match="no device handle"):
        HapticDevice(backend=OpenHapticsBackend("missing")).connect()
    driver.ticking = False
    backend = OpenHapticsBackend(first_tick_timeout_s=0.1)
    with pytest.raises(DeviceError, match="no servo tick"):
        HapticDevice(backend=backend).connect()
    assert backend._device is None  # the scheduler was stopped again


def test_without_pyopenhaptics_the_error_says_what_to_install(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "pyOpenHaptics", None)
    with pytest.raises(DeviceError, match="pip install pyOpenHaptics"):
        HapticDevice(backend=OpenHapticsBackend()).connect()
