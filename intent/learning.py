"""The intention service's memory over time: where it starts from, and how it learns.

:func:`load_or_train` gives the service its memory at start: the stored one, one trained on
``--data``, the one shipped for the default scene (:func:`shipped_memory_path`), or one trained
on the recorded data set. :func:`learnt_copy` is how the running service learns: into a copy,
so the memory the live tracker reads never changes under it.
"""

from __future__ import annotations

import copy
import importlib.resources
import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from telesdm.errors import ConfigError
from telesdm.intent.arm import Demo, arm_classifier, load_demos
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.intent.store import MemoryStore, load_classifier
from telesdm.memory.errors import CorruptMemoryFile
from telesdm.protocol.dataset import DatasetError, MissingDatasetError, default_dataset_dir

__all__ = [
    "SHIPPED_MODALITIES",
    "Recorder",
    "check_data_dir",
    "learnt_copy",
    "load_data_sets",
    "load_or_train",
    "load_shipped",
    "shipped_memory_path",
    "train",
]

SHIPPED_MODALITIES = ("joints",)
"""The features of the shipped memory (the thesis' joint space)."""

Recorder = Callable[[Path], object]
"""Records the demonstration data set into a folder (the app's :func:`telesdm.recording.generate_dataset`)."""

log = logging.getLogger(__name__)


def shipped_memory_path() -> Path:
    """The memory shipped with the package for the default scene (``telesdm.intent/data``),
    trained on ``telesdm record``'s data set (``docs/intention.md`` says how it is built)."""
    with importlib.resources.as_file(
        importlib.resources.files("telesdm.intent") / "data" / "memory.tsdm"
    ) as path:
        return Path(path)


def load_shipped(modalities: tuple[str, ...]) -> MultiSDMClassifier | None:
    """The shipped memory if it is there, readable and made of ``modalities``; else ``None``
    (a warning says why when the file is there but cannot serve)."""
    path = shipped_memory_path()
    if tuple(modalities) != SHIPPED_MODALITIES or not path.is_file():
        return None
    try:
        return load_classifier(path)
    except CorruptMemoryFile as exc:
        log.warning("the shipped memory cannot be read (%s): training one instead", exc)
        return None


def load_or_train(
    cfg: IntentConfig, store: MemoryStore, record: Recorder | None = None
) -> MultiSDMClassifier:
    """The service's memory at start, the first of:

    1. the stored one (``store``; the last good copy if the file is refused);
    2. one trained on the data sets ``cfg.data`` together (and saved to ``store``); a
       ``cfg.data`` that is not a data set is an error (never recorded into: more likely a typo
       than a new folder);
    3. one trained on the data set in the cache (``telesdm record``'s), if there is one; a
       damaged one is an error (never recorded over);
    4. the memory shipped for the default scene (:func:`load_shipped`, with
       ``cfg.shipped_memory``): nothing is saved until it learns, and then into ``store``;
    5. one trained on a data set recorded first into the cache (``cfg.record_if_missing``).

    Raises:
        ConfigError: ``cfg.data`` is given and is not a data set.
        MissingDatasetError: There is no memory to start from, and recording is off.
        DatasetError: The data set is damaged (the error names the file); it is not recorded
            over.
    """
    clf = store.load()
    if clf is not None:
        log.info("memory loaded from %s: %s", store.path, list(clf.classes_))
        return clf
    demos = (
        load_data_sets(cfg.data, cfg.modalities) if cfg.data else _from_cache(cfg, store, record)
    )
    if isinstance(demos, MultiSDMClassifier):  # the shipped one
        return demos
    clf = train(demos, cfg.modalities, cfg.reading(), cfg.keyframes)
    store.save(clf)
    log.info("memory trained on %d demonstrations, saved to %s", len(demos), store.path)
    return clf


def _from_cache(
    cfg: IntentConfig, store: MemoryStore, record: Recorder | None
) -> list[Demo] | MultiSDMClassifier:
    """Steps 3-5 of :func:`load_or_train`: the demonstrations of the data set in the cache;
    without one, the shipped memory (:func:`load_shipped`), else the set recorded first."""
    try:
        return load_demos(None, cfg.modalities)
    except DatasetError as exc:
        if not isinstance(exc, MissingDatasetError):  # a damaged set is never recorded over
            raise DatasetError(
                exc.path, f"{exc.reason}; `telesdm record --replace` records the set anew"
            ) from exc
        shipped = load_shipped(cfg.modalities) if cfg.shipped_memory else None
        if shipped is not None:
            log.info(
                "no memory at %s: starting from the one shipped for the default scene (%s);"
                " what it learns is saved to %s",
                store.path,
                list(shipped.classes_),
                store.path,
            )
            return shipped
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
        return load_demos(out, cfg.modalities)


def load_data_sets(folders: Sequence[Path], modalities: Sequence[str]) -> list[Demo]:
    """The demonstrations of every data set in ``folders``, in order (``--data``).

    Raises:
        ConfigError: A folder is no data set (missing, a file, empty or damaged); the error
            names it.
    """
    demos: list[Demo] = []
    for folder in folders:
        try:
            demos += load_demos(check_data_dir(folder), modalities)
        except DatasetError as exc:
            why = exc.reason if exc.path == Path(folder) else str(exc)
            raise ConfigError("data", str(folder), f"no data set there ({why})") from exc
    return demos


def train(
    demos: Sequence[Demo],
    modalities: Sequence[str],
    read: Sequence[str] | None = None,
    keyframes: int = 40,
) -> MultiSDMClassifier:
    """A memory fitted on ``demos`` (:func:`~telesdm.intent.arm.load_demos`), each operator
    one group of the calibration's cross-validation, reading the fields ``read``
    (:func:`~telesdm.intent.arm.arm_classifier`) with ``keyframes`` keyframes per
    demonstration, with the demonstrations' sample rate (if they share one) for the live
    service. Deterministic: the same demonstrations give the same memory, byte for byte once
    saved."""
    clf = arm_classifier(modalities, read=read)
    clf.n_keyframes = int(keyframes)
    rates = {d.rate_hz for d in demos}
    if len(rates) == 1:
        clf.sample_hz = rates.pop()
    else:
        log.warning(
            "the demonstrations were sampled at different rates %s", sorted(map(str, rates))
        )
    return clf.fit(
        [d.x for d in demos], [d.task for d in demos], groups=[d.operator for d in demos]
    )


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
