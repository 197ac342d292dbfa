"""The operation modes of thesis Sect. 5.2.1 over the Eq. 5.2 arm state, one memory factory.

Four modes: arithmetic (reals, Euclidean, in quantisation steps), bitwise as the thesis has it
(the raw IEEE-754 bits of the doubles, 832 bits), bitwise over quantised levels (natural binary
of each field's level) and sum code. :class:`Modes` converts states to what each memory learns
and back, and builds the memories with the thesis' 10 000-location cap (Sect. 5.3.5).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from telesdm.memory.encoders import Encoder, Field
from telesdm.memory.sequence import SequenceMemory

__all__ = ["LABELS", "MODES", "THESIS_MAX_LOCATIONS", "Mode", "Modes"]

Mode = Literal["arithmetic", "bitwise", "bitwise_levels", "sum"]
MODES: tuple[Mode, ...] = ("arithmetic", "bitwise", "bitwise_levels", "sum")
LABELS = {
    "arithmetic": "arithmetic",
    "bitwise": "bitwise (IEEE-754)",
    "bitwise_levels": "bitwise (levels)",
    "sum": "sum code",
}
THESIS_MAX_LOCATIONS = 10_000
"""The memory size N' the thesis fixed before its mode experiments (Sect. 5.3.5)."""


class Modes:
    """The operation modes over one list of fields (Eq. 5.2).

    Args:
        fields: The state's fields (``experiments.motions.state_fields``); ``seq_id`` and ``i``
            must be ``raw="uint32"`` fields for the 832-bit IEEE-754 vector.
        cue: Names of the fields a read compares (the partial cue); default all but
            ``seq_id`` and ``i``.
    """

    def __init__(self, fields: list[Field], cue: tuple[str, ...] | None = None) -> None:
        self.fields = fields
        names = [f.name for f in fields]
        cue = tuple(n for n in names if n not in ("seq_id", "i")) if cue is None else cue
        self.cue = np.array([1.0 if n in cue else 0.0 for n in names])  # (n_fields,)
        self.low = np.array([f.low for f in fields])
        self.step = np.array([(f.high - f.low) / (f.levels - 1) for f in fields])
        self.encoders = {
            "bitwise": Encoder(fields, code="ieee754"),
            "bitwise_levels": Encoder(fields, code="binary"),
            "sum": Encoder(fields, code="sum"),
        }

    def levels(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """States in quantisation steps (not rounded), shape of ``states``."""
        return (states - self.low) / self.step

    def cue_levels(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """The compared fields in quantisation steps, shape (..., n_cue): where a state is."""
        return self.levels(states)[..., self.cue > 0]

    def to_memory(self, mode: Mode, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """What a memory of ``mode`` learns and is read with.

        Arithmetic: reals in quantisation-step units (not rounded); bitwise: the doubles as
        they are (their raw bits are the address); bitwise levels and sum code: grid values.
        """
        if mode == "bitwise":
            return np.asarray(states, dtype=np.float64)
        if mode == "arithmetic":
            return self.levels(states)
        return self.low + np.rint(self.levels(states)) * self.step

    def from_memory(self, mode: Mode, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Inverse of :meth:`to_memory` for a memory's output: state units (rad, m, ...)."""
        return self.low + values * self.step if mode == "arithmetic" else values

    def n_bits(self, mode: Mode) -> int:
        """Vector bits: the encoder's width, or 832 for the arithmetic mode's doubles."""
        return self.encoders["bitwise" if mode == "arithmetic" else mode].n_bits

    def memory(
        self,
        mode: Mode,
        radius: float | None,
        *,
        min_active: int = 1,
        k_active: int | None = None,
        folds: int = 1,
        seed: int = 0,
        fallback: Literal["nearest", "none"] = "nearest",
        storage: Literal["bit", "counter"] = "bit",
        max_locations: int = THESIS_MAX_LOCATIONS,
    ) -> SequenceMemory:
        """An empty memory of ``mode`` (radius in steps, or bits for the binary modes)."""
        common: dict[str, Any] = dict(
            folds=folds,
            radius=radius,
            k_active=k_active,
            min_active=min_active,
            seed=seed,
            fallback=fallback,
            max_locations=max_locations,
            weights=self.cue,
        )
        n = len(self.fields)
        if mode == "arithmetic":
            return SequenceMemory(n, mode="arithmetic", **common)
        enc = self.encoders[mode]
        return SequenceMemory(n, mode="binary", encoder=enc, storage=storage, **common)

    def distinct(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """Drop states equal to their predecessor on the compared grid (standstill samples).

        A standing arm repeats its state, and predicting an identical state is an error by
        the thesis' definition; ``i`` is renumbered afterwards.
        """
        lv = np.rint(self.cue_levels(states))
        keep = np.concatenate([[True], np.any(lv[1:] != lv[:-1], axis=1)])
        out = states[keep].copy()
        out[:, -1] = np.arange(len(out))
        return out
