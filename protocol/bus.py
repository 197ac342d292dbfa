"""The Zenoh bus: the one module in telesdm that opens Zenoh sessions.

Every process opens its session with :func:`open_session` and a :class:`BusConfig`. The
defaults suit a machine without a network (peers, multicast scouting off, explicit
``tcp/127.0.0.1`` endpoints); a router, TLS, authentication or access control is plain Zenoh
configuration passed as ``--zenoh-config``. How the mode and endpoints are chosen:
"Transport" in ``docs/protocol.md``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import re
import secrets
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import zenoh

from telesdm.errors import ConfigError

__all__ = [
    "DEFAULT_ENDPOINT",
    "REALTIME_TUNING",
    "BusConfig",
    "BusScope",
    "make_zenoh_config",
    "open_session",
    "query_payloads",
    "zenoh",
]

log = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LOOPBACK_ANY = "tcp/127.0.0.1:0"

REALTIME_TUNING: dict[str, str] = {
    # Express messages take one queue slot each; Zenoh's default of 2 slots per priority drops
    # states as soon as the transmit thread is starved for two periods (seen on a loaded
    # 2-core machine with 10 observers). 16 is Zenoh's maximum.
    "transport/link/tx/queue/size/real_time": "16",
    # With congestion control DROP a full queue makes put() wait this long (µs) before
    # dropping; the default 1000 µs stalls a 1 kHz loop whenever one subscriber lags.
    "transport/link/tx/queue/congestion_control/drop/wait_before_drop": "100",
}
"""Zenoh settings for a session that publishes the state stream (the robot server applies
them to its own session unless a ``--zenoh-config`` file is given)."""


@dataclass(frozen=True, kw_only=True)
class BusConfig:
    """How a process joins the Zenoh bus. The same four flags on every subcommand.

    Attributes:
        robot: Robot id; every key lives under ``telesdm/<robot>/``.
        connect: Endpoints to connect to (routers or a listening peer).
        listen: Endpoints to listen on. Empty: listen nowhere (a pure client of the bus).
        zenoh_config: A Zenoh JSON5 configuration file (TLS, auth, routers); flags override it.
        mode: Zenoh session mode. ``auto``: a peer, except that a session which only connects
            to another machine is a client; with a configuration file, the file's mode.
    """

    __cli_flat__ = True

    robot: str = field(default="pa10", metadata={"help": "robot id (key prefix telesdm/<robot>/)"})
    connect: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "Zenoh endpoints to connect to, e.g. tcp/127.0.0.1:7447",
            "metavar": "ENDPOINT",
        },
    )
    listen: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "Zenoh endpoints to listen on, e.g. tcp/127.0.0.1:7447",
            "metavar": "ENDPOINT",
        },
    )
    zenoh_config: Path | None = field(
        default=None, metadata={"help": "Zenoh JSON5 configuration file (routers, TLS, auth)"}
    )
    mode: Literal["auto", "peer", "client", "router"] = field(
        default="auto",
        metadata={"help": "Zenoh session mode (auto: peer if listening, else client)"},
    )

    connect_timeout_s: float = field(
        default=30.0,
        metadata={"help": "a client session waits this long for its peer (< 0: forever)"},
    )

    def __post_init__(self) -> None:
        if not self.robot or "/" in self.robot or any(c in self.robot for c in "*$#?"):
            raise ConfigError(
                "robot", self.robot, "must be a non-empty key chunk without / * $ # ?"
            )
        for name in ("connect", "listen"):
            for ep in getattr(self, name):
                if "/" not in ep:
                    raise ConfigError(name, ep, "expected an endpoint like tcp/127.0.0.1:7447")

    def or_default(
        self, *, connect: tuple[str, ...] = (), listen: tuple[str, ...] = ()
    ) -> BusConfig:
        """This configuration, or -- when it names no endpoint and no Zenoh file -- one with
        these endpoints (``telesdm intent`` alone connects to :data:`DEFAULT_ENDPOINT`)."""
        if self.connect or self.listen or self.zenoh_config is not None:
            return self
        return self.with_endpoints(connect=connect, listen=listen)

    def with_endpoints(
        self, *, connect: tuple[str, ...] | None = None, listen: tuple[str, ...] | None = None
    ) -> BusConfig:
        """Return a copy with other endpoints (used by ``telesdm demo`` and the tests)."""
        return dataclasses.replace(
            self,
            connect=self.connect if connect is None else connect,
            listen=self.listen if listen is None else listen,
        )


def make_zenoh_config(cfg: BusConfig, overrides: Mapping[str, str] | None = None) -> zenoh.Config:
    """Translate a :class:`BusConfig` into a ``zenoh.Config``.

    Args:
        cfg: The bus settings.
        overrides: Extra Zenoh settings, key path -> JSON5 value (e.g. :data:`REALTIME_TUNING`),
            applied last.
    """
    if cfg.zenoh_config is not None:
        try:
            zcfg = zenoh.Config.from_file(str(cfg.zenoh_config))
        except Exception as exc:  # zenoh raises its own ZError with the parse message
            raise ConfigError("zenoh_config", str(cfg.zenoh_config), str(exc)) from exc
        from_file = True
    else:
        zcfg = zenoh.Config()
        from_file = False
    listen = list(cfg.listen)
    mode, gossip = cfg.mode, False
    if mode == "auto" and not from_file:
        if cfg.connect and not cfg.listen and all(map(_is_loopback, cfg.connect)):
            # A peer that only connects on this machine also listens on a free loopback port
            # and gossips over its connection, so the peers of one machine mesh with each other
            # (peers do not route for peers: two that only connect to a third would not meet).
            mode, gossip, listen = "peer", True, [LOOPBACK_ANY]
        elif cfg.connect and not cfg.listen:
            mode = "client"  # a listening peer or router routes for its clients
        else:
            mode, gossip = "peer", bool(cfg.listen)
    if mode == "client" and not from_file:
        # A client has no bus without its peer: wait for it; it reconnects after restarts.
        wait_ms = -1 if cfg.connect_timeout_s < 0 else int(cfg.connect_timeout_s * 1000)
        zcfg.insert_json5("connect/timeout_ms", json.dumps(wait_ms))
    if mode != "auto":
        zcfg.insert_json5("mode", json.dumps(mode))
    if not from_file:
        zcfg.insert_json5("scouting/multicast/enabled", "false")
        zcfg.insert_json5("scouting/gossip/enabled", json.dumps(gossip))
    if cfg.connect or not from_file:
        zcfg.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    if listen or not from_file:
        # In peer mode the default listen endpoint binds every interface: be explicit.
        zcfg.insert_json5("listen/endpoints", json.dumps(listen))
    for key, value in (overrides or {}).items():
        try:
            zcfg.insert_json5(key, value)
        except Exception as exc:  # zenoh's ZError names the bad key
            raise ConfigError(f"zenoh:{key}", value, str(exc)) from exc
    return zcfg


def _is_loopback(endpoint: str) -> bool:
    """Whether a Zenoh endpoint (``tcp/127.0.0.1:7447``) names this machine's loopback."""
    address = endpoint.split("/", 1)[-1].split("#", 1)[0]
    host = address.rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


