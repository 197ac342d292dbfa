"""The intention service's memory over time: trained on the first run, learnt into later.

:func:`load_or_train` gives the service its memory at start: the stored one (a
:class:`~telesdm.intent.store.MemoryStore` refuses a corrupt file and falls back to the
last good copy), or one trained on the recorded data set — recorded first, with the scripted
operators, if there is none. :func:`learnt_copy` is how the running service learns (taught
demonstrations, confirmed completions): into a copy, so that the memory in use, which the live
tracker reads, never changes under it.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from telesdm.errors import ConfigError
from telesdm.intent.arm import arm_classifier, load_demos
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.intent.store import MemoryStore
from telesdm.protocol.dataset import DatasetError, MissingDatasetError, default_dataset_dir

__all__ = ["Recorder", "check_data_dir", "learnt_copy", "load_or_train"]

Recorder = Callable[[Path], object]
"""Records the demonstration data set into a folder (the app's :func:`telesdm.recording.generate_dataset`)."""

log = logging.getLogger(__name__)


def load_or_train(
    cfg: IntentConfig, store: MemoryStore, record: Recorder | None = None
) -> MultiSDMClassifier:
    """The stored memory (the last good copy if the file is refused), or one trained (and
    saved) from ``cfg.data``. Without ``cfg.data`` that is the data set in the cache, recorded
    first if missing and ``cfg.record_if_missing``; a ``cfg.data`` given but not a data set is
    an error (never recorded into: it is more likely a typo than a new folder).

    Raises:
        ConfigError: ``cfg.data`` is given and is not a data set.
        MissingDatasetError: There is neither a memory nor a data set, and recording is off.
        DatasetError: The data set is damaged (the error names the file); it is not recorded
            over.
    """
    clf = store.load()
    if clf is not None:
        log.info("memory loaded from %s: %s", store.path, list(clf.classes_))
        return clf
    try:
        demos = load_demos(check_data_dir(cfg.data), cfg.modalities)
    except DatasetError as exc:
        if cfg.data is not None:
            why = exc.reason if exc.path == Path(cfg.data) else str(exc)
            raise ConfigError("data", str(cfg.data), f"no data set there ({why})") from exc
        if not isinstance(exc, MissingDatasetError):  # a damaged set is never recorded over
            raise DatasetError(
                exc.path, f"{exc.reason}; `telesdm record --replace` records the set anew"
            ) from exc
        if not cfg.record_if_missing or record is None:
            raise
        out = default_dataset_dir()
        log.info(
            "no memory at %s and no data set in %s: recording the data set with the scripted"
            " operators first (a few minutes; telesdm record), then training, before joining"
            " the bus",
            store.path,
            out,
        )
        record(out)  # its own session and server
        demos = load_demos(out, cfg.modalities)
    clf = arm_classifier(cfg.modalities).fit(
        [d.x for d in demos], [d.task for d in demos], groups=[d.operator for d in demos]
    )
    store.save(clf)
    log.info("memory trained on %d demonstrations, saved to %s", len(demos), store.path)
    return clf


def check_data_dir(data: Path | None) -> Path | None:
    """``data`` (a ``--data`` flag) if it is ``None`` or a folder.

    Raises:
        ConfigError: ``data`` is given and is no folder (missing, or a file).
    """
    if data is not None and not Path(data).is_dir():
        why = "is a file, not a data set folder" if Path(data).exists() else "no such folder"
        raise ConfigError("data", str(data), f"no data set there ({why})")
    return data


def learnt_copy(clf: MultiSDMClassifier, X: list[np.ndarray], y: list[str]) -> MultiSDMClassifier:
    """A copy of ``clf`` that has also learnt ``X`` (``clf`` itself is not changed).

    Args:
        clf: A fitted memory.
        X: Trajectories, each an array of shape (n_steps_i, n_features).
        y: Task label of each (a new label adds a task).
    """
    new = copy.deepcopy(clf)
    new.partial_fit(X, y)
    return new
