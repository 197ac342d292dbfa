"""``telesdm server``: run the simulated PA10-6C robot server until interrupted.

Usage::

    telesdm server                                   # listens on tcp/127.0.0.1:7447
    telesdm server --listen tcp/0.0.0.0:7447 --rate-hz 1000
    telesdm server --lockstep                        # one control period per command (tests)
    telesdm server --zenoh-config robot.json5        # a copy of docker/zenoh/client*.json5
    telesdm server --scene office --robot base       # the mobile base's tour (docs/mobile.md)
"""

from __future__ import annotations

import logging
import signal
import threading
from typing import Any

from telesdm.server.config import ServerConfig
from telesdm.server.mobile_base import MobileBaseServer
from telesdm.server.robot import RobotServer

__all__ = ["ServerConfig", "main"]

log = logging.getLogger("telesdm.server")


def main(cfg: ServerConfig) -> int:
    """Run the server until SIGINT (exit code 130, as every subcommand) or SIGTERM (0); 1 if
    the loop failed.

    The signal handlers only set the stop flag (no exception raised into a waiting thread), so
    the shutdown is always the same clean :meth:`RobotServer.stop`.
    """
    server: RobotServer | MobileBaseServer = (
        MobileBaseServer(cfg) if cfg.office_scene else RobotServer(cfg)
    )
    signals: list[int] = []
    saved: dict[int, Any] = {}

    def _on_signal(signum: int, frame: object) -> None:
        signals.append(signum)
        server.request_stop()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            saved[sig] = signal.signal(sig, _on_signal)
    try:
        with server:
            if not signals:  # a signal during start() has set nothing that start() cleared
                server.serve_forever()
    finally:
        for signum, handler in saved.items():
            signal.signal(signum, handler)
    if server.failed:
        return 1
    if signals and signals[0] == signal.SIGINT:
        log.info("interrupted; shut down cleanly")
        return 130
    if signals:
        log.info("terminated; shut down cleanly")
    return 0
