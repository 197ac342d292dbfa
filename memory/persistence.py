"""A versioned, checksummed, atomically written archive of named arrays plus metadata (``.tsdm``).

``magic | version | header length | JSON header | raw arrays | SHA-256``: :func:`save_archive`
writes a temporary file in the same folder, fsyncs it and renames it over the target, so a
failed write leaves the previous file intact; :func:`load_archive` refuses a truncated, corrupt,
foreign or other-version file with :class:`CorruptMemoryFile`. Nothing is unpickled.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telesdm.memory.errors import CorruptMemoryFile, MemoryInputError

__all__ = ["FORMAT_VERSION", "MAGIC", "CorruptMemoryFile", "load_archive", "save_archive"]

MAGIC = b"TELESDM\x00"
FORMAT_VERSION = 1
_PREFIX = struct.Struct("<8sIQ")  # magic, version, header length
_DIGEST = 32


def _check_arrays(arrays: dict[str, NDArray[Any]]) -> None:
    for name, arr in arrays.items():
        if not isinstance(name, str) or not name:
            raise MemoryInputError("arrays", f"array names must be non-empty strings, got {name!r}")
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "biuf":
            raise MemoryInputError(name, f"must be a numeric numpy array, got {type(arr).__name__}")


def save_archive(
    path: str | os.PathLike[str], arrays: dict[str, NDArray[Any]], meta: dict[str, Any]
) -> None:
    """Write ``arrays`` and JSON-able ``meta`` to ``path`` atomically.

    The file (integers little-endian)::

        magic      8 bytes   b"TELESDM\\x00"
        version    uint32    FORMAT_VERSION
        header_len uint64    length of the JSON header
        header     JSON      {"meta": ..., "arrays": [{"name", "dtype", "shape", "offset", "nbytes"}]}
        payload    bytes     the arrays' raw C-order bytes, at the offsets named in the header
        digest     32 bytes  SHA-256 of everything before it

    Args:
        path: Target file; its folder must exist.
        arrays: Named numeric arrays.
        meta: JSON-serialisable metadata (hyper-parameters, versions).

    Raises:
        MemoryInputError: An array is not numeric or ``meta`` is not JSON-serialisable.
    """
    _check_arrays(arrays)
    entries: list[dict[str, Any]] = []
    views: list[memoryview] = []
    offset = 0
    for name, arr in arrays.items():
        data = np.asarray(arr, order="C")  # (ascontiguousarray would make 0-d arrays 1-d)
        raw = data.reshape(-1).view(np.uint8).data  # the array's own bytes, no copy
        entries.append(
            {
                "name": name,
                "dtype": data.dtype.str,
                "shape": list(data.shape),
                "offset": offset,
                "nbytes": raw.nbytes,
            }
        )
        views.append(raw)
        offset += raw.nbytes
    try:
        header = json.dumps({"meta": meta, "arrays": entries}, allow_nan=True).encode()
    except (TypeError, ValueError) as exc:
        raise MemoryInputError("meta", f"not JSON-serialisable: {exc}") from exc
    target = Path(path)
    digest = hashlib.sha256()
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        os.fchmod(fd, _file_mode(target))  # mkstemp makes it owner-only
        with os.fdopen(fd, "wb") as f:
            prefix = _PREFIX.pack(MAGIC, FORMAT_VERSION, len(header))
            for chunk in (memoryview(prefix), memoryview(header), *views):
                digest.update(chunk)
                f.write(chunk)
            f.write(digest.digest())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _file_mode(target: Path) -> int:
    """The permissions a new archive gets: those of the file it replaces, else ``0o666`` less
    the process umask (what ``open()`` would give)."""
    try:
        return target.stat().st_mode & 0o777
    except OSError:
        pass
    try:  # Linux: read the umask without changing it (os.umask would, for every thread)
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def load_archive(path: str | os.PathLike[str]) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """Read an archive written by :func:`save_archive`.

    Returns:
        ``(arrays, meta)``.

    Raises:
        CorruptMemoryFile: The file is missing, truncated, corrupted (checksum), not an
            archive, or of another format version.
    """
    name = str(path)
    try:
        with open(path, "rb") as f:
            blob = bytearray(f.read())  # one copy in memory; the arrays below are views of it
    except OSError as exc:
        raise CorruptMemoryFile(name, f"cannot read: {exc.strerror or exc}") from exc
    if len(blob) < _PREFIX.size + _DIGEST:
        raise CorruptMemoryFile(name, f"truncated: {len(blob)} bytes is shorter than any archive")
    magic, version, header_len = _PREFIX.unpack_from(blob)
    if magic != MAGIC:
        raise CorruptMemoryFile(name, "not a telesdm memory archive (bad magic)")
    if version != FORMAT_VERSION:
        raise CorruptMemoryFile(
            name, f"format version {version}, this telesdm reads {FORMAT_VERSION}"
        )
    view = memoryview(blob)
    body, digest = view[:-_DIGEST], bytes(view[-_DIGEST:])
    if hashlib.sha256(body).digest() != digest:
        raise CorruptMemoryFile(name, "checksum mismatch: the file is truncated or corrupted")
    start = _PREFIX.size + header_len
    try:
        header = json.loads(bytes(body[_PREFIX.size : start]))
        payload = body[start:]
        arrays = {}
        for e in header["arrays"]:
            dtype = np.dtype(e["dtype"])
            if dtype.kind not in "biuf":
                raise ValueError(f"dtype {dtype} not allowed")
            lo, n = int(e["offset"]), int(e["nbytes"])
            if lo < 0 or n < 0 or lo + n > len(payload):
                raise ValueError(f"array {e['name']!r} lies outside the file")
            arr = np.frombuffer(payload[lo : lo + n], dtype=dtype).reshape(e["shape"])
            arrays[e["name"]] = arr if arr.flags.aligned else arr.copy()
        return arrays, header["meta"]
    except (KeyError, TypeError, ValueError) as exc:
        raise CorruptMemoryFile(name, f"malformed header: {exc}") from exc
