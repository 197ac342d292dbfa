"""Watching the folder of taught demonstrations (what the viewer records) for new ones.

A :class:`DemoWatcher` returns the demonstrations of a data set folder that the memory does not
hold yet: which ones it holds is :attr:`MemoryStore.learnt`, saved inside the memory archive
with the memory that learnt them, so the two never disagree. A demonstration whose file is
damaged is moved to ``quarantine/`` with a one-line warning, and the others are learnt.
"""

from __future__ import annotations

import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from telesdm.intent.arm import arm_features
from telesdm.intent.store import MemoryStore
from telesdm.protocol.dataset import DatasetError, default_demo_dir, load_trajectory, read_index

__all__ = ["QUARANTINE", "DemoWatcher", "Taught"]

log = logging.getLogger(__name__)

QUARANTINE = "quarantine"
"""Subfolder of the demonstration folder where damaged demonstrations are moved."""


@dataclass(frozen=True)
class Taught:
    """One demonstration to learn.

    Attributes:
        id: What identifies it in :attr:`MemoryStore.learnt` (its file and digest).
        x: Its features, array of shape (n_steps, n_features).
        task: Its task label.
    """

    id: str
    x: np.ndarray
    task: str


class DemoWatcher:
    """New demonstrations in a data set folder.

    Args:
        directory: The folder (``None``: the client's default demonstration folder).
        store: The memory store; its :attr:`~MemoryStore.learnt` says what is learnt already.
        modalities: The columns to return (the service's input).
    """

    def __init__(
        self,
        directory: str | os.PathLike[str] | None,
        store: MemoryStore,
        modalities: tuple[str, ...] = ("joints",),
    ) -> None:
        self.directory = Path(directory if directory is not None else default_demo_dir())
        self.directory = self.directory.expanduser()
        self.store = store
        self.modalities = modalities

    def poll(self) -> list[Taught]:
        """The demonstrations the memory does not hold yet (learn them, then save the memory
        with their ids: ``store.save(clf, learnt=[t.id for t in taught])``)."""
        if not (self.directory / "index.json").exists():
            return []
        try:
            entries = read_index(self.directory)["trajectories"]
        except DatasetError as exc:
            log.warning("unreadable demonstration index: %s", exc)
            return []
        out = []
        for entry in entries:
            ident = _demo_id(entry)
            if ident in self.store.learnt or not (self.directory / str(entry["file"])).exists():
                continue  # learnt, or quarantined (its index entry stays)
            try:
                traj = load_trajectory(self.directory, entry)
            except DatasetError as exc:
                self._quarantine(Path(exc.path), exc.reason)
                continue
            if len(traj.q) >= 2 and traj.task:
                out.append(Taught(ident, arm_features(traj, self.modalities), str(traj.task)))
        return out

    def _quarantine(self, path: Path, reason: str) -> None:
        folder = self.directory / QUARANTINE
        folder.mkdir(exist_ok=True)
        try:
            shutil.move(path, folder / path.name)
        except OSError as exc:
            log.warning("damaged demonstration %s (%s) could not be moved: %s", path, reason, exc)
            return
        log.warning("damaged demonstration %s (%s): moved to %s", path.name, reason, folder)


def _demo_id(entry: dict[str, object]) -> str:
    """A demonstration's id: its file name, with its digest when the index lists one."""
    digest = entry.get("sha256")
    return f"{entry['file']}:{digest}" if digest else str(entry["file"])
