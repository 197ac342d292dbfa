"""The multi-SDM classifier on disk: the robot's autobiographical memory.

:func:`save_classifier` / :func:`load_classifier` write and read one archive with the SDM
library's :func:`~telesdm.memory.save_archive` (versioned, checksummed, atomic), including the
ids of the taught demonstrations it holds. :class:`MemoryStore` adds the "last good" rule: every
save is read back, then copied to ``<name>.good``; a file that fails to load is moved to
``<name>.corrupt`` and the good copy used; both refused is an error naming both.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.files import atomic_write_bytes, remove_stale_temporaries
from telesdm.intent.calibration import Calibration
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.features import Blocks, Scaler
from telesdm.intent.task_memory import TaskMemory
from telesdm.memory.errors import CorruptMemoryFile
from telesdm.memory.persistence import load_archive, save_archive

__all__ = ["KIND", "MemoryStore", "load_classifier", "save_classifier"]

log = logging.getLogger(__name__)

KIND = "MultiSDMClassifier"
VERSION = 2
"""The archive version written; version 1 (before the aligned reading) still loads."""


def save_classifier(
    clf: MultiSDMClassifier, path: str | os.PathLike[str], learnt: Iterable[str] = ()
) -> None:
    """Write a fitted classifier to ``path`` (atomically; the folder must exist).

    Args:
        clf: A fitted classifier.
        path: The archive file.
        learnt: Ids of the demonstrations the memory holds, stored in the same archive (so the
            list can never disagree with the memory it describes).

    Example:
        >>> import tempfile, pathlib
        >>> from telesdm.experiments.synthetic import make_tasks
        >>> X, y = make_tasks(n_per_task=3, n_tasks=2)
        >>> clf = MultiSDMClassifier().fit(X, y)
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "memory.tsdm"
        >>> save_classifier(clf, path)
        >>> list(load_classifier(path).classes_)
        ['task_0', 'task_1']
    """
    clf._check_fitted()
    arrays: dict[str, np.ndarray] = {
        "scaler_center": clf.scaler_.center,
        "scaler_scale": clf.scaler_.scale,
        "scaler_block_scale": clf.scaler_.block_scale,
        "scaler_wrap_center": clf.scaler_.wrap_center,
    }
    memories: list[list[dict[str, Any]]] = []
    for c, label in enumerate(clf.classes_):
        metas = []
        for b, mem in enumerate(clf.memories_[label]):
            a, m = mem.state_dict()
            arrays.update({f"m{c}_{b}_{k}": v for k, v in a.items()})
            metas.append(m)
        memories.append(metas)
        arrays[f"lengths_{c}"] = np.asarray(clf._lengths[label], dtype=float)
    params = clf.get_params()
    params["blocks"] = (
        None if params["blocks"] is None else {k: list(v) for k, v in params["blocks"].items()}
    )
    params["weights"] = None if params["weights"] is None else dict(params["weights"])
    params["periodic"] = [int(c) for c in params["periodic"]]
    meta = {
        "kind": KIND,
        "version": VERSION,
        "params": params,
        "classes": [str(c) for c in clf.classes_],
        "n_features": int(clf.n_features_in_),
        "blocks": {
            "names": list(clf.blocks_.names),
            "columns": [list(c) for c in clf.blocks_.columns],
            "weights": list(clf.blocks_.weights),
        },
        "scaler_lag": int(clf.scaler_.lag),
        "step": [float(v) for v in clf.step_],
        "alpha": clf.alpha_,
        "reading": {
            "keyframing": clf.keyframing_,
            "stride": int(clf.stride_),
            "time_stride": int(clf.time_stride_),
            "direction": float(clf.direction_),
            "dir_scale": float(clf.dir_scale_),
        },
        "calibration": clf.calibration_.to_meta(),
        "memories": memories,
        "learnt": sorted(set(learnt)),
    }
    save_archive(path, arrays, meta)


def load_classifier(path: str | os.PathLike[str]) -> MultiSDMClassifier:
    """Read a classifier written by :func:`save_classifier`.

    Raises:
        CorruptMemoryFile: The file is unreadable, corrupted, or not a classifier archive.
    """
    return _read(path)[0]


def _read(path: str | os.PathLike[str]) -> tuple[MultiSDMClassifier, dict[str, Any]]:
    """The classifier of an archive and the archive's metadata."""
    arrays, meta = load_archive(path)
    if meta.get("kind") != KIND:
        raise CorruptMemoryFile(str(path), f"not a {KIND} archive: {meta.get('kind')!r}")
    if meta.get("version") not in (1, VERSION):
        raise CorruptMemoryFile(
            str(path),
            f"a {KIND} archive of version {meta.get('version')!r}; this build reads 1 and"
            f" {VERSION} (train the memory again with this build)",
        )
    try:
        params = dict(meta["params"])
        params["periodic"] = tuple(int(c) for c in params.get("periodic", ()))
        clf = MultiSDMClassifier(**params)
        clf.n_features_in_ = int(meta["n_features"])
        b = meta["blocks"]
        clf.blocks_ = Blocks(
            tuple(b["names"]), tuple(tuple(c) for c in b["columns"]), tuple(b["weights"])
        )
        clf.scaler_ = Scaler(
            arrays["scaler_center"],
            arrays["scaler_scale"],
            arrays["scaler_block_scale"],
            tuple(int(c) for c in clf.periodic),  # archives before 0.2 have none
            arrays.get("scaler_wrap_center", np.zeros(0)),
            int(meta.get("scaler_lag", 0)),  # motion columns (velocity); none before 0.3
        )
        if len(clf.scaler_.wrap_center) != len(clf.scaler_.periodic):
            raise ValueError("periodic columns and wrap centres differ in number")
        clf.step_ = np.asarray(meta["step"], dtype=float)
        clf.alpha_ = float(meta["alpha"])
        clf.calibration_ = Calibration.from_meta(meta["calibration"])
        if meta["version"] == 1:  # no aligned reading: the v1 logits, no unknown flag
            clf.calibration_ = replace(
                clf.calibration_, novelty_threshold=math.inf, novelty_typical=math.inf
            )
        clf.classes_ = np.array(meta["classes"], dtype=object)
        clf.memories_ = {}
        clf._lengths = {}
        clf.path_length_ = {}
        for c, label in enumerate(meta["classes"]):
            mems = []
            for bi, m in enumerate(meta["memories"][c]):
                prefix = f"m{c}_{bi}_"
                a = {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
                mems.append(TaskMemory.from_state_dict(a, m))
            clf.memories_[label] = mems
            clf._lengths[label] = [float(v) for v in arrays[f"lengths_{c}"]]
            clf.path_length_[label] = float(np.median(clf._lengths[label]))
        _read_reading(clf, meta)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise CorruptMemoryFile(str(path), f"malformed classifier archive: {exc!r}") from exc
    return clf, meta


def _read_reading(clf: MultiSDMClassifier, meta: dict[str, Any]) -> None:
    """The aligned reading's fitted attributes; a version 1 archive gets arc-length keyframes,
    no direction and episodes recovered from each memory's hard locations (allocated in
    learning order, one per keyframe, each learnt sequence ending at one of its ends)."""
    if "reading" in meta:
        r = meta["reading"]
        clf.keyframing_, clf.stride_ = str(r["keyframing"]), int(r["stride"])
        clf.time_stride_, clf.direction_ = int(r["time_stride"]), float(r["direction"])
        clf.dir_scale_ = float(r["dir_scale"])
        return
    clf.keyframing_, clf.stride_, clf.time_stride_, clf.direction_ = "path", 0, 1, 0.0
    steps = []
    for mems in clf.memories_.values():
        for mem in mems:
            mem.episodes = mem.recovered_episodes()
            steps += [np.linalg.norm(np.diff(e, axis=0), axis=1) for e in mem.episodes]
    flat = np.concatenate(steps) if steps else np.ones(1)
    clf.dir_scale_ = float(np.median(flat[flat > 0])) if (flat > 0).any() else 1.0


class MemoryStore:
    """A classifier file with a verified last good copy (see the module docstring).

    Args:
        path: The memory file, e.g. ``~/.cache/telesdm/intent/memory.tsdm``.

    Attributes:
        learnt: Ids of the taught demonstrations the loaded (or last saved) memory holds.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path).expanduser()
        self.good = self.path.with_name(self.path.name + ".good")
        self.corrupt = self.path.with_name(self.path.name + ".corrupt")
        self.legacy_learnt = self.path.with_name(self.path.name + ".demos.json")
        self.learnt: frozenset[str] = frozenset()

    def exists(self) -> bool:
        """Whether a memory file or a last good copy exists."""
        return self.path.exists() or self.good.exists()

    def load(self) -> MultiSDMClassifier | None:
        """The stored classifier, the last good one if the file is refused, or ``None`` if
        there is neither.

        Temporaries that killed saves left behind are deleted first.

        Raises:
            CorruptMemoryFile: The file and its last good copy are both refused (both are kept,
                and named in the error), or the legacy list of learnt demonstrations is
                unreadable.
        """
        if self.path.parent.is_dir():
            for tmp in remove_stale_temporaries(self.path.parent, self.path.name + "*"):
                log.info("removed %s, left by a save that did not finish", tmp)
        refused: CorruptMemoryFile | None = None
        if self.path.exists():
            try:
                clf, meta = _read(self.path)
            except CorruptMemoryFile as exc:
                refused = exc
            else:
                return self._use(clf, meta)
        if not self.good.exists():
            if refused is not None:
                raise CorruptMemoryFile(
                    str(self.path), f"{refused.problem}; there is no last good copy {self.good}"
                ) from refused
            return None
        try:
            clf, meta = _read(self.good)
        except CorruptMemoryFile as exc:
            first = f"{refused.problem}; " if refused is not None else ""
            raise CorruptMemoryFile(
                str(self.path),
                f"{first}its last good copy {self.good} is refused too: {exc.problem}"
                " (both kept; move them away to train a new memory)",
            ) from exc
        if refused is not None:
            log.error("refusing memory file %s: %s", self.path, refused.problem)
            shutil.move(self.path, self.corrupt)
        log.warning("using the last good memory %s", self.good)
        atomic_write_bytes(self.path, self.good.read_bytes())
        return self._use(clf, meta)

    def _use(self, clf: MultiSDMClassifier, meta: dict[str, Any]) -> MultiSDMClassifier:
        if "learnt" in meta:
            self.learnt = frozenset(str(i) for i in meta["learnt"])
        else:  # written before the list moved into the archive
            self.learnt = self._legacy_learnt()
        return clf

    def _legacy_learnt(self) -> frozenset[str]:
        if not self.legacy_learnt.exists():
            return frozenset()
        try:
            ids = json.loads(self.legacy_learnt.read_text())
            if not isinstance(ids, list):
                raise ValueError(f"a {type(ids).__name__}, not a list")
        except (OSError, ValueError) as exc:
            raise CorruptMemoryFile(
                str(self.legacy_learnt),
                f"unreadable list of learnt demonstrations ({exc}); delete it to learn them again",
            ) from exc
        return frozenset(str(i) for i in ids)

    def save(self, clf: MultiSDMClassifier, learnt: Iterable[str] = ()) -> None:
        """Save atomically (with the learnt demonstrations: :attr:`learnt` and ``learnt``),
        verify by reading back, then refresh the last good copy."""
        ids = self.learnt | frozenset(learnt)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        save_classifier(clf, self.path, ids)
        _read(self.path)  # raises if what was written cannot be read back
        atomic_write_bytes(self.good, self.path.read_bytes())
        self.learnt = ids
