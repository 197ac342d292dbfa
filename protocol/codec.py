"""The msgpack codec of the wire contract: message header, field codecs, strict decoding.

Import its names from :mod:`telesdm.protocol`. A message is a msgpack map: the header
(``v t r s ns``), then its fields; float arrays travel as little-endian float32 bytes
(:func:`f32`). :func:`decode` refuses anything malformed with a :class:`ProtocolError` whose
``reason`` is one of :data:`DECODE_REASONS`. Message classes join with :func:`register`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import msgpack
import numpy as np

from telesdm.errors import TelesdmError

__all__ = [
    "DECODE_REASONS",
    "MAX_COMMAND_BYTES",
    "MAX_MESSAGE_BYTES",
    "PROTOCOL_VERSION",
    "Message",
    "ProtocolError",
    "decode",
    "encode",
    "f32",
    "register",
]

PROTOCOL_VERSION = 2
"""Bumped on any change a peer must know about. Decoders refuse other versions. 2: the lease's
key is agreed by Diffie-Hellman and tags the holder's messages (no token on the wire)."""

MAX_MESSAGE_BYTES = 1 << 20
"""Largest payload any decoder accepts (1 MiB; the info reply with its URDF is the largest)."""

MAX_COMMAND_BYTES = 512
"""Largest command payload the server looks at (a command is about 70 bytes plus its client
id): anything larger is refused before any other work."""

DECODE_REASONS: tuple[str, ...] = (
    "too_large",
    "not_msgpack",
    "bad_header",
    "bad_version",
    "unknown_type",
    "wrong_type",
    "missing_field",
    "unknown_field",
    "bad_field",
    "bad_shape",
    "not_finite",
)
"""Every ``ProtocolError.reason`` :func:`decode` can raise (see ``docs/protocol.md``)."""


class ProtocolError(TelesdmError, ValueError):
    """A payload that does not follow the wire contract.

    Attributes:
        reason: A short machine-readable cause (``"too_large"``, ``"bad_version"``, ``"not_finite"``, ...).
        raw_size: The payload's size in bytes.
        detail: Human-readable detail, e.g. the offending field.
    """

    def __init__(self, reason: str, raw_size: int, detail: str = "") -> None:
        super().__init__(
            f"{reason}: {detail} ({raw_size} bytes)" if detail else f"{reason} ({raw_size} bytes)"
        )
        self.reason = reason
        self.raw_size = raw_size
        self.detail = detail


# --------------------------------------------------------------------------------------------
# Field codecs


_F32 = np.dtype("<f4")


def _pack_array(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=_F32).tobytes()


class _Vec:
    """A float32 vector field of fixed (or, with ``n=None``, any) length, sent as raw bytes."""

    def __init__(self, n: int | None, finite: bool = True) -> None:
        self.n = n
        self.finite = finite


def f32(n: int | None) -> dict[str, Any]:
    """Field metadata of a float32 vector of length ``n`` (``None``: any length)."""
    return {"codec": _Vec(n)}


# --------------------------------------------------------------------------------------------
# Messages: the header and the registry of types


@dataclass(kw_only=True)
class Message:
    """Common header of every message."""

    TYPE: ClassVar[str] = ""
    robot: str
    seq: int
    stamp_ns: int


_TYPES: dict[str, type[Message]] = {}


def register(*classes: type[Message]) -> dict[str, type[Message]]:
    """Make message classes decodable by their ``TYPE``; returns ``{TYPE: class}`` of them.

    Raises:
        ValueError: If a ``TYPE`` is empty or already taken by another class.
    """
    for cls in classes:
        taken = _TYPES.get(cls.TYPE)
        if not cls.TYPE or (taken is not None and taken is not cls):
            raise ValueError(f"message type {cls.TYPE!r} of {cls.__name__} is empty or taken")
        _TYPES[cls.TYPE] = cls
    return {cls.TYPE: cls for cls in classes}


_HEADER = {"robot": "r", "seq": "s", "stamp_ns": "ns"}

# --------------------------------------------------------------------------------------------
# Codec

M = TypeVar("M", bound=Message)


@dataclass(frozen=True)
class _FieldSpec:
    """How one message field travels: its wire key, its codec and its type check."""

    name: str
    key: str
    codec: _Vec | None
    required: bool
    tname: str


_SPECS: dict[str, tuple[tuple[_FieldSpec, ...], frozenset[str]]] = {}


def _specs(cls: type[Message]) -> tuple[tuple[_FieldSpec, ...], frozenset[str]]:
    """The field specs of a message class and the set of keys it may carry (computed once)."""
    cached = _SPECS.get(cls.TYPE)
    if cached is not None:
        return cached
    specs = []
    for f in dataclasses.fields(cls):
        tname = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        key = _HEADER.get(f.name, f.name)
        specs.append(_FieldSpec(f.name, key, f.metadata.get("codec"), required, tname))
    result = (tuple(specs), frozenset({"v", "t", *(sp.key for sp in specs)}))
    _SPECS[cls.TYPE] = result
    return result


