"""The ``telesdm`` command line: one entry point, one subcommand per process or job.

``telesdm --help`` lists them; the README shows each in use. Every subcommand's settings are a
typed dataclass (:mod:`telesdm.config`), taken, in increasing precedence, from its defaults, the
table named after the subcommand in the ``--config`` TOML file (plus a shared ``[bus]`` table)
and the flags. The subcommands that join a bus (``server``, ``client``, ``operator``,
``intent``, ``localise``, ``watch``, ``demo``) share the Zenoh flags of
:class:`telesdm.protocol.bus.BusConfig`. Mains are pure: ``main(cfg)`` takes the built
configuration and returns an exit code; parsing happens only here.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import importlib
import importlib.util
import logging
import re
import signal
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from telesdm import __version__
from telesdm.config import add_arguments, build, load_toml
from telesdm.errors import ConfigError, TelesdmError
from telesdm.protocol.bus import DEFAULT_ENDPOINT

__all__ = ["COMMANDS", "main", "parse"]


@dataclass(frozen=True)
class Command:
    """A subcommand: where its ``main(cfg) -> int`` and its config dataclass live.

    ``config`` is ``"Class"`` (in ``module``) or ``"light.module:Class"``: a module that loads
    none of the heavy parts (pybullet, Pinocchio, numba, viser), so that ``--help`` and parsing
    stay fast; ``module`` itself is imported only to run the subcommand.
    """

    module: str
    help: str
    config: str = "Config"
    entry: str = "main"


COMMANDS: dict[str, Command] = {
    "server": Command(
        "telesdm.commands.server",
        "run the simulated PA10 robot server",
        "telesdm.server.config:ServerConfig",
    ),
    "client": Command(
        "telesdm.commands.client",
        "serve the browser viewer and drive the arm",
        "telesdm.commands.client_config:ClientConfig",
    ),
    "operator": Command(
        "telesdm.commands.operator",
        "drive the arm headless (scripted operator or replay)",
        "OperatorConfig",
    ),
    "router": Command(
        "telesdm.server.router", "a Zenoh router for machines without zenohd", "RouterConfig"
    ),
    "intent": Command(
        "telesdm.commands.intent",
        "run the live intention service",
        "telesdm.intent.config:IntentConfig",
    ),
    "localise": Command(
        "telesdm.commands.localise",
        "the mobile base's room localiser (Ch. 8)",
        "telesdm.server.mobile_config:LocaliseConfig",
    ),
    "watch": Command(
        "telesdm.commands.watch", "follow the live estimates of a robot", "WatchConfig"
    ),
    "record": Command(
        "telesdm.commands.record", "record the demonstration data set", "RecordConfig"
    ),
    "eval memory": Command(
        "telesdm.experiments.eval_memory",
        "the thesis' SDM experiments (Tables 5.2, 5.3)",
        "EvalMemoryConfig",
    ),
    "eval intention": Command(
        "telesdm.experiments.eval_intention",
        "Experiments A-E and baselines (Ch. 7)",
        "EvalIntentionConfig",
    ),
    "eval localisation": Command(
        "telesdm.experiments.eval_localisation",
        "crossmodal room localisation and baselines (Ch. 8, Fig. 8.6)",
        "EvalLocalisationConfig",
    ),
    "eval navigation": Command(
        "telesdm.experiments.eval_navigation",
        "view-sequence navigation and Tables 6.1, 6.2 (Ch. 6)",
        "EvalNavigationConfig",
    ),
    "bench": Command(
        "telesdm.commands.bench", "run a benchmark script from benchmarks/", "BenchConfig"
    ),
    "demo": Command(
        "telesdm.commands.demo",
        "the whole system in one command",
        "telesdm.commands.demo_config:DemoConfig",
    ),
}

LOG_FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"


class _Entry:
    """A subcommand's ``main``, imported when it is called (not when the line is parsed)."""

    def __init__(self, module: str, name: str) -> None:
        self.module, self.name = module, name

    def __call__(self, cfg: Any) -> Any:
        return getattr(importlib.import_module(self.module), self.name)(cfg)


def _load(cmd: Command) -> tuple[type, Any]:
    """The subcommand's config class (imported) and its ``main`` (imported when called)."""
    module, _, name = cmd.config.rpartition(":")
    cfg_cls = getattr(importlib.import_module(module or cmd.module), name)
    return cfg_cls, _Entry(cmd.module, cmd.entry)


