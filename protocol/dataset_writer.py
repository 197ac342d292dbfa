"""Recording a data set run by run: each run committed as it ends, the set replaced when complete.

A :class:`DatasetWriter` writes each run's file atomically under a name no listed file has and
appends its entry to ``index.partial.json`` (atomically): a kill loses at most the run under
way, and ``index.json`` -- the set in use -- is untouched until :meth:`DatasetWriter.finish`
renames the partial index over it. A writer opened again on the same plan resumes after the
last committed run; a different plan starts over.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Hashable
from pathlib import Path
from types import TracebackType
from typing import Any

from telesdm.files import remove_stale_temporaries
from telesdm.protocol.dataset import (
    DatasetError,
    MissingDatasetError,
    Trajectory,
    load_trajectory,
    locked,
    read_index,
    remove_unlisted,
    write_index,
    write_trajectory,
)

__all__ = ["PARTIAL_INDEX", "DatasetExistsError", "DatasetWriter", "run_key"]

PARTIAL_INDEX = "index.partial.json"


class DatasetExistsError(DatasetError):
    """The directory holds a complete data set and the writer was not asked to replace it."""


def run_key(entry: dict[str, Any]) -> tuple[Hashable, ...]:
    """What identifies a run of a recording plan: ``(task, operator, skill, run)``."""
    return (entry.get("task"), entry.get("operator"), entry.get("skill"), entry.get("run"))


class DatasetWriter:
    """A data set recorded into ``directory``, one committed run at a time.

    Args:
        directory: The data set directory (created).
        plan: What identifies the recording (seed, rates, table, tasks): a partial recording
            of the same plan is resumed, one of another plan is discarded.
        replace: Record over a complete set already there (it stays in use until
            :meth:`finish`); without it such a set is an error.

    Use as a context manager: it holds the directory's lock (another writer is refused).

    Raises:
        DatasetExistsError: A complete set is there and ``replace`` is false.
        DatasetError: Another process is writing the directory.
    """

    def __init__(self, directory: str | Path, plan: dict[str, Any], replace: bool = False) -> None:
        self.directory = Path(directory)
        self.plan = plan
        self.replace = replace
        self.entries: list[dict[str, Any]] = []
        self._lock: contextlib.ExitStack | None = None

    def __enter__(self) -> DatasetWriter:
        d = self.directory
        d.mkdir(parents=True, exist_ok=True)
        stack = contextlib.ExitStack()
        stack.enter_context(locked(d, wait=False))
        self._lock = stack
        try:
            self._open()
        except BaseException:
            stack.close()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def _open(self) -> None:
        d = self.directory
        remove_stale_temporaries(d, older_than_s=0.0)  # the lock is ours: all are dead writes
        if (d / "index.json").exists() and not self.replace:
            raise DatasetExistsError(d, "holds a complete data set (replace it explicitly)")
        try:
            partial = read_index(d, PARTIAL_INDEX)
        except MissingDatasetError:
            partial = None
        except DatasetError:  # a damaged partial index: what it listed is lost, not mixed
            partial = None
        if partial is not None and partial.get("plan") == self.plan:
            self.entries = list(partial["trajectories"])
        keep = set(self._listed_in_use())
        remove_unlisted(d, self.entries, frozenset(keep))
        write_index(d / PARTIAL_INDEX, self.entries, plan=self.plan)

    def _listed_in_use(self) -> list[str]:
        try:
            return [str(e.get("file")) for e in read_index(self.directory)["trajectories"]]
        except DatasetError:
            return []

    @property
    def done(self) -> set[tuple[Hashable, ...]]:
        """Keys (:func:`run_key`) of the runs committed so far."""
        return {run_key(e) for e in self.entries}

    def committed(self) -> list[Trajectory]:
        """The runs committed so far, read back (and checked) from their files."""
        return [load_trajectory(self.directory, e) for e in self.entries]

    def add(self, traj: Trajectory) -> None:
        """Commit one run: its file, then its entry in the partial index."""
        taken = {str(e.get("file")) for e in self.entries} | set(self._listed_in_use())
        n = len(self.entries)
        while f"traj_{n:04d}.npz" in taken:
            n += 1
        self.entries.append(write_trajectory(self.directory / f"traj_{n:04d}.npz", traj))
        write_index(self.directory / PARTIAL_INDEX, self.entries, plan=self.plan)

    def finish(self) -> Path:
        """Make the recording the directory's data set (one rename), then drop the old files."""
        d = self.directory
        os.replace(d / PARTIAL_INDEX, d / "index.json")
        remove_unlisted(d, self.entries)
        return d / "index.json"
