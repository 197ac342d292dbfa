"""A Zenoh router for deployments without ``zenohd`` (``telesdm router``).

Usage::

    telesdm router                                          # routes on tcp/127.0.0.1:7447
    telesdm router --zenoh-config docker/zenoh/router-secure.json5   # TLS + user/password

The router inside ``eclipse-zenoh`` (no ``zenohd`` plugins): the same JSON5 files as
``zenohd -c``; it routes every key until SIGINT or SIGTERM. See ``docs/server.md``.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from pathlib import Path

from telesdm.protocol.bus import DEFAULT_ENDPOINT, BusConfig, open_session

__all__ = ["RouterConfig", "main"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class RouterConfig:
    """Settings of ``telesdm router``.

    Attributes:
        listen: Endpoints to route on. Empty with a configuration file: the file's endpoints;
            empty without one: ``tcp/127.0.0.1:7447``.
        connect: Other routers to connect to (a router mesh).
        zenoh_config: A Zenoh JSON5 file (as for ``zenohd -c``); its ``mode`` is overridden.
    """

    listen: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": f"endpoints to route on (default: {DEFAULT_ENDPOINT}, or the Zenoh file's)",
            "metavar": "ENDPOINT",
        },
    )
    connect: tuple[str, ...] = field(
        default=(), metadata={"help": "other routers to connect to", "metavar": "ENDPOINT"}
    )
    zenoh_config: Path | None = field(
        default=None, metadata={"help": "Zenoh JSON5 configuration file (as for zenohd -c)"}
    )

    def __post_init__(self) -> None:
        self.bus()  # names a malformed endpoint now, not when the session opens

    def bus(self) -> BusConfig:
        """The bus settings of the router's session."""
        listen = self.listen
        if not listen and self.zenoh_config is None:
            listen = (DEFAULT_ENDPOINT,)
        return BusConfig(
            connect=self.connect, listen=listen, zenoh_config=self.zenoh_config, mode="router"
        )


def main(cfg: RouterConfig, stop: threading.Event | None = None) -> int:
    """Route until ``stop`` is set (or the process is interrupted)."""
    stop = stop or threading.Event()
    bus = cfg.bus()
    where = ", ".join(bus.listen) or f"the endpoints of {bus.zenoh_config}"
    with open_session(bus) as session:
        log.info("zenoh router %s routing on %s", session.info.zid(), where)
        while not stop.wait(1.0):
            pass
    return 0