def _docstring(module: str) -> str:
    """A module's docstring, read from its source without importing it."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        return ""
    return ast.get_docstring(ast.parse(Path(spec.origin).read_text())) or ""


_ROLE = re.compile(r":[a-z]+:`(~?)([^`]+)`")  # :class:`~a.B`, :mod:`a.b`
_LITERAL = re.compile(r"``([^`]+)``")


def plain(text: str) -> str:
    """``text`` without reST markup, as a terminal shows it: roles and literals become their
    text (``~`` keeps the last name only), a literal block's ``::`` one colon.

    Example:
        >>> plain("the ``[intent]`` table of :class:`~telesdm.intent.config.IntentConfig`::")
        'the [intent] table of IntentConfig:'
    """
    text = _ROLE.sub(lambda m: m[2].rsplit(".", 1)[-1] if m[1] else m[2], text)
    text = _LITERAL.sub(r"\1", text)
    return re.sub(r"(?m)::$", ":", text)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config", metavar="FILE", help="TOML file with settings (flags override it)"
    )
    parser.add_argument(
        "--log-level",
        default="INFO",
        choices=["DEBUG", "INFO", "WARNING", "ERROR"],
        help="logging level (default: INFO)",
    )


def _parser_for(name: str, cmd: Command, prog: str) -> tuple[argparse.ArgumentParser, type, Any]:
    cfg_cls, entry = _load(cmd)
    doc = plain((_docstring(cmd.module) or cmd.help).strip())
    parser = argparse.ArgumentParser(
        prog=f"{prog} {name}",
        description=doc,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,
    )
    _common(parser)
    add_arguments(parser, cfg_cls)
    _endpoint_help(parser, name)
    for action in parser._actions:
        if action.help and action.help is not argparse.SUPPRESS:
            action.help = plain(action.help)
    return parser, cfg_cls, entry


_DEFAULT_SIDE = {
    "server": "listen",
    "demo": "listen",
    "client": "connect",
    "operator": "connect",
    "intent": "connect",
    "localise": "connect",
    "watch": "connect",
}
"""The side on which a bus subcommand uses ``tcp/127.0.0.1:7447`` when given no endpoint and
no Zenoh file (:meth:`telesdm.protocol.bus.BusConfig.or_default`)."""


def _endpoint_help(parser: argparse.ArgumentParser, name: str) -> None:
    """Say in ``--connect``/``--listen``'s help what the subcommand does without them (the
    shared :class:`~telesdm.protocol.bus.BusConfig` cannot: ``server`` listens, ``client``
    connects)."""
    side = _DEFAULT_SIDE.get(name)
    if side is None:
        return

    for action in parser._actions:
        if action.dest not in ("connect", "listen"):
            continue
        verb = "connect to" if action.dest == "connect" else "listen on"
        if action.dest == side:
            other = "listen" if side == "connect" else "connect"
            default = (
                f"{verb} {DEFAULT_ENDPOINT} when neither --{other} nor --zenoh-config is given"
            )
        else:
            default = "none"
        what = f"Zenoh endpoints to {verb}"
        if name == "demo" and action.dest == "connect":
            what += (
                ": join an existing bus (one without a robot server for --robot: the demo "
                "embeds its own, and refuses to start next to another)"
            )
        action.help = f"{what} (default: {default})"


def _top_parser(prog: str) -> argparse.ArgumentParser:
    width = max(len(name) for name in COMMANDS) + 1
    lines = [f"  {name:<{width}} {cmd.help}" for name, cmd in COMMANDS.items()]
    parser = argparse.ArgumentParser(
        prog=prog,
        description="telesdm: teleoperation with intention detection by sparse distributed memories.",
        epilog="subcommands:\n"
        + "\n".join(lines)
        + f"\n\nRun '{prog} <subcommand> --help' for its flags.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"telesdm {__version__}")
    parser.add_argument("subcommand", nargs="?", help=argparse.SUPPRESS)
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM: the process was asked to stop (``docker stop``, systemd, a supervisor)."""


def _terminate(signum: int, frame: object) -> None:
    raise _Terminated


