"""The demonstration data set: one :class:`Trajectory` per run, on disk as a folder.

``index.json`` (written last, atomically) lists each run's ``traj_NNNN.npz`` with its SHA-256
and scalars (task, operator, skill, run, ...), so a set can be filtered without opening files;
every entry is checked against its file when loaded, and a folder without an index holds no
(complete) set. ``telesdm record`` (:func:`telesdm.recording.generate_dataset`) records one run
by run through :mod:`telesdm.protocol.dataset_writer`; the default folder is
:func:`default_dataset_dir`, ``$TELESDM_CACHE/dataset`` (``~/.cache/telesdm`` by default).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock between processes
    fcntl = None  # type: ignore[assignment]

import numpy as np

from telesdm.errors import TelesdmError
from telesdm.files import atomic_write_bytes, atomic_write_text, remove_stale_temporaries

__all__ = [
    "ARRAY_FIELDS",
    "FORMAT_VERSION",
    "TABLE_7_1",
    "DatasetError",
    "MissingDatasetError",
    "Trajectory",
    "default_cache_dir",
    "default_dataset_dir",
    "default_demo_dir",
    "load_dataset",
    "load_trajectory",
    "locked",
    "read_index",
    "remove_unlisted",
    "save_dataset",
    "save_demonstration",
    "write_index",
    "write_trajectory",
]

FORMAT_VERSION = 2
"""v2 lists each file's SHA-256 in the index; v1 sets still load."""
READABLE_VERSIONS = (1, 2)

TABLE_7_1: tuple[tuple[str, str, int], ...] = (
    ("A", "skilled", 20),
    ("B", "unskilled", 5),
    ("C", "unskilled", 5),
    ("D", "unskilled", 5),
    ("E", "unskilled", 5),
)
"""Subjects of the thesis' data set: (name, skill, runs per task). 5 tasks -> 200 runs."""

ARRAY_FIELDS: dict[str, tuple[int, ...]] = {
    "t": (),
    "q": (6,),
    "dq": (6,),
    "q_cmd": (6,),
    "tool_pos": (3,),
    "tool_quat": (4,),
    "stylus_pos": (3,),
    "stylus_quat": (4,),
    "force": (3,),
    "touched": (),
    "side": (),
}
"""Per-sample arrays and their trailing shapes (each has ``n_samples`` rows)."""


class DatasetError(TelesdmError, ValueError):
    """A data set directory or trajectory file that does not follow the format.

    Attributes:
        path: The offending file or directory.
        reason: What is wrong.
    """

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = Path(path)
        self.reason = reason


class MissingDatasetError(DatasetError):
    """There is no complete data set in the directory (no ``index.json``): one may be recorded
    there. Any other :class:`DatasetError` means a data set is there but damaged."""


