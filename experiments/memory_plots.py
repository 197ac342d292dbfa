"""PNG figures of ``telesdm eval memory``: Fig. 5.5, Fig. 5.8 and the cross-sequences.

Needs matplotlib (``pip install "telesdm[eval]"``); without it no figure is written.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from telesdm.experiments.memory_tables import THESIS_5_2

__all__ = ["write_plots"]

log = logging.getLogger(__name__)
COLOURS = {"arithmetic": "C0", "bitwise": "C1", "bitwise_levels": "C4", "sum": "C2"}


def write_plots(
    out: Path, damage: dict[str, Any], mode_rows: list[dict[str, Any]], cross: dict[str, Any]
) -> list[str]:
    """Write ``damage.png``, ``modes.png`` and ``cross_sequences.png``; returns the names."""
    try:
        import matplotlib  # optional: telesdm[eval]

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # optional: telesdm[eval]
    except ImportError:
        log.warning("matplotlib is not installed (pip install telesdm[eval]): no plots")
        return []
    rows = damage["rows"]
    levels = [r["erased_pct"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, (key, name) in enumerate(
        (("sdm_r0", "SDM r = 0"), ("sdm_r2", "SDM r = 2"), ("ram", "RAM"))
    ):
        ax.plot(levels, [r[key] for r in rows], marker="o", color=f"C{k}", label=name)
        thesis = [THESIS_5_2[p][k] for p in levels if p in THESIS_5_2]
        ax.plot(
            [p for p in levels if p in THESIS_5_2],
            thesis,
            ls="--",
            color=f"C{k}",
            alpha=0.6,
            label=f"{name}, thesis",
        )
    ax.set_xlabel("randomly erased hard locations (%)")
    ax.set_ylabel("stage of the first error (% of the trajectory)")
    ax.set_title("Memory damage (Table 5.2 / Fig. 5.5)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "damage.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8))
    labels = [f"{r['task'][:1]} {r['label'][:12]} r{r['radius']:g}" for r in mode_rows]
    for ax, key, title in zip(
        axes,
        ("closest", "mean", "errors", "active"),
        (
            "distance to closest HL",
            "mean distance to all HLs",
            "prediction errors per run",
            "locations active per read",
        ),
        strict=True,
    ):
        ax.bar(
            range(len(mode_rows)),
            [r[key] for r in mode_rows],
            color=[COLOURS[r["mode"]] for r in mode_rows],
        )
        ax.set_xticks(range(len(mode_rows)), labels, rotation=90, fontsize=6)
        ax.set_title(title, fontsize=9)
    fig.suptitle(
        "Operation modes (Table 5.3 / Fig. 5.8): C0 arithmetic, C1 bitwise (IEEE-754), "
        "C4 bitwise (levels), C2 sum code",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out / "modes.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(len(cross), 3, figsize=(12, 3.6 * len(cross)), squeeze=False)
    for r, (name, res) in enumerate(cross.items()):
        learnt = res["learnt"]
        a, b = learnt.var(axis=0).argsort()[::-1][:2]  # the two joints that move most
        for c, folds in enumerate((1, 3, 5)):
            ax = axes[r][c]
            ax.plot(learnt[:, a], learnt[:, b], color="0.7", lw=3, label="learnt")
            for key, colour in (("arithmetic", "C3"), ("kanerva", "C0")):
                run = res[key][folds] if key == "arithmetic" else res[key][folds]["runs"][0]
                if len(run["states"]):
                    ax.plot(run["states"][:, a], run["states"][:, b], color=colour, lw=1, label=key)
            ax.set_title(f"{name}, {folds}-fold", fontsize=9)
            ax.set_xlabel(f"j{a + 1} (rad)")
            ax.set_ylabel(f"j{b + 1} (rad)")
        axes[r][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "cross_sequences.png", dpi=110)
    plt.close(fig)
    return ["damage.png", "modes.png", "cross_sequences.png"]
