"""``telesdm client``: serve the browser viewer and drive the arm from a stylus device.

Usage::

    telesdm client --device browser --connect tcp/127.0.0.1:7447     # drag the gizmo
    telesdm client --device fake-haptic --connect tcp/127.0.0.1:7447  # simulated PHANToM
    telesdm client --device haptic --connect tcp/127.0.0.1:7447       # a real PHANToM / Touch
    telesdm client --no-drive --port 8081                             # watch only

It prints the viewer's URL (default http://127.0.0.1:8080) and runs until Ctrl-C. With
``--device browser`` the gizmo in the page is the stylus; with any other device the device
drives through its own teleop loop, the page watches, and its *Accept assistance* button
yields that loop's lease.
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
from telesdm.server.bus import DEFAULT_ENDPOINT, BusConfig, new_client_id, open_session

__all__ = ["ClientConfig", "main"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class ClientConfig:
    """Settings of ``telesdm client``."""

    bus: BusConfig = field(default_factory=BusConfig)
    device: str = field(default="browser", metadata={"help": "input device"})
    host: str = field(default="127.0.0.1", metadata={"help": "viewer HTTP host"})
    port: int = field(default=8080, metadata={"help": "viewer HTTP port"})
    drive: bool = field(default=True, metadata={"help": "drive the arm (else only watch)"})
    rate_hz: float = field(default=100.0, metadata={"help": "control rate"})
    duration_s: float = field(default=0.0, metadata={"help": "stop after this long (0: never)"})

    def __post_init__(self) -> None:
        if self.device not in available_devices():
            raise ConfigError("device", self.device, f"choose from {available_devices()}")


def main(cfg: ClientConfig) -> int:
    """Serve the viewer (and the teleop loop) until interrupted or ``duration_s`` passed.

    With a device other than ``browser`` the device's :class:`TeleopLoop` drives and is handed
    to the viewer (``loop=``), so *Accept assistance* yields that loop's lease.
    """
    from telesdm.server.link import RobotLink

    bus = (
        cfg.bus
        if (cfg.bus.connect or cfg.bus.listen)
        else cfg.bus.with_endpoints(connect=(DEFAULT_ENDPOINT,))
    )
    browser = cfg.device == "browser"
    vcfg = ViewerConfig(robot=bus.robot, host=cfg.host, port=cfg.port, drive=cfg.drive and browser)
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
            loop.start()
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
