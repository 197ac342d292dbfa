"""The arm's feature layout, defined once: which state fields make the classifier's columns.

Every modality is a block of fields of :class:`~telesdm.protocol.ArmState` and of a recorded
:class:`~telesdm.protocol.dataset.Trajectory` (:data:`LAYOUT`: joints 6, tool pose 3 + 4, stylus
pose 3 + 4, force 3), its columns in the order the modalities are given. The live service, the
taught demonstrations, the data set loader and the experiments all build their inputs here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.errors import ConfigError
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.protocol import N_JOINTS
from telesdm.protocol.dataset import default_dataset_dir, load_dataset

__all__ = [
    "ARM_BLOCKS",
    "ARM_PERIODIC",
    "LAYOUT",
    "MODALITIES",
    "SERVICE_MODALITIES",
    "Demo",
    "arm_classifier",
    "arm_features",
    "blocks_for",
    "check_memory",
    "features_of_state",
    "field_blocks",
    "load_demos",
    "modalities_of",
    "n_features",
    "periodic_for",
]

LAYOUT: dict[str, tuple[tuple[str, int], ...]] = {
    "joints": (("q", N_JOINTS),),  # rad
    "tool_pose": (("tool_pos", 3), ("tool_quat", 4)),  # m, quaternion (w, x, y, z)
    "stylus": (("stylus_pos", 3), ("stylus_quat", 4)),  # device frame; recordings only
    "force": (("force", 3),),  # N
}
"""Each modality's ``(field, width)`` pairs, in column order."""

MODALITIES = tuple(LAYOUT)
"""Every modality, in the order of :data:`ARM_BLOCKS`."""


@dataclass(frozen=True)
class Demo:
    """One demonstration.

    Attributes:
        x: Features, array of shape (n_steps, n_features).
        task: Task label.
        operator: Who demonstrated it (``"A"`` .. ``"E"``).
        skilled: Whether the operator is skilled.
        rate_hz: The rate it was sampled at, Hz (``None``: unknown).
    """

    x: np.ndarray
    task: str
    operator: str
    skilled: bool
    rate_hz: float | None = None


def _columns(source: Any, modalities: Sequence[str]) -> np.ndarray:
    """The fields of ``modalities`` of ``source``, concatenated along the last axis."""
    parts = [np.asarray(getattr(source, f), dtype=float) for m in modalities for f, _ in LAYOUT[m]]
    return np.concatenate(parts, axis=-1)


def arm_features(traj: Any, modalities: Sequence[str] = ("joints",)) -> np.ndarray:
    """Feature array of a :class:`telesdm.protocol.dataset.Trajectory` (or an object with the
    same fields), columns as :func:`blocks_for` says.

    Args:
        traj: The trajectory.
        modalities: Subset of :data:`MODALITIES`, joints first.

    Returns:
        Array of shape (n_steps, n_features(modalities)).
    """
    return _columns(traj, modalities)


def features_of_state(state: Any, modalities: Sequence[str] = ("joints",)) -> np.ndarray:
    """The classifier's input from one :class:`~telesdm.protocol.ArmState`, the columns of
    :func:`arm_features`; array of shape (n_features(modalities),)."""
    return _columns(state, modalities)


def n_features(modalities: Sequence[str]) -> int:
    """Number of columns of :func:`arm_features` with these modalities."""
    return sum(w for m in modalities for _, w in LAYOUT[m])


def blocks_for(modalities: Sequence[str]) -> dict[str, tuple[int, ...]]:
    """Modality blocks (name -> columns) of :func:`arm_features` with these modalities."""
    out, start = {}, 0
    for m in modalities:
        width = n_features((m,))
        out[m] = tuple(range(start, start + width))
        start += width
    return out


def field_blocks(modalities: Sequence[str]) -> dict[str, tuple[int, ...]]:
    """One block per state field (name -> columns) of :func:`arm_features` with these
    modalities: ``q``, ``tool_pos``, ``tool_quat``, ... (finer than :func:`blocks_for`)."""
    out, start = {}, 0
    for m in modalities:
        for name, width in LAYOUT[m]:
            out[name] = tuple(range(start, start + width))
            start += width
    return out


