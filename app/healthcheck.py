"""Container health check: is a process of a given role present on the bus?

Every telesdm process declares a liveliness token ``telesdm/<robot>/alive/<role>/<id>``. This
probe joins the bus, asks for such tokens and exits 0 if one answers, 1 otherwise. It is the
``HEALTHCHECK`` of ``docker/Dockerfile`` and reads its settings from the environment::

    TELESDM_HEALTH_ROLE=server TELESDM_ROBOT=pa10 ZENOH_ENDPOINT=tcp/zenohd:7447 telesdm-healthcheck
    TELESDM_HEALTH_ROLE=client TELESDM_HEALTH_ID='viewer-*' ... telesdm-healthcheck
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from telesdm.server.bus import BusConfig, open_session
from telesdm.server.protocol import Keys


def is_alive(cfg: BusConfig, role: str, ident: str = "*", timeout_s: float = 3.0) -> bool:
    """Whether a liveliness token ``alive/<role>/<ident>`` exists under ``cfg.robot``.

    ``ident`` may be a key-expression chunk with ``*``, e.g. ``viewer-*``: the intention service
    also holds an ``alive/client/…`` token, so the viewer's container checks its own kind.
    """
    if ident != "*":
        ident = ident.replace("$*", "*").replace("*", "$*")  # a wildcard inside a key chunk
    with open_session(cfg) as session:
        replies = session.liveliness().get(Keys(cfg.robot).alive(role, ident), timeout=timeout_s)
        return any(r.ok is not None for r in replies)


def main() -> int:
    """Entry point of ``telesdm-healthcheck``; configured by environment variables."""
    endpoint = os.environ.get("ZENOH_ENDPOINT", "tcp/127.0.0.1:7447")
    config = os.environ.get("ZENOH_CONFIG")
    cfg = BusConfig(
        robot=os.environ.get("TELESDM_ROBOT", "pa10"),
        connect=(endpoint,),
        zenoh_config=Path(config) if config else None,
        mode="client",
    )
    role = os.environ.get("TELESDM_HEALTH_ROLE", "server")
    ident = os.environ.get("TELESDM_HEALTH_ID", "*")
    ok = is_alive(cfg, role, ident)
    print(f"{role}/{ident} on {cfg.robot}: {'alive' if ok else 'not found'}")
    return 0 if ok else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
