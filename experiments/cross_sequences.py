"""Sect. 5.2.3: 1-, 3- and 5-fold memories on the figure eight and the beckoning wave.

Two memories: arithmetic with the 3 nearest locations active (an average of three successors;
the arm replays predictions exactly), and Kanerva's folded memory as Fig. 5.6 draws it: sum code,
counters, r = 0 with the nearest-location fallback, the folds' counters summed and thresholded
(a majority vote), with the robot in the loop (each read at the sensed, noisy state).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from telesdm.experiments.motions import beckoning, figure_eight
from telesdm.kinematics import RobotModel
from telesdm.memory.encoders import Encoder, Field
from telesdm.memory.sequence import SequenceMemory

__all__ = ["cross_sequences", "reversals", "stuck_neighbours"]

ARITH_STEP_RAD = np.radians(0.5)
"""Units of the arithmetic memory: 0.5 deg, as the other experiments."""
KANERVA_STEP_RAD = np.radians(0.1)
"""Joint resolution of the sum code of the folded memory (the beckoning's two directions lie
up to 0.46 deg apart: a 0.5 deg grid would merge them)."""


def reversals(learnt: NDArray[np.float64], run: NDArray[np.float64]) -> int:
    """Direction changes of the learnt motion's most moving joint away from its extremes.

    A turn of that joint at less than 80 % of its learnt excursion from the mean is a reversal
    "in between" (Sect. 5.2.3: the arm changes its moving direction in between).
    """
    j = int(np.argmax(learnt.var(axis=0)))
    centre = float(learnt[:, j].mean())
    reach = 0.8 * float(np.max(np.abs(learnt[:, j] - centre)))
    w = run[:, j]
    moving = np.flatnonzero(np.diff(w) != 0)
    sign = np.sign(np.diff(w)[moving])
    turns = moving[1:][sign[1:] != sign[:-1]]  # index of the sample where it turned
    return int(np.sum(np.abs(w[turns] - centre) < reach))


def stuck_neighbours(
    q: NDArray[np.float64], state: NDArray[np.float64], n: int = 4
) -> dict[str, list[float]]:
    """The ``n`` learnt states nearest to ``state`` (rad) and the way each moves.

    Returns:
        ``{"distances": [...], "directions": [...]}``: distances in 0.5 deg units, and the sign
        of the most moving joint's velocity at each of them (+1 / -1).
    """
    j = int(np.argmax(q.var(axis=0)))
    d = np.linalg.norm(q - state, axis=1) / ARITH_STEP_RAD
    near = np.argsort(d)[:n]
    vel = np.gradient(q[:, j])
    return {
        "distances": [round(float(d[k]), 2) for k in near],
        "directions": [float(np.sign(vel[k])) for k in near],
    }


def _arithmetic(q: NDArray[np.float64], folds: int, seed: int) -> dict[str, Any]:
    x = q / ARITH_STEP_RAD
    mem = SequenceMemory(6, folds=folds, k_active=3, seed=seed)
    mem.learn(x)
    cue = 5  # the same first states for every memory; a k-fold one uses the last k
    run = mem.complete(x[:cue], 2 * len(x), reference=x, start_index=cue - 1, window=8)
    states = run.states * ARITH_STEP_RAD
    return {
        "stopped": run.stopped,
        "errors": len(run.errors),
        "reversals": reversals(q, np.vstack([q[:cue], states])),
        "states": states,
    }


def _kanerva(
    q: NDArray[np.float64],
    folds: int,
    model: RobotModel,
    noise_rad: float,
    seed: int,
) -> dict[str, Any]:
    fields = [
        Field(f"j{k + 1}", lo, hi, levels=int(np.ceil((hi - lo) / KANERVA_STEP_RAD)) + 1)
        for k, (lo, hi) in enumerate(zip(model.q_min, model.q_max, strict=True))
    ]
    low = np.array([f.low for f in fields])

    def grid(v: NDArray[np.float64]) -> NDArray[np.float64]:
        return low + np.rint((model.clip(v) - low) / KANERVA_STEP_RAD) * KANERVA_STEP_RAD

    enc = Encoder(fields, code="sum")
    mem = SequenceMemory(
        6, folds=folds, mode="binary", encoder=enc, storage="counter", radius=0, seed=seed
    )
    mem.learn(grid(q))
    rng = np.random.default_rng(seed)
    sensed = list(q[:5])
    preds: list[NDArray[np.float64]] = []
    stopped = "max_steps"
    near_end = float(np.median(np.linalg.norm(np.diff(q, axis=0), axis=1)))  # one sample, rad
    for _ in range(2 * len(q)):
        pred = mem.predict(np.array([grid(s) for s in sensed[-folds:]]))
        preds.append(pred)
        sensed.append(model.clip(pred + rng.normal(0.0, noise_rad, 6)))
        if np.linalg.norm(pred - q[-1]) < near_end:  # at the learnt end (its fixed point)
            stopped = "end"
            break
        if len(preds) > 3 and all(np.array_equal(pred, p) for p in preds[-4:-1]):
            stopped = "stuck"
            break
    run = np.asarray(preds)  # the memory's own outputs: the sensor noise is not a reversal
    return {"stopped": stopped, "reversals": reversals(q, np.vstack([q[:5], run])), "states": run}


def cross_sequences(
    model: RobotModel, noise_rad: float, seeds: int, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """Both memories, 1, 3 and 5 folds, on the figure eight and the beckoning wave.

    Returns:
        ``{motion: {"learnt": q, "learnt_reversals": int, "arithmetic": {k: run},
        "kanerva": {k: {"runs": [run, ...], "reversals": mean, "stuck", "clean", "ends":
        counts}}}}`` (clean: neither stuck nor reversed); a run has
        ``stopped``, ``reversals`` and ``states`` (rad); arithmetic runs also ``errors``.
    """
    motions = {"figure eight": figure_eight(), "beckoning": beckoning()}
    out: dict[str, dict[str, Any]] = {}
    for name, q in motions.items():
        res: dict[str, Any] = {
            "learnt": q,
            "learnt_reversals": reversals(q, q),
            "arithmetic": {},
            "kanerva": {},
        }
        for folds in (1, 3, 5):
            res["arithmetic"][folds] = _arithmetic(q, folds, seed)
            runs = [_kanerva(q, folds, model, noise_rad, seed + s) for s in range(seeds)]
            res["kanerva"][folds] = {
                "runs": runs,
                "reversals": float(np.mean([r["reversals"] for r in runs])),
                "stuck": sum(r["stopped"] == "stuck" for r in runs),
                "clean": sum(r["reversals"] == 0 and r["stopped"] != "stuck" for r in runs),
                "ends": sum(r["stopped"] == "end" for r in runs),
            }
        out[name] = res
    return out
