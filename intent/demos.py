"""Watching the folder of taught demonstrations (what the viewer records) for new ones.

The viewer saves each demonstration with :func:`telesdm.protocol.dataset.save_demonstration` into
a data set folder (default :func:`telesdm.protocol.dataset.default_demo_dir`). A
:class:`DemoWatcher` reads that folder's index and returns the demonstrations it has not handed
out before; which ones were learnt is remembered in ``<memory>.demos.json`` beside the memory
file, so a restarted service does not learn them twice.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import numpy as np

from telesdm.intent.arm import arm_features
from telesdm.intent.store import MemoryStore
from telesdm.protocol.dataset import default_demo_dir, load_dataset

__all__ = ["DemoWatcher"]

log = logging.getLogger(__name__)


class DemoWatcher:
    """New demonstrations in a data set folder.

    Args:
        directory: The folder (``None``: the client's default demonstration folder).
        store: The memory store whose file names the "already learnt" list.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str] | None,
        store: MemoryStore,
        modalities: tuple[str, ...] = ("joints",),
    ) -> None:
        if directory is None:
            directory = default_demo_dir()
        self.directory = Path(directory).expanduser()
        self.modalities = modalities
        self.seen_file = store.path.with_name(store.path.name + ".demos.json")
        try:
            self.seen: set[str] = set(json.loads(self.seen_file.read_text()))
        except (OSError, ValueError):
            self.seen = set()
        self._pending: list[str] = []

    def poll(self) -> list[tuple[np.ndarray, str]]:
        """``(features, task)`` of each demonstration not returned before, with the columns of
        ``modalities`` (the service's input); call :meth:`mark_seen` once they are learnt."""
        index = self.directory / "index.json"
        if not index.exists():
            return []

        try:
            entries = json.loads(index.read_text())["trajectories"]
        except (OSError, ValueError, KeyError) as exc:
            log.warning("unreadable demonstration index %s: %s", index, exc)
            return []
        new = [e["file"] for e in entries if e.get("file") not in self.seen]
        if not new:
            return []
        out = []
        for traj, entry in zip(load_dataset(self.directory), entries, strict=False):
            if entry.get("file") in new and len(traj.q) >= 2 and traj.task:
                out.append((arm_features(traj, self.modalities), str(traj.task)))
        self._pending = new
        return out

    def mark_seen(self) -> None:
        """Remember the demonstrations of the last :meth:`poll` as learnt (and saved)."""
        self.seen.update(getattr(self, "_pending", []))
        self._pending = []
        self.seen_file.parent.mkdir(parents=True, exist_ok=True)
        self.seen_file.write_text(json.dumps(sorted(self.seen)))
