"""Persistence of the multi-SDM classifier: the robot's autobiographical memory on disk.

:func:`save_classifier` / :func:`load_classifier` write and read one archive with the SDM
library's :func:`~telesdm.memory.save_archive` (versioned, checksummed, atomic). A
:class:`MemoryStore` adds the "last good" rule the service needs: every successful save is
verified by reading it back and then copied to ``<name>.good``; a file that fails to load is
refused (:class:`~telesdm.memory.CorruptMemoryFile`), moved aside to ``<name>.corrupt`` and the
last good copy is used instead.

Example:
    >>> import tempfile, pathlib
    >>> from telesdm.experiments.synthetic import make_tasks
    >>> from telesdm.intent.classifier import MultiSDMClassifier
    >>> X, y = make_tasks(n_per_task=3, n_tasks=2)
    >>> clf = MultiSDMClassifier().fit(X, y)
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "memory.tsdm"
    >>> save_classifier(clf, path)
    >>> list(load_classifier(path).classes_)
    ['task_0', 'task_1']
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.intent.calibration import Calibration
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.features import Blocks, Scaler
from telesdm.intent.task_memory import TaskMemory
from telesdm.memory.errors import CorruptMemoryFile
from telesdm.memory.persistence import load_archive, save_archive

__all__ = ["KIND", "MemoryStore", "load_classifier", "save_classifier"]

log = logging.getLogger(__name__)

KIND = "MultiSDMClassifier"
VERSION = 1


def save_classifier(clf: MultiSDMClassifier, path: str | os.PathLike[str]) -> None:
    """Write a fitted classifier to ``path`` (atomically; the folder must exist)."""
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
        "step": [float(v) for v in clf.step_],
        "alpha": clf.alpha_,
        "calibration": clf.calibration_.to_meta(),
        "memories": memories,
    }
    save_archive(path, arrays, meta)


def load_classifier(path: str | os.PathLike[str]) -> MultiSDMClassifier:
    """Read a classifier written by :func:`save_classifier`.

    Raises:
        CorruptMemoryFile: The file is unreadable, corrupted, or not a classifier archive.
    """
    arrays, meta = load_archive(path)
    if meta.get("kind") != KIND or meta.get("version") != VERSION:
        raise CorruptMemoryFile(str(path), f"not a {KIND} v{VERSION} archive: {meta.get('kind')!r}")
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
        )
        if len(clf.scaler_.wrap_center) != len(clf.scaler_.periodic):
            raise ValueError("periodic columns and wrap centres differ in number")
        clf.step_ = np.asarray(meta["step"], dtype=float)
        clf.alpha_ = float(meta["alpha"])
        clf.calibration_ = Calibration.from_meta(meta["calibration"])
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
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise CorruptMemoryFile(str(path), f"malformed classifier archive: {exc!r}") from exc
    return clf


class MemoryStore:
    """A classifier file with a verified last good copy (see the module docstring).

    Args:
        path: The memory file, e.g. ``~/.cache/telesdm/intent/memory.tsdm``.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path).expanduser()
        self.good = self.path.with_name(self.path.name + ".good")
        self.corrupt = self.path.with_name(self.path.name + ".corrupt")

    def exists(self) -> bool:
        """Whether a memory file or a last good copy exists."""
        return self.path.exists() or self.good.exists()

    def load(self) -> MultiSDMClassifier | None:
        """The stored classifier, the last good one if the file is refused, or ``None``."""
        if self.path.exists():
            try:
                return load_classifier(self.path)
            except CorruptMemoryFile as exc:
                log.error("refusing memory file %s: %s", self.path, exc.problem)
                shutil.move(self.path, self.corrupt)
        if self.good.exists():
            try:
                clf = load_classifier(self.good)
            except CorruptMemoryFile as exc:
                log.error("the last good copy is refused too: %s", exc.problem)
                return None
            log.warning("using the last good memory %s", self.good)
            shutil.copyfile(self.good, self.path)
            return clf
        return None

    def save(self, clf: MultiSDMClassifier) -> None:
        """Save atomically, verify by reading back, then refresh the last good copy."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        save_classifier(clf, self.path)
        load_classifier(self.path)  # raises if what was written cannot be read back
        tmp = self.good.with_name(self.good.name + ".tmp")
        shutil.copyfile(self.path, tmp)
        os.replace(tmp, self.good)
