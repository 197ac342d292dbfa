"""Autonomous runs of a learnt arm trajectory with the robot in the loop (thesis Sect. 5.2).

The memory predicts the next state from the state the arm reports; the arm is commanded there
and reports its new state (:func:`~telesdm.experiments.motions.sense`), and so on. Each reported
state is placed on the learnt trajectory (the nearest learnt state on the quantisation grid); a
prediction that is not ahead of the current place is a prediction error, one behind it a step
back (Sect. 5.2.2, 6.4).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from telesdm.experiments.motions import sense
from telesdm.experiments.sdm_modes import Mode, Modes
from telesdm.kinematics import RobotModel
from telesdm.memory.sequence import SequenceMemory, locate

__all__ = ["Drive", "drive"]


@dataclass
class Drive:
    """What one autonomous run did.

    Attributes:
        positions: Place on the learnt trajectory after each prediction (reference index).
        errors: Numbers of the predictions that were errors (not ahead of the current place).
        steps_back: Numbers of the predictions that were steps back (behind the current place).
        first_error_stage: Place on the trajectory when the first error occurred, or the last
            place reached: the thesis' "stage" of Table 5.2.
        profiles: (closest, second-closest, mean) distance from each address the memory was
            read with to the hard locations (Eq. 5.5), when asked for.
        active: Locations each read activated.
        ms: Time per prediction, ms.
    """

    positions: list[int] = field(default_factory=list)
    errors: list[int] = field(default_factory=list)
    steps_back: list[int] = field(default_factory=list)
    first_error_stage: int = 0
    profiles: list[tuple[float, float, float]] = field(default_factory=list)
    active: list[int] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)


def drive(
    mem: SequenceMemory,
    modes: Modes,
    mode: Mode,
    states: NDArray[np.float64],
    start: int,
    n_steps: int,
    arm: tuple[RobotModel, np.random.Generator, float],
    *,
    window: int | None = 5,
    profile: int = 0,
    stop_at_first_error: bool = False,
) -> Drive:
    """Run ``mem`` from the learnt state ``states[start]`` for up to ``n_steps`` predictions.

    Args:
        mem: A memory that learnt ``modes.to_memory(mode, states)``.
        modes: The modes' conversions.
        mode: The memory's mode.
        states: The learnt trajectory, array of shape (n, 14), state units.
        start: Index of the first state.
        n_steps: Most predictions (a run also ends at the trajectory's last state).
        arm: ``(model, rng, noise_rad)`` of :func:`~telesdm.experiments.motions.sense`.
        window: Place each reported state within this many samples of the current place
            (tracking); None searches the whole trajectory, so a jump ahead counts as progress.
        profile: Record the distance profile and the active locations of the first
            ``profile`` reads' addresses (two extra scans per read).
        stop_at_first_error: End the run at its first prediction error.
    """
    ref = np.rint(modes.cue_levels(states))  # (n, n_cue) the places, on the grid
    model, rng, noise = arm
    out = Drive(first_error_stage=start)
    cur, pos = states[start], start
    for k in range(n_steps):
        address = modes.to_memory(mode, cur)
        if k < profile:
            out.profiles.append(mem.distance_profile(address))
            out.active.append(len(mem.activation(address)))
        t0 = time.perf_counter()
        pred = modes.from_memory(mode, mem.predict(address))
        out.ms.append(1e3 * (time.perf_counter() - t0))
        cur = sense(pred, cur, model, rng, noise)
        here = np.rint(modes.cue_levels(cur))
        new = locate(ref, here, around=None if window is None else pos, window=window)
        if new <= pos:
            out.errors.append(k)
        if new < pos:
            out.steps_back.append(k)
        if out.errors and len(out.errors) == 1 and out.errors[0] == k:
            out.first_error_stage = pos
            if stop_at_first_error:
                out.positions.append(new)
                return out
        pos = new
        out.positions.append(pos)
        if pos == len(states) - 1:
            break
    if not out.errors:
        out.first_error_stage = pos
    return out
