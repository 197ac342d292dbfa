"""The demonstration data set: recorded trajectories, their on-disk format and the loader.

One :class:`Trajectory` per run, sampled at ``rate_hz`` (the thesis recorded at 6-10 Hz;
default 10 Hz). A data set is a directory::

    index.json               {"format": "telesdm-dataset", "version": 1, "trajectories": [...]}
    traj_0000.npz ...        one file per trajectory, arrays named as the fields below

``index.json`` lists, per trajectory, its file and the scalar fields (task, operator, skill,
success, run, strategy, n_samples), so a data set can be filtered without opening the arrays.
It is written last and atomically: a directory without it is not a (complete) data set.

:func:`generate_dataset` records the thesis' set (Table 7.1) through the full pipeline --
scripted operator -> stylus -> mapping -> gradient-descent IK -> lockstep robot server ->
recorded state -- and is what ``telesdm record`` runs. The default location is
:func:`default_dataset_dir`: ``$TELESDM_CACHE/dataset`` with ``TELESDM_CACHE`` defaulting to
``~/.cache/telesdm``.

Example:
    >>> trajs = load_dataset(default_dataset_dir())  # doctest: +SKIP
    >>> [t.task for t in trajs if t.skill == "skilled"][:1]  # doctest: +SKIP
    ['top_object']
"""

from __future__ import annotations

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

__all__ = [
    "ARRAY_FIELDS",
    "FORMAT_VERSION",
    "TABLE_7_1",
    "DatasetError",
    "Trajectory",
    "default_cache_dir",
    "default_dataset_dir",
    "default_demo_dir",
    "load_dataset",
    "save_dataset",
    "save_demonstration",
]

FORMAT_VERSION = 1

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


@contextmanager
def _locked(d: Path) -> Iterator[None]:
    """Hold the data set directory's advisory lock (``.lock``, ``flock``) while writing, so
    two writers (two viewers teaching into ``<cache>/demonstrations``) do not interleave."""
    with open(d / ".lock", "a") as f:
        if fcntl is not None:
            fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            if fcntl is not None:
                fcntl.flock(f, fcntl.LOCK_UN)


def _save_traj(path: Path, traj: Trajectory) -> None:
    traj.validate(path)
    arrays: dict[str, np.ndarray] = {}
    for name in ARRAY_FIELDS:
        a = np.asarray(getattr(traj, name))
        arrays[name] = a.astype(str) if name in ("touched", "side") else a.astype(np.float64)
    tmp = path.with_suffix(".tmp.npz")
    with tmp.open("wb") as f:
        arrays["scalars"] = np.array(json.dumps(traj.scalars()))
        np.savez_compressed(f, **arrays)  # type: ignore[arg-type]
    tmp.replace(path)


def _load_traj(path: Path) -> Trajectory:
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = set(ARRAY_FIELDS) - set(z.files)
            if missing:
                raise DatasetError(path, f"missing arrays {sorted(missing)}")
            arrays = {name: z[name] for name in ARRAY_FIELDS}
            scalars = json.loads(str(z["scalars"])) if "scalars" in z.files else {}
    except FileNotFoundError as exc:
        raise DatasetError(path, "file not found") from exc
    except NPZ_ERRORS as exc:
        if isinstance(exc, DatasetError):
            raise
        raise DatasetError(path, f"not a trajectory file: {exc}") from exc
    scalars.pop("n_samples", None)
    traj = Trajectory(**arrays, **scalars)
    traj.validate(path)
    return traj


def save_dataset(directory: str | Path, trajs: list[Trajectory], append: bool = False) -> Path:
    """Write ``trajs`` as a data set in ``directory`` (``index.json`` last, atomically).

    Args:
        directory: Target directory (created).
        trajs: The trajectories.
        append: Keep the trajectories already listed in the directory's index; the new files
            are numbered after the highest listed one, so none that is listed is overwritten.

    The read-modify-write of the index runs under the directory's lock (``.lock``), so
    concurrent appends (two viewers, a viewer and ``telesdm record``) each keep their entries.

    Returns:
        The path of ``index.json``.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    index_path = d / "index.json"
    with _locked(d):
        entries: list[dict[str, Any]] = []
        if append and index_path.exists():
            entries = _read_index(d)["trajectories"]
        numbers = [int(m[1]) for e in entries if (m := _TRAJ_FILE.fullmatch(str(e["file"])))]
        for i, traj in enumerate(trajs, start=max(numbers, default=-1) + 1):
            name = f"traj_{i:04d}.npz"
            _save_traj(d / name, traj)
            entries.append({"file": name, **traj.scalars()})
        index = {"format": "telesdm-dataset", "version": FORMAT_VERSION, "trajectories": entries}
        tmp = d / "index.json.tmp"
        tmp.write_text(json.dumps(index, indent=1))
        tmp.replace(index_path)
    return index_path


def _read_index(d: Path) -> dict[str, Any]:
    path = d / "index.json"
    try:
        index = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise DatasetError(d, "no index.json: not a (complete) data set") from exc
    except json.JSONDecodeError as exc:
        raise DatasetError(path, f"invalid JSON: {exc}") from exc
    if index.get("format") != "telesdm-dataset" or index.get("version") != FORMAT_VERSION:
        raise DatasetError(path, f"unknown format {index.get('format')!r} v{index.get('version')}")
    return index


def load_dataset(directory: str | Path, **where: Any) -> list[Trajectory]:
    """Load the trajectories of a data set, optionally only those whose scalars match.

    Args:
        directory: A data set directory (with ``index.json``).
        **where: Filters on scalar fields, e.g. ``skill="skilled"``, ``task="top_object"``.

    Raises:
        DatasetError: No index, an unknown format version, or a malformed trajectory file.
    """
    d = Path(directory)
    out = []
    for entry in _read_index(d)["trajectories"]:
        if all(entry.get(k) == v for k, v in where.items()):
            out.append(_load_traj(d / entry["file"]))
    return out


def save_demonstration(traj: Trajectory, directory: str | Path | None = None) -> Path:
    """Append one taught demonstration to :func:`default_demo_dir` (or ``directory``)."""
    return save_dataset(directory or default_demo_dir(), [traj], append=True)
