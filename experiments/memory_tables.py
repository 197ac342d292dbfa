"""The thesis' SDM tables on PA10 arm trajectories: Table 5.2, Table 5.3, Tables 6.1/6.2.

Each function learns the trajectories, runs them autonomously with the robot in the loop
(:func:`~telesdm.experiments.arm_runs.drive`) and returns plain rows; the thesis' own figures
are here beside them (``THESIS_*``). How each is measured: docs/memory.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from telesdm.experiments.arm_runs import Drive, drive
from telesdm.experiments.sdm_modes import LABELS, MODES, Mode, Modes
from telesdm.kinematics import RobotModel
from telesdm.memory.sequence import SequenceMemory

__all__ = [
    "THESIS_5_2",
    "THESIS_5_3",
    "THESIS_6_MANIPULATION",
    "damage_table",
    "manipulation_table",
    "mode_table",
]

THESIS_5_2 = {  # erased %: elapsed time till the first prediction error, SDM r = 0, r = 2, RAM
    0: (100.00, 100.00, 100.00),
    1: (79.11, 94.07, 53.89),
    2: (39.69, 68.70, 25.68),
    3: (30.12, 52.84, 22.84),
    4: (21.91, 57.59, 17.47),
    5: (27.72, 57.47, 7.41),
    6: (20.25, 47.47, 8.52),
    7: (16.05, 38.52, 4.63),
    8: (40.62, 28.64, 5.25),
    9: (15.43, 40.37, 7.72),
    10: (36.85, 37.04, 5.25),
    15: (46.48, 20.25, 3.09),
    20: (12.72, 18.95, 0.80),
    25: (70.49, 8.77, 1.23),
    30: (42.10, 33.70, 1.11),
    40: (30.86, 12.72, 0.37),
    50: (50.99, 30.74, 0.62),
    60: (11.98, 21.36, 0.37),
    70: (31.42, 21.17, 0.25),
    80: (21.48, 30.68, 0.12),
    90: (3.77, 21.79, 0.12),
    99: (38.52, 53.21, 0.00),
}
THESIS_5_3 = {  # the rows the thesis prints legibly (r = 10): N', closest, 2nd, mean, errors
    ("A", "arithmetic"): (495, 11.50, 17.60, 1142.67, 1),
    ("A", "bitwise"): (328, 1.23, 4.67, 58.89, 0),
    ("A", "sum"): (540, 8.37, 8.37, 1100.44, 0),
    ("B", "arithmetic"): (495, 9.93, 21.87, 1293.37, 0),
    ("B", "bitwise"): (328, 2.90, 7.77, 62.65, 0),
    ("B", "sum"): (540, 7.87, 7.87, 1170.62, 0),
}
THESIS_6_MANIPULATION = {  # copies: mode: closest, 2nd closest, average, errors, vector bits
    1: {
        "arithmetic": (86.40, 103.97, 1797.54, 0, 832),
        "bitwise": (14.17, 33.07, 63.52, 7, 832),
        "sum": (13.10, 82.40, 1274.55, 0, 22320),
    },
    5: {
        "arithmetic": (12.35, 14.4, 1275.30, 0, 832),
        "bitwise": (2.87, 6.03, 62.83, 0, 832),
        "sum": (12.67, 12.67, 1271.31, 0, 22320),
    },
}
Arm = tuple[RobotModel, float]  # the model and the sensor noise, rad


def _copy(mem: SequenceMemory) -> SequenceMemory:
    return SequenceMemory.from_state_dict(*mem.state_dict())


def _rng(*key: int) -> np.random.Generator:
    return np.random.default_rng(list(key))


def damage_table(
    modes: Modes,
    traj: NDArray[np.float64],
    levels: tuple[int, ...],
    runs: int,
    seed: int,
    arm: Arm,
) -> dict[str, Any]:
    """Table 5.2: where the first prediction error occurs with a share of locations erased.

    Sum-code memories (SDM r = 0, SDM r = 2 with F = 2, a RAM) learn ``traj``; each damage
    seed erases a share of the locations; the run starts at the first state. ``stage``: the
    place on the trajectory (%) when the first error occurs, a jump ahead counting as progress
    (the thesis' "at which stage"); ``predictions``: the correct predictions before it (% of
    the steps). Per level, for SDM r = 0 (three seeds), ``p_error``: the share of learnt states
    from which a read errs, and given that the state's own location was erased
    (``p_error_erased``). The arm
    replays each prediction exactly (``arm``'s noise is not used): the damage alone is tested.
    """
    model, noise = arm[0], 0.0
    n = len(traj)
    x = modes.to_memory("sum", traj)
    kinds = {
        "sdm_r0": modes.memory("sum", 0, seed=seed),
        "sdm_r2": modes.memory("sum", 2, min_active=2, seed=seed),
        "ram": modes.memory("sum", 0, seed=seed, fallback="none"),
    }
    for mem in kinds.values():
        mem.learn(x)
    rows = []
    for pct in levels:
        row: dict[str, Any] = {"erased_pct": pct}
        for name, mem in kinds.items():
            stages, preds, diag = [], [], []
            for run in range(runs if pct else 1):
                hurt = _copy(mem)
                hurt.damage(pct / 100, seed=seed * 1000 + run)
                arm_run = (model, _rng(seed, pct, run), noise)
                d = drive(
                    hurt,
                    modes,
                    "sum",
                    traj,
                    0,
                    2 * n,
                    arm_run,
                    window=None,
                    stop_at_first_error=True,
                )
                stages.append(100.0 * d.first_error_stage / (n - 1))
                ok = d.errors[0] if d.errors else len(d.positions)
                preds.append(100.0 * min(ok, n - 1) / (n - 1))
                if name == "sdm_r0" and run < 3:  # three seeds suffice for the shares
                    diag.append(_erring_states(hurt, modes, traj))
            row[name] = round(float(np.mean(stages)), 2)
            row[f"{name}_predictions"] = round(float(np.mean(preds)), 2)
            if diag:
                row["p_error"] = round(float(np.mean([a for a, _ in diag])), 4)
                erased = [b for _, b in diag if b is not None]
                row["p_error_erased"] = round(float(np.mean(erased)), 3) if erased else None
        rows.append(row)
    return {"locations": {k: m.n_locations for k, m in kinds.items()}, "rows": rows}


def _erring_states(
    mem: SequenceMemory, modes: Modes, traj: NDArray[np.float64]
) -> tuple[float, float | None]:
    """Share of learnt states whose read is not ahead of them, overall and among the states
    whose own location is gone (None if none is)."""
    ref = np.rint(modes.cue_levels(traj))
    err, gone = [], []
    for k in range(len(traj) - 1):
        address = modes.to_memory("sum", traj[k])
        pred = modes.from_memory("sum", mem.predict(address))
        new = int(np.argmin(np.linalg.norm(ref - np.rint(modes.cue_levels(pred)), axis=1)))
        err.append(new <= k)
        gone.append(mem.nearest_distance(address) > 0)
    e, g = np.array(err), np.array(gone)
    return float(e.mean()), (float(e[g].mean()) if g.any() else None)


def _row(d_list: list[Drive]) -> dict[str, float]:
    prof = np.array([p for d in d_list for p in d.profiles])  # (n_reads, 3)
    return {
        "closest": float(prof[:, 0].mean()),
        "second": float(prof[:, 1].mean()),
        "mean": float(prof[:, 2].mean()),
        "active": float(np.mean([a for d in d_list for a in d.active])),
        "ms": float(np.median([t for d in d_list for t in d.ms])),
    }


def mode_table(
    modes: Modes,
    tasks: dict[str, NDArray[np.float64]],
    radii: tuple[float, float],
    predictions: int,
    runs: int,
    seed: int,
    arm: Arm,
) -> list[dict[str, Any]]:
    """Table 5.3: distances, errors and time per prediction for each mode, radius and task.

    All tasks in one memory per mode and radius (F = 2); ``runs`` runs of ``predictions``
    predictions from random states of each task; the distances are those of each address the
    memory is read with (the sensed state) to the hard locations (Eq. 5.5 for the mean).
    """
    model, noise = arm
    rows = []
    for radius in radii:
        for mode in MODES:
            mem = modes.memory(mode, radius, min_active=2 if radius else 1, seed=seed)
            for t in tasks.values():  # all tasks in one memory: confusion between them counts
                mem.learn(modes.to_memory(mode, t))
            rng = np.random.default_rng(seed)
            for name, x in tasks.items():
                drives = []
                for run in range(runs):
                    start = int(rng.integers(0, max(1, len(x) - predictions)))
                    arm_run = (model, _rng(seed, int(radius), run), noise)
                    drives.append(
                        drive(mem, modes, mode, x, start, predictions, arm_run, profile=predictions)
                    )
                rows.append(
                    {
                        "task": name,
                        "mode": mode,
                        "label": LABELS[mode],
                        "radius": radius,
                        "locations": mem.n_locations,
                        **_row(drives),
                        "errors": float(np.mean([len(d.errors) for d in drives])),
                        "vector_bits": modes.n_bits(mode),
                    }
                )
    return rows


def manipulation_table(
    modes: Modes,
    traj: NDArray[np.float64],
    radius: float,
    copies: int,
    runs: int,
    n_ops: int,
    seed: int,
    arm: Arm,
) -> dict[Mode, dict[str, Any]]:
    """Tables 6.1 (1 copy, r = 10) / 6.2 (5 copies, r = 15), the manipulation domain.

    One sequence learnt with ``copies`` locations per datum. One copy: every datum its own
    location and a read returns the closest one (the thesis: "a conventional random-access
    memory ... retrieving the closest physical address"; the radius is nominal). Five: F = 5
    locations within ``radius`` per datum and a read averages the 5 nearest within it. Runs
    from the first state to the end, addressed by the joint angles alone (``modes`` with a
    joint cue); distances of the first ``n_ops`` reads of each run; errors: steps back per run.
    """
    model, noise = arm
    out: dict[Mode, dict[str, Any]] = {}
    for mode in MODES:
        r_mem = None if copies == 1 else radius
        mem = modes.memory(mode, r_mem, min_active=copies, k_active=copies, seed=seed)
        mem.learn(modes.to_memory(mode, traj))
        drives = [
            drive(
                mem,
                modes,
                mode,
                traj,
                0,
                2 * len(traj),
                (model, _rng(seed, copies, r), noise),
                profile=n_ops,
            )
            for r in range(runs)
        ]
        out[mode] = {
            **_row(drives),
            "errors": float(np.mean([len(d.steps_back) for d in drives])),
            "reached_end": float(np.mean([d.positions[-1] == len(traj) - 1 for d in drives])),
            "locations": mem.n_locations,
            "vector_bits": modes.n_bits(mode),
        }
    return out