def periodic_for(modalities: Sequence[str]) -> tuple[int, ...]:
    """Columns of :func:`arm_features` with these modalities that are angles (the joints, rad),
    for :class:`~telesdm.intent.classifier.MultiSDMClassifier`'s ``periodic``."""
    return tuple(blocks_for(modalities).get("joints", ()))


ARM_BLOCKS: dict[str, tuple[int, ...]] = blocks_for(MODALITIES)
"""Column layout with every modality: joints 0-5, tool pose 6-12, stylus 13-19, force 20-22."""

ARM_PERIODIC: tuple[int, ...] = periodic_for(MODALITIES)
"""Columns of :data:`ARM_BLOCKS` that are angles (the revolute joints, rad)."""


def check_memory(clf: MultiSDMClassifier, modalities: Sequence[str]) -> None:
    """Refuse a fitted memory whose width is not that of these modalities.

    Raises:
        ConfigError: ``clf.n_features_in_ != n_features(modalities)``.
    """
    width = n_features(modalities)
    if clf.n_features_in_ != width:
        raise ConfigError(
            "modalities",
            tuple(modalities),
            f"the memory expects {clf.n_features_in_} features, these give {width}",
        )


SERVICE_MODALITIES = (("joints",), ("joints", "tool_pose"))
"""The feature layouts the live service can serve (joints first: completion replays them)."""


def modalities_of(clf: MultiSDMClassifier, preferred: Sequence[str]) -> tuple[str, ...]:
    """The layout a fitted memory was built on: ``preferred`` if its width fits, else the one of
    :data:`SERVICE_MODALITIES` that does (a memory stored before the default changed keeps its
    own).

    Raises:
        ConfigError: No layout the service serves has the memory's width.
    """
    for mods in (tuple(preferred), *SERVICE_MODALITIES):
        if clf.n_features_in_ == n_features(mods):
            return mods
    check_memory(clf, preferred)  # raises, naming the widths
    return tuple(preferred)


def arm_classifier(
    modalities: Sequence[str], seed: int = 0, read: Sequence[str] | None = None
) -> MultiSDMClassifier:
    """An unfitted classifier for :func:`arm_features` columns with these modalities, the
    joints periodic.

    Args:
        modalities: Subset of :data:`MODALITIES`, joints first.
        seed: Its seed.
        read: State fields whose memories are read (block weight 1, Sect. 8.2.3); every other
            field is stored and completed but weighs nothing in recognition -- e.g.
            ``("tool_pos",)``: the task is read off where the tool goes, whatever the arm's
            posture and the tool's orientation, while the joints are kept for completion.
            ``None``: one block per modality (one block if there is one), all read.

    Raises:
        ConfigError: ``read`` names no field of ``modalities``.
    """
    if read is None:
        blocks = blocks_for(modalities) if len(modalities) > 1 else None
        return MultiSDMClassifier(seed=seed, blocks=blocks, periodic=periodic_for(modalities))
    fine = field_blocks(modalities)
    if not read or not set(read) <= set(fine):
        raise ConfigError("read", tuple(read), f"a non-empty subset of the fields {tuple(fine)}")
    weights = {name: 1.0 if name in read else 0.0 for name in fine}
    return MultiSDMClassifier(
        seed=seed, blocks=fine, weights=weights, periodic=periodic_for(modalities)
    )


def load_demos(
    directory: str | Path | None = None, modalities: Sequence[str] = ("joints",)
) -> list[Demo]:
    """Load the recorded data set (default: :func:`telesdm.protocol.dataset.default_dataset_dir`)
    as demonstrations of :func:`arm_features` columns.

    Args:
        directory: The data set folder.
        modalities: Which columns to use (see :func:`arm_features`).

    Raises:
        telesdm.protocol.dataset.DatasetError: No data set there.
    """
    trajs = load_dataset(directory or default_dataset_dir())
    return [
        Demo(arm_features(t, modalities), t.task, t.operator, t.skill == "skilled", t.rate_hz)
        for t in trajs
        if len(t.q) >= 2
    ]