def _check_tables(data: dict[str, Any]) -> None:
    """Refuse a top-level key of a ``--config`` file that no subcommand reads (a typo such as
    ``[sever]`` would otherwise be ignored and the defaults used). One file may hold the tables
    of several subcommands (``[server]``, ``[intent]``, ``[eval.memory]``) and ``[bus]``."""
    known: dict[str, set[str]] = {"bus": set()}
    for name in COMMANDS:
        head, *rest = name.split()
        known.setdefault(head, set()).update(rest)
    for key, value in data.items():
        if key not in known:
            have = ", ".join(f"[{k}]" for k in sorted(known))
            raise ConfigError("config", key, f"no subcommand reads this table; have {have}")
        subs = known[key]
        if subs:  # [eval.memory], [eval.intention]: nothing else under [eval]
            if not isinstance(value, dict):
                raise ConfigError("config", key, f"expected tables [{key}.<experiment>]")
            for sub in value:
                if sub not in subs:
                    have = ", ".join(f"[{key}.{k}]" for k in sorted(subs))
                    raise ConfigError(
                        "config", f"{key}.{sub}", f"no subcommand reads this table; have {have}"
                    )


def _section(data: dict[str, Any], name: str, cfg_cls: type) -> dict[str, Any]:
    section: dict[str, Any] = data
    for part in name.split():
        section = section.get(part, {})
    section = dict(section)
    names = {f.name for f in dataclasses.fields(cfg_cls)}
    if "bus" in names and "bus" in data and "bus" not in section:
        section["bus"] = data["bus"]
    return section


def parse(argv: Sequence[str]) -> tuple[str, Any, Any, argparse.Namespace]:
    """Parse a command line into ``(subcommand, config, main, args)`` without running anything.

    Exits (as argparse does) on ``--help`` and on errors. Used by :func:`main` and by the tests
    that check the deployment files' command lines.
    """
    argv = list(argv)
    passthrough: list[str] = []
    if "--" in argv:  # what follows "--" is for the subcommand's own ``args`` field
        cut = argv.index("--")
        argv, passthrough = argv[:cut], argv[cut + 1 :]
    prog = "telesdm"
    name = argv[0] if argv and not argv[0].startswith("-") else None
    if name == "eval" and len(argv) > 1 and not argv[1].startswith("-"):
        name, argv = f"eval {argv[1]}", argv[1:]
    if name == "eval":
        choices = " | ".join(n for n in COMMANDS if n.startswith("eval "))
        _top_parser(prog).error(f"eval needs an experiment: {choices}")
    if name is None or name not in COMMANDS:
        top = _top_parser(prog)
        if name is None:
            top.parse_args(argv)
            top.print_help()
            raise SystemExit(0 if not argv else 2)
        top.error(f"unknown subcommand {name!r}; choose from {', '.join(COMMANDS)}")
    cmd = COMMANDS[name]
    parser, cfg_cls, entry = _parser_for(name, cmd, prog)
    args = parser.parse_args(argv[1:])
    if passthrough:
        if "args" not in {f.name for f in dataclasses.fields(cfg_cls)}:
            parser.error(f"unexpected arguments after --: {' '.join(passthrough)}")
        args.args = [*getattr(args, "args", []), *passthrough]
    try:
        data = load_toml(args.config) if args.config else {}
        _check_tables(data)
        cfg: Any = build(cfg_cls, args, _section(data, name, cfg_cls))
    except TelesdmError as exc:
        parser.error(str(exc))
    return name, cfg, entry, args


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``telesdm`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        _name, cfg, entry, args = parse(argv)
    except SystemExit as exc:
        return int(exc.code or 0) if isinstance(exc.code, int | None) else 2
    except ImportError as exc:
        print(f"telesdm: cannot load a component: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(level=args.log_level, format=LOG_FORMAT)
    log = logging.getLogger("telesdm")
    signal.signal(signal.SIGTERM, _terminate)
    try:
        return int(entry(cfg) or 0)
    except _Terminated:  # asked to stop, and stopped cleanly: success
        log.info("terminated; shut down cleanly")
        return 0
    except KeyboardInterrupt:  # Ctrl-C: the shell's convention
        log.info("interrupted; shut down cleanly")
        return 130
    except TelesdmError as exc:
        log.error("%s", exc)
        return 1
    except RuntimeError as exc:
        # The stop's exception can land inside ``threading.Condition.wait`` between its lock
        # release and its ``try`` (a CPython hazard of exceptions raised from signal handlers);
        # the lock error that follows is still that stop, and the shutdown ran.
        stop = exc.__context__
        if not isinstance(stop, KeyboardInterrupt):
            raise
        log.info(
            "%s; shut down cleanly",
            "terminated" if isinstance(stop, _Terminated) else "interrupted",
        )
        return 0 if isinstance(stop, _Terminated) else 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
