"""The typed configuration layer and the CLI shell: precedence, errors, help, shared flags."""

from __future__ import annotations

import argparse
import dataclasses
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from telesdm.cli import COMMANDS, _load, _parser_for, main, parse, plain
from telesdm.config import _UNITS, add_arguments, build, from_dict, load_toml
from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig


@dataclass(frozen=True, kw_only=True)
class _Cfg:
    bus: BusConfig = field(default_factory=BusConfig)
    rate_hz: float = field(default=100.0, metadata={"help": "rate"})
    steps: int = 3
    name: str = "x"
    fast: bool = False
    kind: Literal["a", "b"] = "a"
    out: Path | None = None
    tags: tuple[str, ...] = ()


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser, _Cfg)
    return parser.parse_args(argv)


def test_defaults_file_then_flags_precedence() -> None:
    section = {"rate_hz": 50, "steps": 7, "bus": {"robot": "arm2", "connect": ["tcp/127.0.0.1:1"]}}
    cfg = build(_Cfg, _parse(["--steps", "9", "--listen", "tcp/127.0.0.1:2"]), section)
    assert cfg.rate_hz == 50.0  # from the file
    assert cfg.steps == 9  # the flag beats the file
    assert cfg.name == "x"  # the default
    assert cfg.bus.robot == "arm2"
    assert cfg.bus.connect == ("tcp/127.0.0.1:1",)
    assert cfg.bus.listen == ("tcp/127.0.0.1:2",)


def test_types_are_coerced_and_checked() -> None:
    cfg = build(_Cfg, _parse(["--fast", "--kind", "b", "--out", "f.txt", "--tags", "p", "q"]))
    assert (
        cfg.fast is True and cfg.kind == "b" and cfg.out == Path("f.txt") and cfg.tags == ("p", "q")
    )
    with pytest.raises(ConfigError, match="steps"):
        from_dict(_Cfg, {"steps": 1.5})
    with pytest.raises(ConfigError, match="kind"):
        from_dict(_Cfg, {"kind": "c"})
    with pytest.raises(ConfigError, match="unknown setting"):
        from_dict(_Cfg, {"rate": 1})
    with pytest.raises(ConfigError, match=r"bus\.robot"):
        from_dict(_Cfg, {"bus": {"robot": "a/b"}})


