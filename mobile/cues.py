"""The arithmetic of partial cues (Sect. 8.2.3) and of Eq. 8.5, shared by the localisers.

A crossmodal vector is a laser portion and a vision portion (``blocks``); a cue is either
portion alone or both, weighted per dimension (:func:`cue_weights`, the balance by length of
:func:`balanced_vision_weight`). What a room's memory recalls is an error per room, the beliefs
of Eq. 8.5 follow from it (:func:`belief`), and the evidence rule weights the two partial
cues by how reliably they separated the rooms on held-out visits (:func:`margins`,
:func:`evidence_weights`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telesdm.errors import ConfigError

__all__ = [
    "CUES",
    "MODALITIES",
    "Cue",
    "balanced_vision_weight",
    "belief",
    "cue_weights",
    "evidence_weights",
    "margins",
]

Cue = Literal["laser", "vision", "crossmodal"]
CUES: tuple[Cue, ...] = ("laser", "vision", "crossmodal")
MODALITIES: tuple[Cue, ...] = ("laser", "vision")


def belief(theta: ArrayLike) -> NDArray[np.float64]:
    """Eq. 8.5: ``Psi_i = (sum_j theta_j - theta_i) / sum_k (sum_j theta_j - theta_k)``.

    Args:
        theta: Errors of the l SDMs, shape (l,) or (n, l); smaller is better.

    Returns:
        Beliefs of the same shape, each row summing to 1 (uniform if every error is 0).

    >>> belief([1.0, 3.0]).tolist()
    [0.75, 0.25]
    """
    t = np.asarray(theta, dtype=np.float64)
    total = t.sum(axis=-1, keepdims=True)
    num = total - t
    den = num.sum(axis=-1, keepdims=True)
    uniform = np.full_like(t, 1.0 / t.shape[-1])
    return np.divide(num, den, out=uniform, where=den > 0)


def balanced_vision_weight(blocks: Mapping[str, slice]) -> float:
    """The vision weight at which neither modality dominates by length.

    Each modality is scaled to unit spread, so a portion's share of the squared distance grows
    with its number of dimensions; weighting vision by ``n_laser / n_vision`` (722 / 36 = 20.06)
    gives both portions the same total spread (the thesis' "20 times", Sect. 8.2.3).

    >>> balanced_vision_weight({"laser": slice(0, 722), "vision": slice(722, 758)})
    20.055555555555557
    """
    n = {k: sl.stop - sl.start for k, sl in blocks.items()}
    return n["laser"] / n["vision"]


def cue_weights(
    blocks: Mapping[str, slice],
    n_features: int,
    cue: Cue,
    vision_weight: float,
    *,
    spread: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Per-dimension weights of a (partial) cue.

    The laser portion has weight 1 per dimension, the vision portion ``vision_weight``; a
    unimodal cue zeroes the other portion. With ``spread`` (per-dimension variance of the
    scaled training vectors) a partial cue is rescaled so that its expected squared distance
    equals the crossmodal cue's: one activation radius then means the same for every cue.

    Args:
        blocks: ``{"laser": slice, "vision": slice}`` (:func:`~telesdm.mobile.visits.modality_blocks`).
        n_features: Length of the crossmodal vector.
        cue: ``"laser"``, ``"vision"`` or ``"crossmodal"``.
        vision_weight: Weight of the vision portion (the thesis: 60).
        spread: Optional per-dimension variance, shape (n_features,).

    Returns:
        Array of shape (n_features,).
    """
    if cue not in CUES:
        raise ConfigError("cue", cue, f"expected one of {list(CUES)}")
    full = np.zeros(n_features)
    full[blocks["laser"]] = 1.0
    full[blocks["vision"]] = vision_weight
    w = full.copy()
    if cue == "laser":
        w[blocks["vision"]] = 0.0
    elif cue == "vision":
        w[blocks["laser"]] = 0.0
    if spread is not None and cue != "crossmodal" and np.any(w > 0):
        w *= float(np.dot(full, spread) / np.dot(w, spread))
    return w


def margins(theta: NDArray[np.float64], true: NDArray[np.intp]) -> NDArray[np.float64]:
    """Per trigger: the error of the best wrong room minus the true room's (> 0: right)."""
    n = np.arange(len(theta))
    wrong = np.array(theta, dtype=np.float64)
    wrong[n, true] = np.inf
    return wrong.min(axis=1) - theta[n, true]


def evidence_weights(margin: Mapping[str, ArrayLike]) -> dict[str, float]:
    """Each modality's weight in the crossmodal error: ``mean(m) / var(m)`` of its margins.

    A partial cue's margin ``m`` (the best wrong room's error minus the true room's, on
    triggers the memory has not learnt) says how reliably it separates the rooms: its mean is
    the evidence, its variance the noise. Adding independent, normally distributed evidences
    with the weights ``mean / var`` maximises the mean over the spread of the summed margin
    (inverse-variance weighting); the weights do not depend on a modality's unit or length. A
    modality whose mean margin is not positive gets weight 0; if none is positive, all get 1.

    Args:
        margin: ``{"laser": margins, "vision": margins}`` (non-finite values are ignored).

    Returns:
        ``{"laser": w_laser, "vision": w_vision}``.

    >>> evidence_weights({"laser": [1.0, 3.0], "vision": [1.0, 1.5]})
    {'laser': 2.0, 'vision': 20.0}
    """
    out: dict[str, float] = {}
    for k, m in margin.items():
        m = np.asarray(m, dtype=np.float64)
        m = m[np.isfinite(m)]
        if len(m) < 2 or not m.mean() > 0:
            out[k] = 0.0
            continue
        out[k] = float(m.mean() / max(float(m.var()), 1e-12 * m.mean() ** 2))
    if not any(v > 0 for v in out.values()):
        out = dict.fromkeys(out, 1.0)
    return out
