"""Benchmark the live room localiser over the base's scripted tour (``--scene office``).

The same captures the live base publishes -- its tour of the office on a test day, doors open,
no people -- taken every ``--step-s`` of tour time, without the bus (the live pipeline is the
same code: ``capture``, ``crossmodal_vector``, the localiser's ``theta``). Each scan in a place
(``BaseState.room``) is read by the multi-SDM of ``telesdm localise`` (sum code, radius 0,
vision weight 60, Table 8.1's training visits, the evidence rule) and, on the same features, by
the Euclidean and Manhattan nearest neighbours (the baselines) under both crossmodal rules: the
weighted vector (``NN (euclidean)``, ``NN (manhattan)``, as before) and the evidence rule (``NN
(euclidean, evidence rule)``, ...: the two partial cues' errors added with the weights of the
mean over the variance of each cue's leave-one-day-out margin, fitted on the NN's own margins
over the same training days, as the SDM's are on its own). Scores by where on the tour the
scan was taken: turning at a capture point, within 1 m of it, anywhere in the place.

Usage::

    python benchmarks/bench_tour.py                  # 18 rooms, the 609 s tour, ~2-5 min
    python benchmarks/bench_tour.py --quick          # the 8 rooms of --quick, 3 days each

Prints a table, then one JSON line: per localiser ``{"turning", "near", "in_place"}``, the
weights of each evidence rule (``evidence_weights``), ``n_scans``, ``sdm_read_ms``,
``seconds``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from telesdm.mobile.layout import HALLWAY_REACH_M, ROOMS, SIMILAR_ROOMS, place_of
from telesdm.mobile.localisation import NearestNeighbourRooms
from telesdm.mobile.localiser_file import train_rooms
from telesdm.mobile.tour import Tour
from telesdm.mobile.visits import Sensing, capture, crossmodal_vector, modality_blocks
from telesdm.mobile.world import OfficeWorld
from telesdm.server.mobile_base import tour_rooms

PHASES = ("turning at the capture point", f"within {HALLWAY_REACH_M:g} m of it", "in the place")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="office seed")
    ap.add_argument("--day", type=int, default=1000, help="the tour's day (a test day)")
    ap.add_argument("--step-s", type=float, default=0.5, help="tour seconds between captures")
    ap.add_argument("--quick", action="store_true", help="8 rooms, 3 training days")
    args = ap.parse_args()
    t0 = time.perf_counter()
    names = SIMILAR_ROOMS if args.quick else ()
    rooms = tour_rooms(tuple(names))
    sensing = Sensing()
    cap_xy = {r.name: r.capture_xy_m for r in ROOMS}
    with OfficeWorld(seed=args.seed) as world:
        trained = train_rooms(world, sensing, rooms, days=3 if args.quick else None)
        sdm = trained.localiser(sensing)
        blocks = modality_blocks(sensing)
        nns = {
            f"NN ({metric})": NearestNeighbourRooms(blocks, vision_weight=60.0, metric=metric).fit(
                trained.X, trained.y
            )
            for metric in ("euclidean", "manhattan")
        }
        if trained.combine == "evidence":  # the SDM's rule, on the same training days
            nns |= {
                f"NN ({metric}, evidence rule)": NearestNeighbourRooms(
                    blocks, vision_weight=60.0, metric=metric, combine="evidence"
                ).fit(trained.X, trained.y, days=trained.days)
                for metric in ("euclidean", "manhattan")
            }
        world.set_day(args.day)
        world.clear_people()
        for room in ROOMS:
            world.set_door(room.name, True)
        tour = Tour(rooms)
        rng = np.random.default_rng([args.seed, args.day, 7])
        known = set(trained.rooms)
        rows: list[tuple[str, np.ndarray, int]] = []  # truth, vector, phase (0, 1, 2)
        for t in np.arange(0.0, tour.duration_s, args.step_s):
            pose = tour.pose_at(t)
            truth = place_of(pose.x_m, pose.y_m)
            if truth not in known:
                continue
            c = capture(world, sensing, pose, rng)
            x = crossmodal_vector(sensing, c.ranges, c.heading_deg, c.slices)
            near = np.hypot(pose.x_m - cap_xy[truth][0], pose.y_m - cap_xy[truth][1])
            phase = 0 if tour.leg_at(t).spin_at else (1 if near <= HALLWAY_REACH_M else 2)
            rows.append((truth, x, phase))
    X = np.stack([x for _, x, _ in rows])
    y = np.array([r for r, _, _ in rows])
    phase = np.array([p for _, _, p in rows])
    t_read = time.perf_counter()
    preds = {"multi-SDM (telesdm localise)": sdm.predict(X)}
    read_ms = (time.perf_counter() - t_read) / len(X) * 1e3
    preds |= {name: nn.predict(X) for name, nn in nns.items()}
    masks = [phase == 0, phase <= 1, phase <= 2]
    print(
        f"# {len(tour.rooms)} rooms, tour {tour.duration_s:.0f} s on day {args.day}, "
        f"{len(y)} scans in a place ({args.step_s:g} s apart), {len(trained.y)} training visits, "
        f"crossmodal rule of the SDM: {trained.combine}"
    )
    print(f"{'right room, share of scans':<34}" + "".join(f"{p:>32}" for p in PHASES))
    print(f"{'(scans)':<34}" + "".join(f"{int(m.sum()):>32}" for m in masks))
    out: dict[str, object] = {}
    for name, pred in preds.items():
        shares = [float(np.mean(pred[m] == y[m])) if m.any() else float("nan") for m in masks]
        print(f"{name:<34}" + "".join(f"{s:>32.3f}" for s in shares))
        out[name] = dict(zip(("turning", "near", "in_place"), shares, strict=True))
    sdm_all = out["multi-SDM (telesdm localise)"]["in_place"]  # type: ignore[index]
    for nn in [n for n in nns if n.startswith("NN (euclidean")]:
        nn_all = out[nn]["in_place"]  # type: ignore[index]
        print(f"multi-SDM / {nn}, in the place: {sdm_all / nn_all:.3f}")
    weights = {"multi-SDM (telesdm localise)": getattr(sdm, "evidence_", None)}
    weights |= {n: nn.evidence_ for n, nn in nns.items() if nn.combine == "evidence"}
    for name, w in weights.items():
        if w is not None:
            print(f"evidence weights, {name}: laser {w['laser']:.4g}, vision {w['vision']:.4g}")
    print(f"SDM read: {read_ms:.0f} ms per scan")
    out |= {
        "evidence_weights": weights,
        "n_scans": len(y),
        "sdm_read_ms": read_ms,
        "seconds": time.perf_counter() - t0,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
