"""Input-device plugins: a registry of :class:`StylusDevice` classes by name, imported lazily.

Built in: ``browser`` (the viewer's gizmo), ``scripted`` (a scripted operator), ``replay`` (a
stylus ``.npz`` file), ``haptic`` (PHANToM / Touch via OpenHaptics) and ``fake-haptic`` (a
simulated haptic stylus). Third-party packages add devices through the entry-point group
``telesdm.devices`` (``name = "package.module:DeviceClass"``), or at run time with
:func:`register_device`.
"""

from __future__ import annotations

import dataclasses
import importlib
from importlib.metadata import entry_points
from typing import Any

from telesdm.client.devices.base import (
    BUTTON_CLUTCH,
    BUTTON_ENABLE,
    DeviceConfig,
    DeviceError,
    DeviceNotConnectedError,
    StylusDevice,
    StylusSample,
    matrix_to_quat,
    quat_to_matrix,
)
from telesdm.errors import ConfigError

__all__ = [
    "BUTTON_CLUTCH",
    "BUTTON_ENABLE",
    "ENTRY_POINT_GROUP",
    "DeviceConfig",
    "DeviceError",
    "DeviceNotConnectedError",
    "StylusDevice",
    "StylusSample",
    "available_devices",
    "device_class",
    "device_config_class",
    "make_device",
    "matrix_to_quat",
    "quat_to_matrix",
    "register_device",
]

ENTRY_POINT_GROUP = "telesdm.devices"

_REGISTRY: dict[str, str | type[StylusDevice]] = {
    "browser": "telesdm.client.devices.browser:BrowserStylus",
    "scripted": "telesdm.client.devices.scripted:ScriptedDevice",
    "replay": "telesdm.client.devices.replay:ReplayDevice",
    "haptic": "telesdm.client.devices.haptic:HapticDevice",
    "fake-haptic": "telesdm.client.devices.haptic:FakeHapticDevice",
}
_entry_points_loaded = False


def register_device(name: str, target: str | type[StylusDevice]) -> None:
    """Register a device class (or its ``"module:Class"`` path, imported on first use)."""
    _REGISTRY[name] = target


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        _REGISTRY.setdefault(ep.name, ep.value)


def available_devices() -> list[str]:
    """Names of all registered devices (built-in and from entry points), sorted."""
    _load_entry_points()
    return sorted(_REGISTRY)


def device_class(name: str) -> type[StylusDevice]:
    """The device class registered as ``name``, importing its module on first use."""
    _load_entry_points()
    target = _REGISTRY.get(name)
    if target is None:
        raise ConfigError("device", name, f"unknown device; choose from {available_devices()}")
    if isinstance(target, str):
        module_name, _, attr = target.partition(":")
        cls = getattr(importlib.import_module(module_name), attr)
        if not (isinstance(cls, type) and issubclass(cls, StylusDevice)):
            raise ConfigError("device", name, f"{target} is not a StylusDevice subclass")
        _REGISTRY[name] = cls
        return cls
    return target


def device_config_class(name: str) -> type[DeviceConfig]:
    """The config dataclass of device ``name``.

    Example:
        >>> "replay" in available_devices(), device_config_class("replay").__name__
        (True, 'ReplayConfig')
    """
    return device_class(name).config_class


def make_device(name: str, config: DeviceConfig | None = None, **kwargs: Any) -> StylusDevice:
    """Build device ``name`` from its config, or from keyword arguments of its config class.

    Args:
        name: A registered device name (:func:`available_devices`).
        config: A ready config instance of the device's config class.
        **kwargs: Fields of the device's config class (used when ``config`` is ``None``).
            Keys that are not fields of the config are passed to the device's constructor
            (e.g. ``operator=`` for the scripted device, ``session=`` for the browser stylus).
    """
    cls = device_class(name)
    cfg_cls = cls.config_class
    names = {f.name for f in dataclasses.fields(cfg_cls)}
    cfg_kwargs = {k: v for k, v in kwargs.items() if k in names}
    extra = {k: v for k, v in kwargs.items() if k not in names}
    if config is None:
        try:
            config = cfg_cls(**cfg_kwargs)
        except TypeError as exc:
            raise ConfigError(f"device.{name}", cfg_kwargs, str(exc)) from exc
    elif cfg_kwargs:
        config = dataclasses.replace(config, **cfg_kwargs)
    return cls(config, **extra)  # type: ignore[call-arg]
