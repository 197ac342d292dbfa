"""Demonstrations for the intention experiments: the recorded data set or a synthetic stand-in.

:func:`load_demos` reads the 200-trajectory set of Table 7.1 recorded by ``telesdm record``
(:mod:`telesdm.protocol.dataset`) and turns each trajectory into the classifier's input, the joint
angles (the thesis' SDM works in the joint space of the commands), optionally with more
modalities (:func:`arm_features`). :func:`synthetic_demos` makes a set with the same structure
(operator ``A`` skilled with 20 runs per task, ``B``..``E`` unskilled with 5) from
:mod:`telesdm.experiments.synthetic`, for tests and for machines without the recordings.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.protocol.dataset import default_dataset_dir, load_dataset

__all__ = [
    "Demo",
    "arm_classifier",
    "arm_features",
    "blocks_for",
    "load_demos",
    "periodic_for",
]

MODALITIES = ("joints", "tool_pose", "stylus", "force")


@dataclass(frozen=True)
class Demo:
    """One demonstration.

    Attributes:
        x: Features, array of shape (n_steps, n_features).
        task: Task label.
        operator: Who demonstrated it (``"A"`` .. ``"E"``).
        skilled: Whether the operator is skilled.
    """

    x: np.ndarray
    task: str
    operator: str
    skilled: bool


def arm_features(traj: Any, modalities: Sequence[str] = ("joints",)) -> np.ndarray:
    """Feature array of a :class:`telesdm.protocol.dataset.Trajectory` (or an object with the
    same fields), columns in the order of :data:`~telesdm.intent.features.ARM_BLOCKS`.

    Args:
        traj: The trajectory.
        modalities: Subset of ``joints`` (q, 6), ``tool_pose`` (tool_pos 3 + tool_quat 4),
            ``stylus`` (stylus_pos 3 + stylus_quat 4), ``force`` (3).

    Returns:
        Array of shape (n_steps, n_features).
    """
    parts = {
        "joints": lambda: [traj.q],
        "tool_pose": lambda: [traj.tool_pos, traj.tool_quat],
        "stylus": lambda: [traj.stylus_pos, traj.stylus_quat],
        "force": lambda: [traj.force],
    }
    cols = [np.asarray(a, dtype=float) for m in modalities for a in parts[m]()]
    return np.concatenate(cols, axis=1)


def blocks_for(modalities: Sequence[str]) -> dict[str, tuple[int, ...]]:
    """Modality blocks (name -> columns) of :func:`arm_features` with these modalities."""
    widths = {"joints": 6, "tool_pose": 7, "stylus": 7, "force": 3}
    out, start = {}, 0
    for m in modalities:
        out[m] = tuple(range(start, start + widths[m]))
        start += widths[m]
    return out


def periodic_for(modalities: Sequence[str]) -> tuple[int, ...]:
    """Columns of :func:`arm_features` with these modalities that are angles (the joints, rad),
    for :class:`~telesdm.intent.classifier.MultiSDMClassifier`'s ``periodic``."""
    return tuple(blocks_for(modalities).get("joints", ()))


def arm_classifier(modalities: Sequence[str], seed: int = 0) -> MultiSDMClassifier:
    """An unfitted classifier for :func:`arm_features` columns with these modalities: one
    modality block each (one block if there is one modality), the joints periodic."""
    blocks = blocks_for(modalities) if len(modalities) > 1 else None
    return MultiSDMClassifier(seed=seed, blocks=blocks, periodic=periodic_for(modalities))


def load_demos(
    directory: str | Path | None = None, modalities: Sequence[str] = ("joints",)
) -> list[Demo]:
    """Load the recorded data set (default: :func:`telesdm.protocol.dataset.default_dataset_dir`).

    Args:
        directory: The data set folder.
        modalities: Which columns to use (see :func:`arm_features`).

    Raises:
        telesdm.protocol.dataset.DatasetError: No data set there.
    """
    trajs = load_dataset(directory or default_dataset_dir())
    return [
        Demo(arm_features(t, modalities), t.task, t.operator, t.skill == "skilled")
        for t in trajs
        if len(t.q) >= 2
    ]