def test_bad_toml_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[server\nrate_hz = 1")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_toml(bad)
    with pytest.raises(ConfigError, match="not found"):
        load_toml(tmp_path / "missing.toml")


def test_bus_config_rejects_bad_endpoints() -> None:
    with pytest.raises(ConfigError, match="connect"):
        BusConfig(connect=("localhost",))


def test_top_level_help_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out


def test_unknown_subcommand_is_an_error() -> None:
    assert main(["frobnicate"]) == 2


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_subcommand_has_help_with_shared_flags(name: str) -> None:
    argv = [*name.split(), "--help"]
    proc = subprocess.run(
        [sys.executable, "-m", "telesdm", *argv], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert "--config" in proc.stdout and "--log-level" in proc.stdout
    cfg_cls, _ = _load(COMMANDS[name])
    if "bus" in {f.name for f in dataclasses.fields(cfg_cls)}:
        for flag in ("--connect", "--listen", "--zenoh-config", "--robot"):
            assert flag in proc.stdout, (name, flag)


def test_bench_names_missing_script(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--name", "nope", "--dir", str(tmp_path)]) == 1


def test_bench_forwards_flags_after_double_dash() -> None:
    name, cfg, _entry, _args = parse(["bench", "--name", "ik", "--", "--n", "1000"])
    assert name == "bench" and cfg.name == "ik" and cfg.args == ("--n", "1000")
    with pytest.raises(SystemExit):
        parse(["server", "--", "--n", "3"])  # server takes no passthrough arguments


def test_eval_alone_names_the_experiments(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval"]) == 2
    err = capsys.readouterr().err
    assert "eval memory" in err and "eval intention" in err


@dataclass(frozen=True, kw_only=True)
class _Units:
    rate_hz: float = field(default=10.0, metadata={"help": "rate"})
    accel_rad_s2: float = field(default=2.0, metadata={"help": "acceleration"})
    gain_n_per_m: float = field(default=50.0, metadata={"help": "gain"})
    damping_n_s_per_m: float = field(default=1.0, metadata={"help": "damping"})
    q_home_rad: tuple[float, ...] = field(default=(0.0, 0.5), metadata={"help": "home"})
    runs_skilled: int = field(default=20, metadata={"help": "runs"})
    n_per_task: int = field(default=3, metadata={"help": "count"})
    save_stylus: Path | None = field(default=None, metadata={"help": "where"})
    out: Path = field(default=Path("reports/x"), metadata={"help": "folder (default: cache)"})
    speed_scale: float = field(default=0.3, metadata={"help": "share", "metavar": "SHARE"})


def _actions(cls: type) -> dict[str, argparse.Action]:
    parser = argparse.ArgumentParser()
    add_arguments(parser, cls)
    return {a.dest: a for a in parser._actions}


def test_metavars_are_units_else_kinds() -> None:
    metavars = {dest: a.metavar for dest, a in _actions(_Units).items() if dest != "help"}
    assert metavars == {
        "rate_hz": "HZ",
        "accel_rad_s2": "RAD/S2",
        "gain_n_per_m": "N/M",
        "damping_n_s_per_m": "N*S/M",
        "q_home_rad": "RAD",
        "runs_skilled": "N",
        "n_per_task": "N",
        "save_stylus": "PATH",
        "out": "PATH",
        "speed_scale": "SHARE",
    }


def test_defaults_are_shown_once_as_typed() -> None:
    helps = {dest: a.help for dest, a in _actions(_Units).items()}
    assert helps["out"] == "folder (default: cache)"  # the text already names it
    assert helps["rate_hz"] == "rate (default: 10)"
    assert helps["q_home_rad"] == "home (default: 0 0.5)"
    assert helps["save_stylus"] == "where (default: none)"
    plain = _actions(_Cfg)
    assert plain["out"].help == "default: none" and plain["name"].help == "default: x"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_flag_shows_its_default_once_and_a_readable_metavar(name: str) -> None:
    parser, _cls, _entry = _parser_for(name, COMMANDS[name], "telesdm")
    for action in parser._actions:
        text = action.help or ""
        assert text.lower().count("default") <= 1, (action.dest, text)
        assert "PosixPath" not in text and "(default: None)" not in text, (action.dest, text)
        if isinstance(action.metavar, str) and action.dest != "config":
            # a unit made of the field name's last chunks (HZ, RAD/S2), a kind (FRACTION: a
            # share in 0..1), or the name
            metavar = action.metavar.lower()
            chunks = re.split(r"[/*]", metavar)
            units = set(action.dest.split("_")) & _UNITS
            assert (
                metavar in {"path", "n", "value", "fraction", "endpoint", action.dest}
                or set(chunks) <= units
            ), (
                action.dest,
                action.metavar,
            )


def test_docs_name_the_subcommands_that_take_the_zenoh_flags() -> None:
    """README, docs/deployment.md and the CLI docstring list exactly the bus subcommands."""
    with_bus = {
        name
        for name, cmd in COMMANDS.items()
        if "bus" in {f.name for f in dataclasses.fields(_load(cmd)[0])}
    }
    root = Path(__file__).resolve().parents[2]
    pages = {
        "README.md": (root / "README.md").read_text(),
        "docs/deployment.md": (root / "docs" / "deployment.md").read_text(),
        "telesdm.cli": sys.modules["telesdm.cli"].__doc__ or "",
    }
    for page, text in pages.items():
        found = re.search(r"subcommands that join a bus\s*\(([^)]*)", text)
        assert found is not None, page
        listed = set(re.findall(r"`+([a-z]+)`+", found.group(1)))
        assert listed == with_bus, (page, listed)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--runs-skilled", "0", "--runs-unskilled", "0"], "nothing to record"),
        (["--tasks", "top_object", "nosuch"], "tasks='nosuch': unknown task"),
    ],
)
def test_record_refuses_an_empty_or_unknown_plan_before_starting(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "dataset"
    assert main(["record", "--out", str(out), "--no-progress", *argv]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # refused while parsing: no server started, nothing written


def _readme_commands() -> list[str]:
    """Every ``telesdm ...`` command line of README.md: in code blocks and in inline code."""
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", text, re.S)
    lines = [ln.split("#", 1)[0] for block in blocks for ln in block.splitlines()]
    inline = re.findall(r"`(telesdm [^`]+)`", re.sub(r"```.*?```", "", text, flags=re.S))
    commands = [ln.strip() for ln in [*lines, *inline] if ln.strip().startswith("telesdm ")]
    return [" ".join(c.split()) for c in commands]  # an inline command may wrap a line


@pytest.mark.parametrize("command", _readme_commands())
def test_readme_commands_parse(command: str) -> None:
    name, _cfg, _entry, _args = parse(command.split()[1:])
    assert name in COMMANDS


def test_bench_names_a_missing_optional_module(tmp_path: Path, monkeypatch) -> None:
    from telesdm.commands import bench

    (tmp_path / "bench_x.py").write_text("import pink\n")
    (tmp_path / "bench_y.py").write_text("import no_such_module_xyz\n")
    real = bench.importlib.util.find_spec
    monkeypatch.setitem(sys.modules, "pink", None)  # as if not installed: import fails
    with pytest.raises(ConfigError, match=r"needs pink: pip install 'telesdm\[bench\]'"):
        bench.main(bench.BenchConfig(name="x", dir=tmp_path))
    with pytest.raises(ConfigError, match="needs no_such_module_xyz: it is not installed"):
        bench.main(bench.BenchConfig(name="y", dir=tmp_path))
    monkeypatch.setattr(
        bench.importlib.util, "find_spec", lambda m, *a: None if m == "daqp" else real(m, *a)
    )
    (tmp_path / "bench_ik.py").write_text("raise AssertionError('ran')\n")
    with pytest.raises(ConfigError, match=r"needs (pink, )?daqp: pip install 'telesdm\[bench\]'"):
        bench.main(bench.BenchConfig(name="ik", dir=tmp_path))  # checked before it runs


def test_bench_scripts_import_their_siblings(tmp_path: Path) -> None:
    from telesdm.commands import bench

    (tmp_path / "bench_helper_mod.py").write_text("VALUE = 3\n")
    (tmp_path / "bench_z.py").write_text("from bench_helper_mod import VALUE\nassert VALUE == 3\n")
    assert bench.main(bench.BenchConfig(name="z", dir=tmp_path)) == 0
    assert str(tmp_path.resolve()) not in sys.path


@pytest.mark.parametrize(("stop", "code"), [("terminate", 0), ("interrupt", 130)])
def test_a_stop_that_breaks_a_lock_on_its_way_out_still_exits_cleanly(
    monkeypatch: pytest.MonkeyPatch, stop: str, code: int
) -> None:
    """A signal's exception landing inside ``Condition.wait`` surfaces as the lock's
    RuntimeError, with the stop as its context: still the stop's exit code."""
    import telesdm.cli as cli

    def entry(cfg: object) -> int:
        try:
            raise cli._Terminated if stop == "terminate" else KeyboardInterrupt
        except KeyboardInterrupt:
            raise RuntimeError("cannot release un-acquired lock") from None

    def broken(cfg: object) -> int:
        raise RuntimeError("a bug, not a stop")

    args = argparse.Namespace(log_level="INFO")
    monkeypatch.setattr(cli, "parse", lambda argv: ("server", None, entry, args))
    assert main(["server"]) == code
    monkeypatch.setattr(cli, "parse", lambda argv: ("server", None, broken, args))
    with pytest.raises(RuntimeError, match="a bug"):
        main(["server"])


# ------------------------------------------------------------------ help: plain text, and fast

HEAVY = {"numba", "pybullet", "pinocchio", "viser"}
"""What a subcommand's ``--help`` must not load (seconds of imports on a loaded machine)."""


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_is_plain_text(name: str) -> None:
    """No reST markup reaches the terminal: roles, double back-quotes, literal-block colons."""
    parser, _cls, _entry = _parser_for(name, COMMANDS[name], "telesdm")
    text = parser.format_help()
    for markup in ("``", ":class:", ":mod:", ":func:", ":meth:", ":attr:", ":data:"):
        assert markup not in text, (name, markup)
    assert not re.search(r"::\s*$", text, re.M), name


def test_plain_removes_roles_and_literals() -> None:
    assert plain("see :class:`~telesdm.protocol.bus.BusConfig` and ``Keys.intent``") == (
        "see BusConfig and Keys.intent"
    )
    assert plain(":mod:`telesdm.config` says::\n") == "telesdm.config says:\n"


@pytest.mark.parametrize("name", ["intent", "server", "watch", "demo", "router"])
def test_help_loads_none_of_the_heavy_parts(name: str) -> None:
    """The config dataclass comes from a light module and the command module (with its main)
    is imported only to run: ``--help`` loads neither the simulation nor the SDM kernels nor
    the viewer."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "telesdm", name, "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    loaded = {
        line.rsplit("|", 1)[-1].strip()
        for line in proc.stderr.splitlines()
        if line.startswith("import time:")
    }
    assert not loaded & HEAVY, sorted(loaded & HEAVY)
    assert f"telesdm.commands.{name}" not in loaded or name == "watch"  # watch's is light


def test_intent_help_returns_within_a_second_and_a_half() -> None:
    """``telesdm intent --help`` (the fastest of three runs, so a loaded machine's slowest
    moments do not count) within 1.5 s; about 0.2 s of CPU on the 2-core machine."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "telesdm", "intent", "--help"], capture_output=True, timeout=60
        )
        best = min(best, time.perf_counter() - t0)
        assert proc.returncode == 0
    assert best < 1.5, f"telesdm intent --help took {best:.2f} s"