@dataclass(kw_only=True)
class Trajectory:
    """One recorded run, sampled at ``rate_hz``.

    Attributes:
        t: Time since the start of the run, array of shape (n,), seconds.
        q, dq: Joint positions (rad) and velocities (rad/s) of the arm, shape (n, 6).
        q_cmd: Joint targets commanded by the client, shape (n, 6), rad.
        tool_pos: Tool-tip position, world frame, shape (n, 3), metres.
        tool_quat: Tool orientation, quaternions (w, x, y, z), shape (n, 4).
        stylus_pos: Stylus position, device frame, shape (n, 3), metres.
        stylus_quat: Stylus orientation, device frame, shape (n, 4).
        force: Contact force on the tool tip, world frame, shape (n, 3), newtons.
        touched: Object touched at each sample (``""``: none), shape (n,), str.
        side: Side it was touched from (``""``: none), shape (n,), str.
        task, operator, skill: What was done, by whom (``A``..``E``), ``skilled``/``unskilled``.
        success: The task's object was touched from its required side.
        rate_hz: Sampling rate of the arrays.
        run: Run number (the operator's seed).
        strategy: The scripted operator's strategy (``""`` for people).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_cmd: np.ndarray
    tool_pos: np.ndarray
    tool_quat: np.ndarray
    stylus_pos: np.ndarray
    stylus_quat: np.ndarray
    force: np.ndarray
    touched: np.ndarray
    side: np.ndarray
    task: str
    operator: str = ""
    skill: str = ""
    success: bool = False
    rate_hz: float = 10.0
    run: int = 0
    strategy: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration_s(self) -> float:
        """Length of the run, seconds."""
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    def validate(self, where: str | Path = "<memory>") -> None:
        """Raise :class:`DatasetError` naming the first array with a wrong shape."""
        n = len(self)
        for name, trailing in ARRAY_FIELDS.items():
            got = np.asarray(getattr(self, name)).shape
            if got != (n, *trailing):
                raise DatasetError(where, f"{name} has shape {got}, expected {(n, *trailing)}")

    def scalars(self) -> dict[str, Any]:
        """The scalar fields (what ``index.json`` lists)."""
        return {
            "task": self.task,
            "operator": self.operator,
            "skill": self.skill,
            "success": bool(self.success),
            "rate_hz": float(self.rate_hz),
            "run": int(self.run),
            "strategy": self.strategy,
            "n_samples": len(self),
            "meta": self.meta,
        }


def default_cache_dir() -> Path:
    """``$TELESDM_CACHE``, else ``~/.cache/telesdm``."""
    env = os.environ.get("TELESDM_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "telesdm"


def default_dataset_dir() -> Path:
    """Where ``telesdm record`` writes and the demo reads: ``<cache>/dataset``."""
    return default_cache_dir() / "dataset"


def default_demo_dir() -> Path:
    """Where the viewer saves taught demonstrations: ``<cache>/demonstrations`` (a data set
    directory in the same format; the intention service learns what appears there)."""
    return default_cache_dir() / "demonstrations"


NPZ_ERRORS: tuple[type[Exception], ...] = (
    OSError,
    ValueError,
    EOFError,
    KeyError,
    zipfile.BadZipFile,
    zlib.error,
)
"""What reading a truncated or corrupted ``.npz`` can raise (``np.load`` and the member reads)."""

_TRAJ_FILE = re.compile(r"traj_(\d+)\.npz")
_CHECKED_SCALARS = ("task", "operator", "skill", "run")
"""Scalars an index entry and its file must agree on (a v1 index has no digest to compare)."""


@contextmanager
def locked(directory: Path, wait: bool = True) -> Iterator[None]:
    """Hold the data set directory's advisory lock (``.lock``, ``flock``) while writing, so
    two writers (two viewers teaching, or two recorders) do not interleave.

    Raises:
        DatasetError: ``wait`` is false and another process holds the lock.
    """
    with open(directory / ".lock", "a") as f:
        if fcntl is not None:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
            except BlockingIOError as exc:
                raise DatasetError(directory, "another process is writing this data set") from exc
        try:
            yield
        finally:
            if fcntl is not None:
                fcntl.flock(f, fcntl.LOCK_UN)


def write_trajectory(path: Path, traj: Trajectory) -> dict[str, Any]:
    """Write one trajectory file atomically; returns its index entry (file, digest, scalars)."""
    traj.validate(path)
    arrays: dict[str, np.ndarray] = {}
    for name in ARRAY_FIELDS:
        a = np.asarray(getattr(traj, name))
        arrays[name] = a.astype(str) if name in ("touched", "side") else a.astype(np.float64)
    arrays["scalars"] = np.array(json.dumps(traj.scalars()))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return {"file": path.name, "sha256": hashlib.sha256(data).hexdigest(), **traj.scalars()}


def load_trajectory(directory: str | Path, entry: dict[str, Any]) -> Trajectory:
    """Read the trajectory an index entry names, checking that the file is the one indexed.

    Raises:
        DatasetError: The file is missing, unreadable, malformed, or not the one the entry
            lists (another digest, or another task, operator, skill or run).
    """
    path = Path(directory) / str(entry.get("file", ""))
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise DatasetError(path, "listed in index.json but missing") from exc
    except OSError as exc:
        raise DatasetError(path, f"unreadable: {exc.strerror or exc}") from exc
    digest = entry.get("sha256")
    if digest is not None and hashlib.sha256(data).hexdigest() != digest:
        raise DatasetError(path, "does not match its index entry (another sha256): corrupt")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            missing = set(ARRAY_FIELDS) - set(z.files)
            if missing:
                raise DatasetError(path, f"missing arrays {sorted(missing)}")
            arrays = {name: z[name] for name in ARRAY_FIELDS}
            scalars = json.loads(str(z["scalars"])) if "scalars" in z.files else {}
    except NPZ_ERRORS as exc:
        if isinstance(exc, DatasetError):
            raise
        raise DatasetError(path, f"not a trajectory file: {exc}") from exc
    for key in _CHECKED_SCALARS:
        if key in entry and key in scalars and entry[key] != scalars[key]:
            raise DatasetError(
                path, f"{key} is {scalars[key]!r} but index.json lists {entry[key]!r}"
            )
    scalars.pop("n_samples", None)
    traj = Trajectory(**arrays, **scalars)
    traj.validate(path)
    return traj


def write_index(path: Path, entries: list[dict[str, Any]], **extra: Any) -> None:
    """Write an index file (``index.json`` or a recording's partial one) atomically."""
    index = {"format": "telesdm-dataset", "version": FORMAT_VERSION, **extra}
    atomic_write_text(path, json.dumps({**index, "trajectories": entries}, indent=1))


def read_index(directory: str | Path, name: str = "index.json") -> dict[str, Any]:
    """The parsed index of a data set directory.

    Raises:
        MissingDatasetError: There is no index: no (complete) data set there.
        DatasetError: The index is unreadable or of an unknown format.
    """
    d = Path(directory)
    path = d / name
    try:
        index = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise MissingDatasetError(d, f"no {name}: not a (complete) data set") from exc
    except NotADirectoryError as exc:
        raise MissingDatasetError(d, "a file, not a data set folder") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(path, f"invalid JSON: {exc}") from exc
    except OSError as exc:
        raise DatasetError(path, f"unreadable: {exc.strerror or exc}") from exc
    if (
        not isinstance(index, dict)
        or index.get("format") != "telesdm-dataset"
        or index.get("version") not in READABLE_VERSIONS
        or not isinstance(index.get("trajectories"), list)
    ):
        what = index.get("format") if isinstance(index, dict) else type(index).__name__
        version = index.get("version") if isinstance(index, dict) else None
        raise DatasetError(path, f"unknown format {what!r} v{version}")
    return index


def save_dataset(directory: str | Path, trajs: list[Trajectory], append: bool = False) -> Path:
    """Write ``trajs`` as a data set in ``directory``; a kill at any instant leaves the
    directory's previous set (or nothing) intact, never a mix.

    Args:
        directory: Target directory (created).
        trajs: The trajectories.
        append: Keep the trajectories already listed in the directory's index; else the new
            set replaces the old one once it is complete.

    Every file is written atomically under a new name, ``index.json`` last (atomically), and
    only then are files no longer listed deleted. The read-modify-write of the index runs under
    the directory's lock (``.lock``), so concurrent appends each keep their entries.

    Returns:
        The path of ``index.json``.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    index_path = d / "index.json"
    with locked(d):
        # Under the lock no other write is under way: every temporary is a dead one's.
        remove_stale_temporaries(d, older_than_s=0.0)
        entries: list[dict[str, Any]] = []
        if append and index_path.exists():
            entries = read_index(d)["trajectories"]
        on_disk = [int(m[1]) for f in d.iterdir() if (m := _TRAJ_FILE.fullmatch(f.name))]
        for i, traj in enumerate(trajs, start=max(on_disk, default=-1) + 1):
            entries.append(write_trajectory(d / f"traj_{i:04d}.npz", traj))
        write_index(index_path, entries)
        remove_unlisted(d, entries)
    return index_path


def remove_unlisted(
    directory: Path, entries: list[dict[str, Any]], keep: frozenset = frozenset()
) -> None:
    """Delete the trajectory files of ``directory`` that ``entries`` (and ``keep``) do not list."""
    listed = {str(e.get("file")) for e in entries} | set(keep)
    for f in directory.iterdir():
        if _TRAJ_FILE.fullmatch(f.name) and f.name not in listed:
            f.unlink(missing_ok=True)


def load_dataset(directory: str | Path, **where: Any) -> list[Trajectory]:
    """Load the trajectories of a data set, optionally only those whose scalars match.

    Every entry of the index is checked against its file (:func:`load_trajectory`).

    Args:
        directory: A data set directory (with ``index.json``).
        **where: Filters on scalar fields, e.g. ``skill="skilled"``, ``task="top_object"``.

    Raises:
        MissingDatasetError: No data set there.
        DatasetError: An unknown format, or a trajectory file missing, malformed or not the
            one its entry lists; the error names the file.
    """
    d = Path(directory)
    return [
        load_trajectory(d, entry)
        for entry in read_index(d)["trajectories"]
        if all(entry.get(k) == v for k, v in where.items())
    ]


def save_demonstration(traj: Trajectory, directory: str | Path | None = None) -> Path:
    """Append one taught demonstration to :func:`default_demo_dir` (or ``directory``)."""
    return save_dataset(directory or default_demo_dir(), [traj], append=True)