def open_session(cfg: BusConfig, overrides: Mapping[str, str] | None = None) -> zenoh.Session:
    """Open a Zenoh session. Use it as a context manager (or ``close()`` it): a session with
    callback subscribers left open keeps the interpreter from exiting.

    ``overrides``: extra Zenoh settings, as in :func:`make_zenoh_config`.

    Example::

        with open_session(BusConfig(listen=("tcp/127.0.0.1:7447",))) as session:
            session.declare_publisher("telesdm/pa10/state").put(b"...")
    """
    zcfg = make_zenoh_config(cfg, overrides)
    try:
        session = zenoh.open(zcfg)
    except Exception as exc:
        raise ConfigError(
            "zenoh", f"connect={list(cfg.connect)} listen={list(cfg.listen)}", _zenoh_reason(exc)
        ) from exc
    log.debug(
        "zenoh session %s open (connect=%s listen=%s)", session.info.zid(), cfg.connect, cfg.listen
    )
    return session


class BusScope:
    """A service's place on the bus: its session and the entities it declared there.

    The session is either lent by the caller (never closed here) or opened by :meth:`open`
    (closed by :meth:`close`). :meth:`close` undeclares the entities newest first, ignoring
    those already gone with their session; it is safe twice and on a half-started service.

    Example::

        scope = BusScope(None)
        session = scope.open(BusConfig(listen=("tcp/127.0.0.1:7447",)))
        scope.add(session.declare_publisher("telesdm/pa10/state"))
        scope.close()
    """

    def __init__(self, session: zenoh.Session | None = None) -> None:
        self.session = session
        self._owned = False
        self._entities: list[Any] = []

    def open(self, cfg: BusConfig, overrides: Mapping[str, str] | None = None) -> zenoh.Session:
        """The lent session, or a new one opened with :func:`open_session` (and owned)."""
        if self.session is None:
            self.session = open_session(cfg, overrides)
            self._owned = True
        return self.session

    def add(self, *entities: Any) -> None:
        """Remember declared entities (publishers, subscribers, queryables, tokens)."""
        self._entities.extend(entities)

    def close(self) -> None:
        """Undeclare every entity, newest first; close the session if :meth:`open` opened it."""
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:  # already closed with its session
                pass
        self._entities = []
        if self._owned and self.session is not None:
            self.session.close()
            self.session, self._owned = None, False


_RUST_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?")


def _zenoh_reason(exc: Exception) -> str:
    """Zenoh's error message without its Rust source locations (`` at /root/.cargo/...rs:61.``),
    with a hint for the commonest one, a port in use."""
    reason = _RUST_LOCATION.sub("", str(exc)).strip()
    if "Address already in use" in reason:
        reason += (
            "; another telesdm server or demo is running (or another program has the port): "
            "stop it, or pass --listen tcp/127.0.0.1:<another port>"
        )
    return reason


def query_payloads(
    session: zenoh.Session,
    selector: str,
    payload: bytes | None = None,
    timeout_s: float = 2.0,
    every_reply: bool = False,
) -> list[bytes]:
    """Ask the queryables matching ``selector``; the payloads of the good replies, in order.

    ``every_reply`` turns Zenoh's reply consolidation off: by default replies on the same key
    are merged to the latest, which is right for "the current value" and wrong for a history.
    """
    mode = zenoh.ConsolidationMode.NONE if every_reply else zenoh.ConsolidationMode.AUTO
    replies = session.get(selector, payload=payload, timeout=timeout_s, consolidation=mode)
    return [r.ok.payload.to_bytes() for r in replies if r.ok is not None]


def new_client_id(prefix: str) -> str:
    """A short random id naming one process on the bus (``operator-3fa2c1``)."""
    return f"{prefix}-{secrets.token_hex(3)}"
