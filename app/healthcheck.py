"""Container health check: is a process of a given role present on the bus?

Every telesdm process declares a liveliness token ``telesdm/<robot>/alive/<role>/<id>``. This
probe joins the bus as a Zenoh client, asks for such tokens and exits 0 if one answers, 1
otherwise (with one line saying why: not found, or the bus unreachable). It is the
``HEALTHCHECK`` of ``docker/Dockerfile`` and reads its settings from the environment::

    TELESDM_HEALTH_ROLE=server TELESDM_ROBOT=pa10 ZENOH_ENDPOINT=tcp/zenohd:7447 telesdm-healthcheck
    TELESDM_HEALTH_ROLE=client TELESDM_HEALTH_ID='viewer-*' ... telesdm-healthcheck
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from telesdm.errors import ConfigError, TelesdmError
from telesdm.protocol import Keys
from telesdm.protocol.bus import BusConfig, open_session

__all__ = ["DEFAULT_TIMEOUT_S", "is_alive", "main"]

DEFAULT_TIMEOUT_S = 3.0
"""Seconds to wait for the router, then as long again for a token (the Dockerfile's
``HEALTHCHECK --timeout=10s`` must outlast both)."""

_SOURCE_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?$")

_ENVIRONMENT = f"""\
environment:
  TELESDM_HEALTH_ROLE       role whose token is looked for: server, client, intent (default: server)
  TELESDM_HEALTH_ID         id chunk of the token, '*' allowed, e.g. 'viewer-*' (default: *)
  TELESDM_ROBOT             robot id (default: pa10)
  ZENOH_ENDPOINT            the router or peer to connect to (default: tcp/127.0.0.1:7447;
                            docker/compose.yaml sets tcp/zenohd:7447)
  ZENOH_CONFIG              a Zenoh JSON5 file, e.g. for TLS (default: none)
  TELESDM_HEALTH_TIMEOUT_S  seconds to wait for the router, then for a token
                            (default: {DEFAULT_TIMEOUT_S:g})

exit status: 0 alive, 1 not found or bus unreachable, 2 bad arguments or settings"""


def is_alive(cfg: BusConfig, role: str, ident: str = "*", timeout_s: float = 3.0) -> bool:
    """Whether a liveliness token ``alive/<role>/<ident>`` exists under ``cfg.robot``.

    ``ident`` may be a key-expression chunk with ``*``, e.g. ``viewer-*``: the intention service
    also holds an ``alive/client/…`` token, so the viewer's container checks its own kind.

    Raises:
        ConfigError: The session could not be opened (for a client: no router or peer answered
            within ``cfg.connect_timeout_s``).
    """
    if ident != "*":
        ident = ident.replace("$*", "*").replace("*", "$*")  # a wildcard inside a key chunk
    # With a Zenoh file the file decides the connect timeout; the probe must still fail fast.
    wait_ms = -1 if cfg.connect_timeout_s < 0 else int(cfg.connect_timeout_s * 1000)
    with open_session(cfg, {"connect/timeout_ms": json.dumps(wait_ms)}) as session:
        replies = session.liveliness().get(Keys(cfg.robot).alive(role, ident), timeout=timeout_s)
        return any(r.ok is not None for r in replies)


def _settings(env: Mapping[str, str]) -> tuple[BusConfig, str, str, float]:
    """The probe's bus, role, id and timeout from ``env``; :class:`ConfigError` if invalid."""
    raw = env.get("TELESDM_HEALTH_TIMEOUT_S", str(DEFAULT_TIMEOUT_S))
    try:
        timeout_s = float(raw)
    except ValueError:
        raise ConfigError("TELESDM_HEALTH_TIMEOUT_S", raw, "expected seconds") from None
    if not timeout_s > 0:
        raise ConfigError("TELESDM_HEALTH_TIMEOUT_S", raw, "must be > 0")
    config = env.get("ZENOH_CONFIG")
    cfg = BusConfig(
        robot=env.get("TELESDM_ROBOT", "pa10"),
        connect=(env.get("ZENOH_ENDPOINT", "tcp/127.0.0.1:7447"),),
        zenoh_config=Path(config) if config else None,
        mode="client",
        connect_timeout_s=timeout_s,
    )
    role = env.get("TELESDM_HEALTH_ROLE", "server")
    ident = env.get("TELESDM_HEALTH_ID", "*")
    return cfg, role, ident, timeout_s


def main(argv: Sequence[str] | None = None, env: Mapping[str, str] | None = None) -> int:
    """Entry point of ``telesdm-healthcheck``; configured by environment variables.

    Args:
        argv: The arguments (default ``sys.argv[1:]``); only ``--help`` is accepted.
        env: The environment (default ``os.environ``).

    Returns:
        0 if a token answered, 1 if none did or the bus was unreachable, 2 on bad settings.
    """
    parser = argparse.ArgumentParser(
        prog="telesdm-healthcheck",
        description=(__doc__ or "").split("\n\n")[0],
        epilog=_ENVIRONMENT,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    try:
        parser.parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:  # --help (0) or an unexpected argument (2)
        return int(exc.code or 0) if isinstance(exc.code, int | None) else 2
    try:
        cfg, role, ident, timeout_s = _settings(os.environ if env is None else env)
    except ConfigError as exc:
        print(f"telesdm-healthcheck: {exc}", file=sys.stderr)
        return 2
    where = f"{role}/{ident} on {cfg.robot} via {cfg.connect[0]}"
    try:
        ok = is_alive(cfg, role, ident, timeout_s=timeout_s)
    except TelesdmError as exc:
        reason = getattr(exc, "reason", str(exc))
        reason = _SOURCE_LOCATION.sub("", reason).strip()  # zenoh appends "at <file.rs>:<line>."
        print(f"{where}: bus unreachable within {timeout_s:g} s: {reason}")
        return 1
    print(f"{where}: {'alive' if ok else 'not found'}")
    return 0 if ok else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
