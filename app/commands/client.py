"""``telesdm client``: serve the browser viewer and drive the arm from a stylus device.

Usage::

    telesdm client --device browser --connect tcp/127.0.0.1:7447     # drag the gizmo
    telesdm client --device haptic --connect tcp/127.0.0.1:7447       # a PHANToM / Touch
    telesdm client --no-drive --port 8081                             # watch only

Prints the viewer's URL; ``scripted`` and ``replay`` run in ``telesdm operator`` (docs/client.md).
"""

from __future__ import annotations

import logging
import threading
from contextlib import ExitStack
from dataclasses import dataclass, field

from telesdm.client.devices import available_devices, make_device
from telesdm.client.teleop import TeleopConfig, TeleopLoop
from telesdm.client.viewer import Viewer, ViewerConfig
from telesdm.errors import ConfigError
from telesdm.protocol.bus import DEFAULT_ENDPOINT, BusConfig, new_client_id, open_session
from telesdm.protocol.robot_link import RobotLink

__all__ = ["HEADLESS_DEVICES", "ClientConfig", "main"]

log = logging.getLogger(__name__)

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
        if not 0 <= self.port <= 65535:
            raise ConfigError("port", self.port, "must be in 0..65535 (0: any free port)")
        for name in ("rate_hz", "server_timeout_s"):
            value = getattr(self, name)
            if not value > 0:
                raise ConfigError(name, value, "must be > 0")
        if not self.duration_s >= 0:
            raise ConfigError("duration_s", self.duration_s, "must be >= 0 (0: never stop)")


def main(cfg: ClientConfig) -> int:
    """Serve the viewer (and the teleop loop) until interrupted or ``duration_s`` passed.

    With a device other than ``browser`` the device's :class:`TeleopLoop` drives and is handed
    to the viewer (``loop=``), so *Accept assistance* yields that loop's lease.
    """

    bus = cfg.bus.or_default(connect=(DEFAULT_ENDPOINT,))
    browser = cfg.device == "browser"
    vcfg = ViewerConfig(
        robot=bus.robot,
        host=cfg.host,
        port=cfg.port,
        drive=cfg.drive and browser,
        server_timeout_s=cfg.server_timeout_s,
    )
    stop = threading.Event()
    with open_session(bus) as session, ExitStack() as stack:
        loop = None
        if cfg.drive and not browser:
            link = RobotLink(session, robot=bus.robot, client_id=new_client_id("client"))
            stack.callback(link.close)
            loop = TeleopLoop(
                link, make_device(cfg.device), config=TeleopConfig(rate_hz=cfg.rate_hz)
            )
            stack.callback(loop.stop)
            loop.start(timeout_s=cfg.server_timeout_s)
        viewer = Viewer(
            session,
            vcfg,
            teleop=TeleopConfig(rate_hz=cfg.rate_hz, acquire_on_start=False),
            loop=loop,
        )
        stack.callback(viewer.close)
        print(f"viewer: {viewer.url}", flush=True)
        stop.wait(cfg.duration_s if cfg.duration_s > 0 else None)
    return 0
