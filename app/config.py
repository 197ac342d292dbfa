"""Typed configuration: frozen dataclasses, loaded from TOML, overridden from the command line.

Settings are ``@dataclass(frozen=True, kw_only=True)`` classes whose fields carry unit suffixes
(``rate_hz``, ``timeout_ms``) and a ``help`` in their metadata. :func:`add_arguments` turns one
into flags, :func:`build` back into an instance: *default < TOML table < flag*. A nested
dataclass is flattened (``--bus-connect``) unless it sets ``__cli_flat__ = True`` (the shared
Zenoh flags keep their names); ``--help`` shows a flag's unit as its meta-variable.
"""

from __future__ import annotations

import argparse
import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

from telesdm.errors import ConfigError

T = TypeVar("T")

__all__ = ["add_arguments", "build", "from_dict", "load_toml"]


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, raising :class:`ConfigError` with the path on a syntax error."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError as exc:
        raise ConfigError("config", str(path), "file not found") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", str(path), f"invalid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError("config", str(path), f"not a UTF-8 text file: {exc.reason}") from exc
    except OSError as exc:  # a directory, no permission, ...
        raise ConfigError("config", str(path), (exc.strerror or str(exc)).lower()) from exc


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return tp, False


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_arguments(parser: argparse.ArgumentParser, cls: type, prefix: str = "") -> None:
    """Add one flag per field of dataclass ``cls`` to ``parser``.

    Flags default to ``argparse.SUPPRESS`` so that only what the user typed overrides the file.
    """
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        tp, _ = _unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            sub_prefix = prefix if getattr(tp, "__cli_flat__", False) else f"{prefix}{f.name}_"
            add_arguments(parser, tp, sub_prefix)  # type: ignore[arg-type]
            continue
        if f.metadata.get("cli", True) is False:
            continue
        dest = f"{prefix}{f.name}"
        flag = _flag(f.metadata.get("flag", dest))
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        help_text = _help_with_default(f.metadata.get("help", ""), default)
        kwargs: dict[str, Any] = {"dest": dest, "default": argparse.SUPPRESS, "help": help_text}
        origin = get_origin(tp)
        if tp is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, **kwargs)
        elif origin is Literal:
            parser.add_argument(flag, choices=[str(a) for a in get_args(tp)], **kwargs)
        elif origin is tuple:
            (item, *_rest) = get_args(tp)
            metavar = f.metadata.get("metavar") or _unit_metavar(f.name) or "VALUE"
            parser.add_argument(flag, nargs="*", type=item, metavar=metavar, **kwargs)
        else:
            conv = tp if tp in (int, float, str) else (Path if tp is Path else str)
            metavar = f.metadata.get("metavar") or _metavar(f.name, tp)
            parser.add_argument(flag, type=conv, metavar=metavar, **kwargs)


# Unit chunks of field-name suffixes (``rate_hz``, ``accel_rad_s2``, ``gain_n_per_m``).
_UNITS = frozenset(
    {"hz", "khz", "s", "s2", "ms", "us", "m", "mm", "cm", "m2", "rad", "deg", "n", "kg"}
    | {"bits", "bytes", "kb", "mb", "gb", "px"}
)
_TIME_UNITS = frozenset({"s", "s2", "ms", "us"})


def _unit_metavar(name: str) -> str | None:
    """The unit that a field name ends with, as a meta-variable; ``None`` if it has none.

    The trailing unit chunks of ``name`` (at least one chunk is left for the quantity) are
    written as a unit: ``rate_hz`` -> ``HZ``, ``gain_n_per_m`` -> ``N/M``,
    ``damping_n_s_per_m`` -> ``N*S/M``, and, without ``per``, a length or angle followed by a
    time is a rate: ``accel_rad_s2`` -> ``RAD/S2``, ``speed_m_s`` -> ``M/S``.
    """
    chunks = name.split("_")
    start = len(chunks)
    while start > 1 and (chunks[start - 1] in _UNITS or chunks[start - 1] == "per"):
        start -= 1
    while start < len(chunks) and chunks[start] == "per":  # "n_per_task": "per" ends no unit
        start += 1
    unit = chunks[start:]
    if not unit or unit[-1] == "per":
        return None
    if "per" not in unit and len(unit) == 2 and unit[1] in _TIME_UNITS:
        return f"{unit[0]}/{unit[1]}".upper()
    num, _, den = "_".join(unit).partition("_per_")
    text = "*".join(num.split("_")) + (f"/{'*'.join(den.split('_'))}" if den else "")
    return text.upper()


