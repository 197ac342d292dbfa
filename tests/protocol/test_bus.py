"""The Zenoh bus defaults: processes that only connect still reach each other."""

from __future__ import annotations

import ast
import contextlib
import json
import threading
import time
import tomllib
from pathlib import Path

import pytest

from telesdm.protocol.bus import BusConfig, make_zenoh_config, open_session


@pytest.mark.parametrize("start_listener_first", [True, False])
def test_connect_only_sessions_reach_each_other(endpoint: str, start_listener_first: bool) -> None:
    """Intention service and viewer both connect to the server's endpoint: the estimates one
    publishes must reach the other, and queries too, whichever process starts first."""
    with contextlib.ExitStack() as stack:
        if start_listener_first:
            stack.enter_context(open_session(BusConfig(listen=(endpoint,))))
        a = stack.enter_context(open_session(BusConfig(connect=(endpoint,))))
        b = stack.enter_context(open_session(BusConfig(connect=(endpoint,))))
        if not start_listener_first:
            stack.enter_context(open_session(BusConfig(listen=(endpoint,))))
        got = threading.Event()
        sub = b.declare_subscriber("telesdm/test/x", lambda s: got.set())
        qbl = b.declare_queryable("telesdm/test/q", lambda q: q.reply("telesdm/test/q", b"ok"))
        time.sleep(0.3)
        pub = a.declare_publisher("telesdm/test/x")
        deadline = time.monotonic() + 10.0
        while not got.is_set() and time.monotonic() < deadline:
            pub.put(b"x")
            got.wait(0.05)
        assert got.is_set()
        replies = [r for r in a.get("telesdm/test/q", timeout=2.0) if r.ok is not None]
        assert [r.ok.payload.to_bytes() for r in replies] == [b"ok"]
        sub.undeclare()
        qbl.undeclare()


def test_mode_auto_and_config_files(tmp_path: Path) -> None:
    def mode(cfg: BusConfig) -> str:
        return json.loads(make_zenoh_config(cfg).get_json("mode"))

    assert mode(BusConfig(listen=("tcp/127.0.0.1:1",))) == "peer"
    assert mode(BusConfig(connect=("tcp/127.0.0.1:1",))) == "peer"
    assert mode(BusConfig(connect=("tcp/10.1.2.3:7447",))) == "client"
    assert mode(BusConfig(connect=("tcp/127.0.0.1:1",), mode="peer")) == "peer"
    assert mode(BusConfig()) == "peer"  # an isolated in-process bus
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "router" }')
    assert mode(BusConfig(zenoh_config=f)) == "router"
    assert mode(BusConfig(zenoh_config=f, mode="client")) == "client"


def test_a_client_waits_for_its_peer_and_names_it_when_absent(endpoint: str) -> None:
    from telesdm.errors import ConfigError

    t0 = time.monotonic()
    try:
        open_session(BusConfig(connect=(endpoint,), mode="client", connect_timeout_s=0.5)).close()
    except ConfigError as exc:
        assert endpoint in str(exc)
    else:
        raise AssertionError("opened a client session without a peer")
    assert time.monotonic() - t0 < 5.0

    def late_listener() -> None:
        time.sleep(1.0)
        with open_session(BusConfig(listen=(endpoint,))):
            done.wait(10.0)

    done = threading.Event()
    threading.Thread(target=late_listener, daemon=True).start()
    try:
        client = BusConfig(connect=(endpoint,), mode="client", connect_timeout_s=10.0)
        with open_session(client) as s:
            assert s.info.zid() is not None
    finally:
        done.set()


def test_only_the_bus_module_imports_zenoh_and_opens_sessions() -> None:
    """``telesdm.protocol.bus`` is the one module that imports ``zenoh`` (the others take the
    name from it) and the one that calls ``zenoh.open``, in every package of the project."""
    root = Path(__file__).resolve().parents[2]
    folders = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-dir"
    ].values()
    offenders: list[str] = []
    for folder in folders:
        for path in sorted((root / folder).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            tree = ast.parse(path.read_text(), rel)
            for node in ast.walk(tree):
                imports = isinstance(node, ast.Import) and any(
                    a.name.split(".")[0] == "zenoh" for a in node.names
                )
                imports |= (
                    isinstance(node, ast.ImportFrom)
                    and node.level == 0
                    and ((node.module or "").split(".")[0] == "zenoh")
                )
                opens = (
                    isinstance(node, ast.Attribute)
                    and node.attr == "open"
                    and isinstance(node.value, ast.Name)
                    and node.value.id == "zenoh"
                )
                if (imports or opens) and rel != "protocol/bus.py":
                    offenders.append(f"{rel}:{node.lineno}")
    assert folders and not offenders, offenders
