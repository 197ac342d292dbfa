"""Encoders from named, ranged fields to SDM vectors (Eq. 5.1, 5.2, 5.4; Table 5.1).

A state (Eq. 5.2) is a list of :class:`Field` s, each quantised into levels and coded in natural
binary, Gray or sum code, or written as its raw IEEE-754 / integer machine bits (``"ieee754"``,
the thesis' bitwise mode) (:class:`Encoder`), or scaled into a real vector for the arithmetic
mode (:class:`RealEncoder`). Out-of-range values are errors naming the field.

>>> enc = Encoder([Field("u", 0, 8, levels=9)], code="sum")
>>> "".join(map(str, enc.encode([3])))
'00000111'
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telesdm.memory.errors import FieldRangeError, MemoryInputError

__all__ = ["Code", "Encoder", "Field", "RealEncoder"]

Code = Literal["binary", "gray", "sum", "ieee754"]
RawType = Literal["float64", "float32", "uint32"]
_RAW_BITS = {"float64": 64, "float32": 32, "uint32": 32}


@dataclass(frozen=True)
class Field:
    """One named, ranged quantity of a state vector.

    Attributes:
        name: Field name (``"j1"``, ``"x"``, ``"seq_id"``).
        low: Lower bound of the declared range (units of the field: rad, m, ...).
        high: Upper bound (> low).
        levels: Number of quantisation levels (>= 2).
        raw: Machine type of the field in the ``"ieee754"`` code: ``"float64"`` (an 8-byte
            double, 64 bits), ``"float32"`` (32 bits) or ``"uint32"`` (a 4-byte unsigned
            integer, as ``seq_id`` and ``i`` of Eq. 5.2). Ignored by the other codes.
    """

    name: str
    low: float
    high: float
    levels: int = 256
    raw: RawType = "float64"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.low) and np.isfinite(self.high) and self.high > self.low):
            raise MemoryInputError(
                self.name, f"needs finite low < high, got [{self.low}, {self.high}]"
            )
        if self.levels < 2:
            raise MemoryInputError(self.name, f"needs levels >= 2, got {self.levels}")
        if self.raw not in _RAW_BITS:
            raise MemoryInputError(
                self.name, f"raw must be one of {list(_RAW_BITS)}, got {self.raw!r}"
            )

    def width(self, code: Code) -> int:
        """Number of bits of this field in ``code``."""
        if code == "sum":
            return self.levels - 1
        if code == "ieee754":
            return _RAW_BITS[self.raw]
        return max(1, int(np.ceil(np.log2(self.levels))))


def _as_rows(
    fields: Sequence[Field], values: ArrayLike | Mapping[str, float]
) -> NDArray[np.float64]:
    """Values as an (n, n_fields) float64 array, shape-checked (values unchecked)."""
    if isinstance(values, Mapping):
        missing = [f.name for f in fields if f.name not in values]
        if missing:
            raise MemoryInputError(missing[0], "missing from the values")
        return np.array([[values[f.name] for f in fields]], dtype=np.float64)
    arr = np.asarray(values, dtype=np.float64)
    arr = arr[None, :] if arr.ndim == 1 else arr
    if arr.ndim != 2 or arr.shape[1] != len(fields):
        raise MemoryInputError(
            "values", f"expected (..., {len(fields)}) values, got {np.shape(values)}"
        )
    return arr


def _check_values(
    fields: Sequence[Field], values: ArrayLike | Mapping[str, float]
) -> NDArray[np.float64]:
    """:func:`_as_rows`, and every value finite and within its field's declared range."""
    arr = _as_rows(fields, values)
    bad = ~np.isfinite(arr)
    if bad.any():
        row, k = np.argwhere(bad)[0]
        raise MemoryInputError(fields[k].name, f"not finite: {arr[row, k]}")
    low = np.array([f.low for f in fields])
    high = np.array([f.high for f in fields])
    eps = 1e-9 * (high - low)
    out = (arr < low - eps) | (arr > high + eps)
    if out.any():
        row, k = np.argwhere(out)[0]
        raise FieldRangeError(fields[k].name, float(arr[row, k]), fields[k].low, fields[k].high)
    return arr


