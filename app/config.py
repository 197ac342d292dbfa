"""Typed configuration: frozen dataclasses, loaded from TOML, overridden from the command line.

Every component describes its settings as a ``@dataclass(frozen=True, kw_only=True)`` whose
fields carry unit suffixes (``rate_hz``, ``timeout_ms``) and a ``help`` string in their metadata::

    @dataclass(frozen=True, kw_only=True)
    class ServerConfig:
        rate_hz: float = field(default=100.0, metadata={"help": "state publish rate"})

The CLI turns such a class into flags (:func:`add_arguments`) and back into an instance
(:func:`build`), with the precedence *dataclass default < TOML file < command line*. A field
whose type is itself a dataclass is flattened (``--bus-connect``) unless the dataclass declares
``__cli_flat__ = True``, in which case its flags keep their own names (the shared Zenoh flags).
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
        help_text = f.metadata.get("help", "")
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        help_text = f"{help_text} (default: {default!r})" if help_text else f"default: {default!r}"
        kwargs: dict[str, Any] = {"dest": dest, "default": argparse.SUPPRESS, "help": help_text}
        origin = get_origin(tp)
        if tp is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, **kwargs)
        elif origin is Literal:
            parser.add_argument(flag, choices=[str(a) for a in get_args(tp)], **kwargs)
        elif origin is tuple:
            (item, *_rest) = get_args(tp)
            parser.add_argument(flag, nargs="*", type=item, metavar="VALUE", **kwargs)
        else:
            conv = tp if tp in (int, float, str) else (Path if tp is Path else str)
            parser.add_argument(flag, type=conv, metavar=f.name.split("_")[-1].upper(), **kwargs)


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
