"""``telesdm client``: serve the browser viewer and drive the arm from a stylus device.

Usage::

    telesdm client --device browser --connect tcp/127.0.0.1:7447     # drag the gizmo
    telesdm client --device haptic --connect tcp/127.0.0.1:7447       # a PHANToM / Touch
    telesdm client --no-drive --port 8081                             # watch only
    telesdm client --scene office --robot base      # the mobile base: scan and room belief

Prints the viewer's URL; ``scripted`` and ``replay`` run in ``telesdm operator`` (docs/client.md).
"""

from __future__ import annotations

import logging
import threading
from contextlib import ExitStack

from telesdm.client.devices import make_device
from telesdm.client.teleop import TeleopConfig, TeleopLoop
from telesdm.client.viewer import Viewer, ViewerConfig
from telesdm.client.viewer_mobile import MobileViewer
from telesdm.commands.client_config import HEADLESS_DEVICES, ClientConfig
from telesdm.protocol.bus import DEFAULT_ENDPOINT, new_client_id, open_session
from telesdm.protocol.robot_link import RobotLink

__all__ = ["HEADLESS_DEVICES", "ClientConfig", "main"]

log = logging.getLogger(__name__)


def main(cfg: ClientConfig) -> int:
    """Serve the viewer (and the teleop loop) until interrupted or ``duration_s`` passed.

    With a device other than ``browser`` the device's :class:`TeleopLoop` drives and is handed
    to the viewer (``loop=``), so *Accept assistance* yields that loop's lease.
    """

    bus = cfg.bus.or_default(connect=(DEFAULT_ENDPOINT,))
    if cfg.scene == "office":
        return _watch_office(cfg)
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


def _watch_office(cfg: ClientConfig) -> int:
    """The mobile base's page (:class:`MobileViewer`) until interrupted or ``duration_s``."""
    bus = cfg.bus.or_default(connect=(DEFAULT_ENDPOINT,))
    with (
        open_session(bus) as session,
        MobileViewer(session, bus.robot, host=cfg.host, port=cfg.port) as viewer,
    ):
        print(f"viewer: {viewer.url}", flush=True)
        threading.Event().wait(cfg.duration_s if cfg.duration_s > 0 else None)
    return 0
