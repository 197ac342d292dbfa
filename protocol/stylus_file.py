"""The stylus file format: a recorded stylus motion in one ``.npz`` file.

Arrays ``t`` (s), ``pos`` (m, device frame), ``quat`` (w, x, y, z), ``buttons`` (1 enable,
2 clutch) and ``meta`` (a JSON object: task, operator, skill); the table is in docs/client.md.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.errors import TelesdmError
from telesdm.files import atomic_write_bytes
from telesdm.protocol.dataset import NPZ_ERRORS

__all__ = ["StylusFileError", "StylusRecording", "load_stylus", "save_stylus"]


class StylusFileError(TelesdmError, ValueError):
    """A stylus file that does not follow the format.

    Attributes:
        path: The file.
        reason: What is wrong with it.
    """

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = Path(path)
        self.reason = reason


@dataclass(kw_only=True)
class StylusRecording:
    """A stylus motion: see the module docstring for the arrays' shapes and units."""

    t: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    buttons: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64)
        self.pos = np.asarray(self.pos, dtype=np.float64)
        self.quat = np.asarray(self.quat, dtype=np.float64)
        self.buttons = np.asarray(self.buttons, dtype=np.int64)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def validate(self, path: str | Path = "<memory>") -> None:
        """Raise :class:`StylusFileError` naming the first array with a wrong shape or values."""
        n = self.t.shape[0] if self.t.ndim == 1 else -1
        if n < 1:
            raise StylusFileError(path, f"t must have shape (n,) with n >= 1, got {self.t.shape}")
        for name, shape in (("pos", (n, 3)), ("quat", (n, 4)), ("buttons", (n,))):
            got = getattr(self, name).shape
            if got != shape:
                raise StylusFileError(path, f"{name} has shape {got}, expected {shape}")
        if n > 1 and not (np.diff(self.t) > 0).all():
            raise StylusFileError(path, "t must be strictly increasing")
        if not np.isfinite(self.t).all():
            raise StylusFileError(path, "t has non-finite values")


def save_stylus(path: str | Path, rec: StylusRecording) -> Path:
    """Write ``rec`` to ``path`` (``.npz``, uncompressed) atomically; returns the path.

    A kill during the write leaves the file as it was (or absent), never half written.

    Example:
        >>> import numpy as np, tempfile, pathlib
        >>> rec = StylusRecording(t=np.arange(3) * 0.01, pos=np.zeros((3, 3)),
        ...                       quat=np.tile([1.0, 0, 0, 0], (3, 1)), buttons=np.ones(3, int),
        ...                       meta={"task": "top_object"})
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "s.npz"
        >>> save_stylus(path, rec); load_stylus(path).meta["task"]
        'top_object'
    """
    path = Path(path)
    rec.validate(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(
        buf,
        t=rec.t,
        pos=rec.pos,
        quat=rec.quat,
        buttons=rec.buttons,
        meta=np.array(json.dumps(rec.meta)),
    )
    atomic_write_bytes(path, buf.getvalue())
    return path


def load_stylus(path: str | Path) -> StylusRecording:
    """Read a stylus file, raising :class:`StylusFileError` on a missing key or bad shape."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            if f.read(4) != b"PK\x03\x04":  # np.load would guess a pickle for anything else
                raise StylusFileError(path, "not a stylus .npz file (not a zip archive)")
        with np.load(path, allow_pickle=False) as z:
            missing = {"t", "pos", "quat", "buttons"} - set(z.files)
            if missing:
                raise StylusFileError(path, f"missing arrays {sorted(missing)}")
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
            rec = StylusRecording(
                t=z["t"], pos=z["pos"], quat=z["quat"], buttons=z["buttons"], meta=meta
            )
    except FileNotFoundError as exc:
        raise StylusFileError(path, "file not found") from exc
    except NPZ_ERRORS as exc:
        if isinstance(exc, StylusFileError):
            raise
        raise StylusFileError(path, f"not a stylus .npz file: {exc}") from exc
    rec.validate(path)
    return rec
