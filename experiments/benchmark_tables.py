"""The Benchmarks tables of ``telesdm eval intention``: every row beside its baselines.

:func:`print_benchmarks` prints, per benchmark, the multi-SDM against Θ alone, the nearest
location alone, 1-NN DTW and 1-NN Euclid; :func:`print_cross` experiment F's train x test grid;
:func:`belief_plots` the true task's belief and probability over the run, one line per operator
kind (needs matplotlib).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from telesdm.experiments.benchmarks import Run

__all__ = ["JSON_FIELDS", "belief_plots", "print_benchmarks", "print_cross", "rounded"]

JSON_FIELDS = (
    "n_test",
    "acc_10",
    "dtw_acc_10",
    "euclid_acc_10",
    "theta_acc_10",
    "nearest_acc_10",
    "acc_30",
    "dtw_acc_30",
    "acc_100",
    "dtw_acc_100",
    "euclid_acc_100",
    "theta_acc_100",
    "nearest_acc_100",
    "hm",
    "hm_dtw",
    "hm_euclid",
    "earliness",
    "brier_10",
    "brier_10_dtw",
    "decided_rate",
    "wrong_decided_rate",
    "median_time_to_correct",
    "fit_s",
)
"""The figures kept per benchmark in the JSON line (:func:`telesdm.experiments.benchmarks.summary`)."""


def rounded(figures: dict[str, float]) -> dict[str, float | None]:
    """The :data:`JSON_FIELDS` of ``figures``, rounded to 4 digits (``None`` where absent)."""
    out: dict[str, float | None] = {}
    for k in JSON_FIELDS:
        v = figures.get(k)
        out[k] = None if v is None or not np.isfinite(v) else round(float(v), 4)
    return out


def _p(v: float | None) -> str:
    return "     -" if v is None or not np.isfinite(v) else f"{100 * v:5.1f}%"


def print_benchmarks(results: dict[str, dict[str, float]]) -> None:
    """One block of rows per benchmark: accuracy at 10 % and 100 % by method, then the commit
    rules (HM, decided, wrong decisions) and the Brier score at 10 %."""
    print("\n## Benchmarks: accuracy at 10 % / 100 % of the run (same folds for every method)")
    head = f"{'benchmark':<30}{'n':>5}  {'multi-SDM':>13}  {'Θ alone':>13}  {'nearest':>13}"
    print(head + f"  {'1-NN DTW':>13}  {'1-NN Euclid':>13}")
    for name, r in results.items():
        cells = [
            f"{_p(r.get(f'{m}acc_10'))} {_p(r.get(f'{m}acc_100'))}"
            for m in ("", "theta_", "nearest_", "dtw_", "euclid_")
        ]
        print(f"{name:<30}{int(r.get('n_test', 0)):>5}  " + "  ".join(cells))
    print("\n## Benchmarks: commit rule and probabilities")
    print(
        f"{'benchmark':<30} {'HM':>6} {'HM DTW':>7} {'HM Eucl':>7}  {'decided':>7} "
        f"{'wrong':>6} {'earl.':>6}  {'Brier@10':>8} {'DTW-soft':>8}  {'fit s':>6}"
    )
    for name, r in results.items():
        print(
            f"{name:<30} {r.get('hm', np.nan):6.3f} {r.get('hm_dtw', np.nan):7.3f} "
            f"{r.get('hm_euclid', np.nan):7.3f}  {_p(r.get('decided_rate'))} "
            f"{_p(r.get('wrong_decided_rate'))} {_p(r.get('earliness'))}  "
            f"{r.get('brier_10', np.nan):8.3f} {r.get('brier_10_dtw', np.nan):8.3f}  "
            f"{r.get('fit_s', np.nan):6.1f}"
        )


def print_cross(cells: dict[tuple[str, str], dict[str, float]]) -> None:
    """Experiment F: rows train on one kind, columns test on another; each cell multi-SDM /
    1-NN DTW accuracy at 10 % and at 100 %."""
    kinds = sorted({k for cell in cells for k in cell})
    print("\n## Experiment F: train on one operator kind, test on another")
    print("cell: multi-SDM / 1-NN DTW at 10 %, then at 100 %")
    corner = "train \\ test"
    print(f"{corner:<14}" + "".join(f"{k:>30}" for k in kinds))
    for a in kinds:
        row = []
        for b in kinds:
            r = cells.get((a, b))
            row.append(
                "-"
                if r is None
                else f"{_p(r.get('acc_10'))}/{_p(r.get('dtw_acc_10'))} "
                f"{_p(r.get('acc_100'))}/{_p(r.get('dtw_acc_100'))}"
            )
        print(f"{a:<14}" + "".join(f"{c:>30}" for c in row))


def belief_plots(folder: Path, within: dict[str, list[Run]], cross: dict[str, list[Run]]) -> None:
    """``belief_populations.png``: the true task's belief (Eq. 8.5) and probability over the
    run, median and quartiles per operator kind, within the kind (leave one subject out, solid)
    and from the other kinds (experiment F, dashed)."""
    try:
        import matplotlib  # optional: telesdm[eval]

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # optional: telesdm[eval]
    except ImportError:
        print("plots: matplotlib is not installed; skipped")
        return
    folder.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, kind in enumerate(sorted(set(within) | set(cross))):
        c = colours[i % len(colours)]
        for runs, style, what in ((within.get(kind), "-", "LOSO"), (cross.get(kind), "--", "F")):
            if not runs:
                continue
            for ax, key in zip(axes, ("belief", "proba"), strict=True):
                v = np.array([getattr(r, key) for r in runs])  # (n_runs, 50)
                prog = np.linspace(0, 100, v.shape[1])
                q1, med, q3 = np.percentile(v, [25, 50, 75], axis=0)
                ax.plot(prog, med, style, color=c, label=f"{kind} ({what})")
                if style == "-":
                    ax.fill_between(prog, q1, q3, color=c, alpha=0.15)
    axes[0].set_ylabel("belief of the true task (Eq. 8.5)")
    axes[1].set_ylabel("probability of the true task")
    for ax in axes:
        ax.set_xlabel("progress of the run in %")
    axes[1].legend(fontsize=7)
    fig.suptitle("Belief over time per operator kind (median, quartiles)")
    fig.tight_layout()
    fig.savefig(folder / "belief_populations.png", dpi=120)
    plt.close("all")
    print(f"belief plot written to {folder / 'belief_populations.png'}")
