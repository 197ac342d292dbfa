"""The typed configuration layer and the CLI shell: precedence, errors, help, shared flags."""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from telesdm.cli import COMMANDS, _load, main, parse
from telesdm.config import add_arguments, build, from_dict, load_toml
from telesdm.errors import ConfigError
from telesdm.server.bus import BusConfig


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