def encode(msg: Message) -> bytes:
    """Encode a message to msgpack bytes (header keys ``v t r s ns``, then its fields)."""
    out: dict[str, Any] = {"v": PROTOCOL_VERSION, "t": msg.TYPE}
    for sp in _specs(type(msg))[0]:
        value = getattr(msg, sp.name)
        out[sp.key] = _pack_array(value) if sp.codec is not None else value
    return msgpack.packb(out, use_bin_type=True)


_SCALAR_CHECK: dict[Any, Callable[[Any], bool]] = {
    int: lambda v: isinstance(v, int) and not isinstance(v, bool),
    float: lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    str: lambda v: isinstance(v, str),
    bytes: lambda v: isinstance(v, bytes),
    bool: lambda v: isinstance(v, bool),
    "list[str]": lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v),
    "dict[str, int]": lambda v: (
        isinstance(v, dict)
        and all(
            isinstance(k, str) and isinstance(x, int) and not isinstance(x, bool)
            for k, x in v.items()
        )
    ),
    "dict[str, float]": lambda v: (
        isinstance(v, dict)
        and all(
            isinstance(k, str) and isinstance(x, int | float) and not isinstance(x, bool)
            for k, x in v.items()
        )
    ),
    "dict[str, Any]": lambda v: isinstance(v, dict),
}
_TYPE_NAMES = {"int": int, "float": float, "str": str, "bytes": bytes, "bool": bool}


def _check_scalar(sp: _FieldSpec, value: Any, size: int) -> Any:
    tname = sp.tname
    check = _SCALAR_CHECK.get(_TYPE_NAMES.get(tname, tname))
    if check is None or not check(value):
        raise ProtocolError(
            "bad_field", size, f"{sp.name}: expected {tname}, got {type(value).__name__}"
        )
    if tname == "float":
        if not math.isfinite(value):
            raise ProtocolError("not_finite", size, f"{sp.name}={value}")
        return float(value)
    if tname == "dict[str, float]" and not all(math.isfinite(x) for x in value.values()):
        raise ProtocolError("not_finite", size, sp.name)
    return value


def _check_array(name: str, codec: _Vec, value: Any, size: int) -> np.ndarray:
    if not isinstance(value, bytes):
        raise ProtocolError(
            "bad_field", size, f"{name}: expected float32 bytes, got {type(value).__name__}"
        )
    if len(value) % 4:
        raise ProtocolError("bad_shape", size, f"{name}: {len(value)} bytes is not a float32 array")
    arr = np.frombuffer(value, dtype=_F32)
    if codec.n is not None and arr.shape[0] != codec.n:
        raise ProtocolError(
            "bad_shape", size, f"{name}: expected {codec.n} values, got {arr.shape[0]}"
        )
    if codec.finite and not np.isfinite(arr).all():
        raise ProtocolError("not_finite", size, f"{name} has NaN or inf")
    return arr.astype(np.float64)


def decode(payload: bytes | bytearray | memoryview, expected: type[M] | None = None) -> M:
    """Decode and validate one message.

    Args:
        payload: The raw bytes received.
        expected: If given, the message must be of this type.

    Returns:
        The message; float arrays come back as float64 numpy arrays.

    Raises:
        ProtocolError: With ``reason`` one of ``too_large``, ``not_msgpack``, ``bad_header``,
            ``bad_version``, ``unknown_type``, ``wrong_type``, ``missing_field``,
            ``unknown_field``, ``bad_field``, ``bad_shape``, ``not_finite``.
    """
    size = len(payload)
    if size > MAX_MESSAGE_BYTES:
        raise ProtocolError("too_large", size, f"limit {MAX_MESSAGE_BYTES}")
    try:
        raw = msgpack.unpackb(
            bytes(payload), raw=False, strict_map_key=True, max_bin_len=MAX_MESSAGE_BYTES
        )
    except Exception as exc:  # msgpack raises several unrelated exception types
        raise ProtocolError("not_msgpack", size, type(exc).__name__) from exc
    if not isinstance(raw, dict):
        raise ProtocolError("bad_header", size, "not a map")
    version = raw.get("v")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(
            "bad_version", size, f"version {version!r}, expected {PROTOCOL_VERSION}"
        )
    mtype = raw.get("t")
    cls = _TYPES.get(mtype) if isinstance(mtype, str) else None
    if cls is None:
        raise ProtocolError("unknown_type", size, f"type {raw.get('t')!r}")
    if expected is not None and cls is not expected:
        raise ProtocolError("wrong_type", size, f"got {cls.TYPE!r}, expected {expected.TYPE!r}")
    kwargs: dict[str, Any] = {}
    specs, known = _specs(cls)
    for sp in specs:
        if sp.key not in raw:
            if sp.required:
                raise ProtocolError("missing_field", size, sp.name)
            continue
        value = raw[sp.key]
        kwargs[sp.name] = (
            _check_array(sp.name, sp.codec, value, size)
            if sp.codec is not None
            else _check_scalar(sp, value, size)
        )
    extra = raw.keys() - known
    if extra:
        raise ProtocolError("unknown_field", size, ", ".join(sorted(map(str, extra))))
    if kwargs["seq"] < 0:
        raise ProtocolError("bad_field", size, "seq must be >= 0")
    return cls(**kwargs)  # type: ignore[return-value]
