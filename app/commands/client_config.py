"""Settings of ``telesdm client`` (:class:`ClientConfig`), apart from the client itself.

Importing it loads the device registry but not the viewer (viser), so the CLI builds
``telesdm client --help`` and checks the flags quickly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from telesdm.client.devices import available_devices
from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig

__all__ = ["HEADLESS_DEVICES", "ClientConfig"]

HEADLESS_DEVICES = ("scripted", "replay")
"""Devices that ``telesdm client`` refuses: they need a task or a file (``telesdm operator``)."""


@dataclass(frozen=True, kw_only=True)
class ClientConfig:
    """Settings of ``telesdm client``."""

    bus: BusConfig = field(default_factory=BusConfig)
    device: str = field(
        default="browser",
        metadata={"help": "input device: browser, fake-haptic, haptic (or a plugin's)"},
    )
    host: str = field(default="127.0.0.1", metadata={"help": "viewer HTTP host"})
    port: int = field(default=8080, metadata={"help": "viewer HTTP port (0: any free port)"})
    drive: bool = field(default=True, metadata={"help": "drive the arm (else only watch)"})
    rate_hz: float = field(default=100.0, metadata={"help": "control rate"})
    duration_s: float = field(default=0.0, metadata={"help": "stop after this long (0: never)"})
    server_timeout_s: float = field(default=10.0, metadata={"help": "wait for the server"})
    scene: Literal["arm", "office"] = field(
        default="arm",
        metadata={"help": "office: watch the mobile base (scan, room belief), drive nothing"},
    )

    def __post_init__(self) -> None:
        if self.device in HEADLESS_DEVICES:
            raise ConfigError(
                "device",
                self.device,
                f"{self.device!r} needs options this command does not take; "
                "use telesdm operator --device " + self.device,
            )
        if self.device not in available_devices():
            choices = [d for d in available_devices() if d not in HEADLESS_DEVICES]
            raise ConfigError("device", self.device, f"choose from {choices}")
        if not self.drive and self.device != "browser":
            raise ConfigError("device", self.device, "--no-drive only watches: leave --device out")
        if self.scene == "office" and self.device != "browser":
            raise ConfigError("device", self.device, "--scene office only watches the base")
        if not 0 <= self.port <= 65535:
            raise ConfigError("port", self.port, "must be in 0..65535 (0: any free port)")
        for name in ("rate_hz", "server_timeout_s"):
            value = getattr(self, name)
            if not value > 0:
                raise ConfigError(name, value, "must be > 0")
        if not self.duration_s >= 0:
            raise ConfigError("duration_s", self.duration_s, "must be >= 0 (0: never stop)")