class Encoder:
    """Fields to bits in natural binary, Gray or sum code, concatenated in field order.

    A value ``v`` of a field becomes the level ``u = round((v - low) / (high - low) * (levels-1))``
    in ``[a, b] = [0, levels - 1]``, written as ``"binary"`` (``ceil(log2(levels))`` bits, most
    significant first; the Hamming distance is not proportional to ``|u - u'|``), ``"gray"``
    (``u ^ (u >> 1)``, same width; successive values differ in one bit) or ``"sum"`` (the
    thermometer code of Eq. 5.4: ``b - a`` bits of which ``u - a`` are ones, right-aligned as in
    Table 5.1; the Hamming distance equals ``|u - u'|``).

    ``"ieee754"`` does not quantise: each value is written as the raw bits of its machine type
    (:attr:`Field.raw`), most significant first, as the thesis' bitwise mode stores Eq. 5.2
    (twelve 8-byte doubles and two 4-byte integers: 832 bits). The Hamming distance is then the
    number of differing machine bits: two doubles a hair apart differ in most of their low
    mantissa bits. Every double has raw bits (no range check, NaN included); ``"uint32"``
    fields must be integers within their declared range. ``decode`` is the exact inverse.

    Args:
        fields: The fields, in vector order; names must be unique.
        code: ``"binary"``, ``"gray"``, ``"sum"`` or ``"ieee754"``.
    """

    def __init__(self, fields: Sequence[Field], code: Code = "binary") -> None:
        names = [f.name for f in fields]
        if not fields or len(set(names)) != len(names):
            raise MemoryInputError("fields", f"need unique, non-empty field names, got {names}")
        if code not in ("binary", "gray", "sum", "ieee754"):
            raise MemoryInputError("code", f"must be binary, gray, sum or ieee754, got {code!r}")
        self.fields = tuple(fields)
        self.code: Code = code
        widths = [f.width(code) for f in fields]
        starts = np.concatenate([[0], np.cumsum(widths)])
        self.slices = {
            f.name: slice(int(starts[k]), int(starts[k + 1])) for k, f in enumerate(fields)
        }
        self.n_bits = int(starts[-1])

    @property
    def n_fields(self) -> int:
        return len(self.fields)

    def quantise(self, values: ArrayLike | Mapping[str, float]) -> NDArray[np.int64]:
        """Integer levels ``u`` of shape (n, n_fields) (range-checked, naming the field)."""
        self._not_raw("quantise")
        arr = _check_values(self.fields, values)
        low = np.array([f.low for f in self.fields])
        span = np.array([f.high - f.low for f in self.fields])
        top = np.array([f.levels - 1 for f in self.fields])
        return np.clip(np.rint((arr - low) / span * top), 0, top).astype(np.int64)

    def encode_many(self, values: ArrayLike) -> NDArray[np.uint8]:
        """Encode states of shape (n, n_fields) to bits of shape (n, n_bits), uint8."""
        if self.code == "ieee754":
            return self._encode_raw(values)
        u = self.quantise(values)
        out = np.zeros((len(u), self.n_bits), dtype=np.uint8)
        for k, f in enumerate(self.fields):
            sl = self.slices[f.name]
            width = sl.stop - sl.start
            col = u[:, k]
            if self.code == "sum":  # ones right-aligned (Table 5.1): bit p set iff p >= width - u
                out[:, sl] = np.arange(width)[None, :] >= (width - col)[:, None]
            else:
                code = col ^ (col >> 1) if self.code == "gray" else col
                shifts = np.arange(width - 1, -1, -1)  # most significant bit first
                out[:, sl] = (code[:, None] >> shifts[None, :]) & 1
        return out

    def encode(self, values: ArrayLike | Mapping[str, float]) -> NDArray[np.uint8]:
        """Encode one state (n_fields,) or a mapping name -> value to bits (n_bits,)."""
        if self.code == "ieee754":
            return self._encode_raw(values)[0]
        return self.encode_many(_as_rows(self.fields, values))[0]

    def _not_raw(self, what: str) -> None:
        if self.code == "ieee754":
            raise MemoryInputError("code", f"the ieee754 code has no levels: {what} needs another")

    def _encode_raw(self, values: ArrayLike | Mapping[str, float]) -> NDArray[np.uint8]:
        ints = [k for k, f in enumerate(self.fields) if f.raw == "uint32"]
        arr = _as_rows(self.fields, values)  # (n, n_fields) float64, any value
        _check_values([self.fields[k] for k in ints], arr[:, ints])
        out = np.zeros((len(arr), self.n_bits), dtype=np.uint8)
        for k, f in enumerate(self.fields):
            col = arr[:, k]
            if f.raw == "uint32":
                frac = col != np.rint(col)
                if frac.any():
                    raise MemoryInputError(
                        f.name, f"uint32 field needs integers, got {col[frac][0]}"
                    )
                word = np.rint(col).astype(np.uint64)
            elif f.raw == "float32":
                word = col.astype(np.float32).view(np.uint32).astype(np.uint64)
            else:
                word = np.ascontiguousarray(col, dtype=np.float64).view(np.uint64)
            sl = self.slices[f.name]
            shifts = np.arange(sl.stop - sl.start - 1, -1, -1, dtype=np.uint64)  # MSB first
            out[:, sl] = (word[:, None] >> shifts[None, :]) & np.uint64(1)
        return out

    def decode_levels(self, bits: ArrayLike) -> NDArray[np.int64]:
        """Integer levels of shape (n_fields,) from bits (n_bits,) (clipped into range)."""
        self._not_raw("decode_levels")
        b = np.asarray(bits).astype(np.int64)
        if b.shape != (self.n_bits,):
            raise MemoryInputError("bits", f"expected shape ({self.n_bits},), got {b.shape}")
        u = np.empty(self.n_fields, dtype=np.int64)
        for k, f in enumerate(self.fields):
            part = b[self.slices[f.name]]
            if self.code == "sum":
                u[k] = int(part.sum())  # the number of ones: robust to where they are
                continue
            val = 0
            for bit in part:
                val = (val << 1) | int(bit)
            if self.code == "gray":
                shift = val >> 1
                while shift:
                    val ^= shift
                    shift >>= 1
            u[k] = min(val, f.levels - 1)
        return u

    def decode(self, bits: ArrayLike) -> NDArray[np.float64]:
        """Field values of shape (n_fields,) (quantised) from bits of shape (n_bits,)."""
        if self.code == "ieee754":
            return self._decode_raw(bits)
        u = self.decode_levels(bits)
        low = np.array([f.low for f in self.fields])
        span = np.array([f.high - f.low for f in self.fields])
        top = np.array([f.levels - 1 for f in self.fields])
        return low + u / top * span

    def _decode_raw(self, bits: ArrayLike) -> NDArray[np.float64]:
        b = np.asarray(bits).astype(np.uint64)
        if b.shape != (self.n_bits,):
            raise MemoryInputError("bits", f"expected shape ({self.n_bits},), got {b.shape}")
        out = np.empty(self.n_fields)
        for k, f in enumerate(self.fields):
            part = b[self.slices[f.name]]
            shifts = np.arange(len(part) - 1, -1, -1, dtype=np.uint64)
            word = np.bitwise_or.reduce(part << shifts)  # np.uint64
            if f.raw == "float64":
                out[k] = np.array([word], dtype=np.uint64).view(np.float64)[0]
            elif f.raw == "float32":
                out[k] = np.array([word], dtype=np.uint32).view(np.float32)[0]
            else:
                out[k] = float(word)
        return out

    def bit_weights(self, field_weights: ArrayLike | Mapping[str, float]) -> NDArray[np.float64]:
        """Per-bit weights (n_bits,) from per-field weights (n_fields,) or a name mapping.

        A field missing from a mapping gets weight 0 (a partial cue, Sect. 5.2); a weight > 1
        strengthens a field or modality (Eq. 8.4).
        """
        if isinstance(field_weights, Mapping):
            unknown = set(field_weights) - set(self.slices)
            if unknown:
                raise MemoryInputError(sorted(unknown)[0], "no such field")
            fw = np.array([float(field_weights.get(f.name, 0.0)) for f in self.fields])
        else:
            fw = np.asarray(field_weights, dtype=np.float64)
            if fw.shape != (self.n_fields,):
                raise MemoryInputError("weights", f"expected ({self.n_fields},), got {fw.shape}")
        if np.any(fw < 0) or not np.all(np.isfinite(fw)):
            raise MemoryInputError("weights", "must be finite and >= 0")
        out = np.zeros(self.n_bits)
        for k, f in enumerate(self.fields):
            out[self.slices[f.name]] = fw[k]
        return out

    def mask(self, names: Sequence[str]) -> NDArray[np.float64]:
        """Per-bit weights with 1 on the named fields and 0 elsewhere (a partial cue)."""
        return self.bit_weights(dict.fromkeys(names, 1.0))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (for persistence)."""
        return {"code": self.code, "fields": [asdict(f) for f in self.fields]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Encoder:
        return cls([Field(**f) for f in d["fields"]], code=d["code"])


class RealEncoder:
    """Fields to a real vector for the arithmetic mode: each field scaled to ``[0, scale]``.

    Args:
        fields: The fields, in vector order.
        scale: Length of every field's range after scaling (1.0: unit ranges).
    """

    def __init__(self, fields: Sequence[Field], scale: float = 1.0) -> None:
        if not fields:
            raise MemoryInputError("fields", "need at least one field")
        self.fields = tuple(fields)
        self.scale = float(scale)
        self._low = np.array([f.low for f in fields])
        self._span = np.array([f.high - f.low for f in fields])

    @property
    def n_fields(self) -> int:
        return len(self.fields)

    def encode_many(self, values: ArrayLike) -> NDArray[np.float64]:
        """States (n, n_fields) to scaled vectors (n, n_fields) (range-checked per field)."""
        arr = _check_values(self.fields, values)
        return (arr - self._low) / self._span * self.scale

    def encode(self, values: ArrayLike | Mapping[str, float]) -> NDArray[np.float64]:
        """One state (n_fields,) or mapping to a vector (n_fields,)."""
        return self.encode_many(_check_values(self.fields, values))[0]

    def decode(self, vector: ArrayLike) -> NDArray[np.float64]:
        """Inverse of :meth:`encode`: shape (n_fields,)."""
        return self._low + np.asarray(vector, dtype=np.float64) / self.scale * self._span