def _metavar(name: str, tp: Any) -> str:
    """A flag's meta-variable: its unit (``HZ``), else ``PATH``, ``N`` (integers) or the name."""
    unit = _unit_metavar(name)
    if unit:
        return unit
    if tp is Path:
        return "PATH"
    if tp is int:
        return "N"
    return name.upper()


def _show(value: Any) -> str:
    """A default as it would be typed on the command line (``10``, ``a b``, ``none``)."""
    if value is None:
        return "none"
    if isinstance(value, tuple | list):
        return " ".join(_show(v) for v in value) if value else "none"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, str):
        return value if value else '""'
    return str(value)


def _help_with_default(help_text: str, default: Any) -> str:
    """``help_text`` plus ``(default: …)``, unless the text already says what the default is."""
    if "default" in help_text.lower():
        return help_text
    shown = _show(default).replace("%", "%%")  # argparse %-formats help strings
    return f"{help_text} (default: {shown})" if help_text else f"default: {shown}"


def _coerce(field_name: str, tp: Any, value: Any) -> Any:
    inner, optional = _unwrap_optional(tp)
    if value is None:
        if optional:
            return None
        raise ConfigError(field_name, value, "may not be empty")
    if dataclasses.is_dataclass(inner):
        if isinstance(value, inner):  # type: ignore[arg-type]
            return value
        if not isinstance(value, dict):
            raise ConfigError(field_name, value, f"expected a table for {inner.__name__}")  # type: ignore[union-attr]
        return from_dict(inner, value, prefix=f"{field_name}.")  # type: ignore[arg-type]
    origin = get_origin(inner)
    if origin is Literal:
        choices = get_args(inner)
        if value not in choices:
            raise ConfigError(field_name, value, f"expected one of {list(choices)}")
        return value
    if origin is tuple:
        if isinstance(value, str):
            value = [value]
        (item, *_rest) = get_args(inner)
        return tuple(_coerce(field_name, item, v) for v in value)
    if inner is bool:
        if not isinstance(value, bool):
            raise ConfigError(field_name, value, "expected true or false")
        return value
    if inner in (int, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            try:
                value = inner(value)
            except (TypeError, ValueError) as exc:
                raise ConfigError(
                    field_name, value, f"expected a number ({inner.__name__})"
                ) from exc
        if inner is int and isinstance(value, float) and not value.is_integer():
            raise ConfigError(field_name, value, "expected an integer")
        return inner(value)
    if inner is Path:
        return Path(value)
    if inner is str:
        return str(value)
    return value


def from_dict(cls: type[T], data: dict[str, Any], prefix: str = "") -> T:
    """Build dataclass ``cls`` from a (TOML) mapping, naming unknown or invalid keys."""
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = set(data) - names
    if unknown:
        raise ConfigError(
            f"{prefix}{sorted(unknown)[0]}", data[sorted(unknown)[0]], "unknown setting"
        )
    kwargs = {k: _coerce(f"{prefix}{k}", hints[k], v) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if prefix and not exc.field.startswith(prefix):
            raise ConfigError(f"{prefix}{exc.field}", exc.value, exc.reason) from exc
        raise
    except TypeError as exc:
        raise ConfigError(prefix.rstrip(".") or cls.__name__, data, str(exc)) from exc


def _collect(cls: type, ns: dict[str, Any], prefix: str, base: dict[str, Any]) -> dict[str, Any]:
    """Merge command-line values (flattened names) over ``base`` (nested mapping)."""
    hints = _hints(cls)
    out = dict(base)
    for f in dataclasses.fields(cls):
        tp, _ = _unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            sub_prefix = prefix if getattr(tp, "__cli_flat__", False) else f"{prefix}{f.name}_"
            sub_base = out.get(f.name, {})
            if dataclasses.is_dataclass(sub_base):
                sub_base = dataclasses.asdict(sub_base)  # type: ignore[arg-type]
            merged = _collect(tp, ns, sub_prefix, sub_base)  # type: ignore[arg-type]
            if merged:
                out[f.name] = merged
        elif f"{prefix}{f.name}" in ns:
            out[f.name] = ns[f"{prefix}{f.name}"]
    return out


def build(cls: type[T], args: argparse.Namespace, section: dict[str, Any] | None = None) -> T:
    """Build ``cls`` from a TOML ``section`` with the parsed command line ``args`` on top."""
    merged = _collect(cls, vars(args), "", section or {})
    return from_dict(cls, merged)
