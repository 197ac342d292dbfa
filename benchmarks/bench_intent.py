"""Online intention tracking latency and fit time of the multi-SDM classifier.

Usage::

    python benchmarks/bench_intent.py                 # 5 tasks, 200 trajectories (Table 7.1)
    python benchmarks/bench_intent.py --data ~/.cache/telesdm/dataset
    python benchmarks/bench_intent.py --n 40          # quick

Fits :class:`telesdm.intent.MultiSDMClassifier` on ``--n`` trajectories (the recorded data set if
``--data`` is given or the default cache holds one, else the synthetic stand-in) and times
``tracker.update(x_t)`` over every sample of held-out trajectories; then the same on synthetic
sets of 5 / 30 / 100 tasks x 6 demonstrations x 100 samples (``--scale``), the fit including the
cross-validated reading and calibration. Baseline in the same run: one 1-NN DTW query of the
prefix against the same training set (what a DTW early classifier pays per new sample). Every
fit runs in a process that has fitted once before (numba's kernels loaded). Prints tables, then
one JSON line with ``update_p50_ms``, ``update_p99_ms``, ``fit_s`` and, per scale N,
``fit_s_N``, ``fit_cpu_s_N`` (process CPU time: what survives a loaded machine),
``update_p99_ms_N``, ``update_p50_ms_N``, ``update_cpu_p99_ms_N`` and ``dtw_query_p50_ms_N``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from telesdm.experiments.baselines import NearestDTW
from telesdm.experiments.synthetic import make_tasks, synthetic_demos
from telesdm.intent.arm import Demo, load_demos, periodic_for
from telesdm.intent.classifier import MultiSDMClassifier


def _demos(path: str | None) -> tuple[list[Demo], str]:
    try:
        return load_demos(path), "recorded"
    except Exception:
        return synthetic_demos(0), "synthetic"


SCALES = (5, 30, 100)
"""Task counts of the scale series."""


def _resampled(X: list[np.ndarray], n: int = 100) -> list[np.ndarray]:
    return [x[np.linspace(0, len(x) - 1, n).round().astype(int)] for x in X]


def _track_times(clf: MultiSDMClassifier, X: list[np.ndarray]) -> tuple[list[float], list[float]]:
    """Wall and CPU milliseconds of every ``tracker.update`` over the samples of ``X``."""
    wall, cpu = [], []
    for x in X:
        tracker = clf.tracker()
        for row in x:
            t, c = time.perf_counter(), time.thread_time()
            tracker.update(row)
            cpu.append((time.thread_time() - c) * 1e3)
            wall.append((time.perf_counter() - t) * 1e3)
    return wall, cpu


def _dtw_query_ms(X: list[np.ndarray], y: list[str], queries: list[np.ndarray]) -> float:
    """Median milliseconds of one 1-NN DTW query of a prefix against every series of ``X``."""
    dtw = NearestDTW()
    dtw.fit(X[:2], y[:2])  # the scales only; the bank is set below (no leave-one-out tau)
    dtw.X_ = [dtw._prep(x) for x in X]
    dtw.y_ = np.array(y)
    out = []
    for q in queries:
        for frac in (0.25, 0.5, 0.75):
            t = time.perf_counter()
            dtw._distances(q[: max(2, int(frac * len(q)))])
            out.append((time.perf_counter() - t) * 1e3)
    return float(np.median(out))


def scale_series(scales: tuple[int, ...] = SCALES) -> dict[str, float]:
    """Fit and update cost on synthetic tasks x 6 demonstrations x 100 samples per scale."""
    out: dict[str, float] = {}
    print(
        f"\n{'tasks':>6}{'fit s':>9}{'fit cpu s':>11}{'update p50':>12}{'p99':>9}{'cpu p99':>9}"
        f"{'DTW query':>11}"
    )
    for n in scales:
        X, y = make_tasks(6, n_tasks=n, seed=0)
        X = _resampled(X)
        Xt, _ = make_tasks(1, n_tasks=n, seed=1)
        Xt = _resampled(Xt)[:30]
        t0, c0 = time.perf_counter(), time.process_time()
        clf = MultiSDMClassifier(seed=0).fit(X, list(y))
        fit_s, fit_cpu = time.perf_counter() - t0, time.process_time() - c0
        wall, cpu = _track_times(clf, Xt)
        d50 = _dtw_query_ms(X, list(y), Xt[:3])
        row = {
            f"fit_s_{n}": fit_s,
            f"fit_cpu_s_{n}": fit_cpu,
            f"update_p50_ms_{n}": float(np.percentile(wall, 50)),
            f"update_p99_ms_{n}": float(np.percentile(wall, 99)),
            f"update_cpu_p99_ms_{n}": float(np.percentile(cpu, 99)),
            f"dtw_query_p50_ms_{n}": d50,
        }
        print(
            f"{n:>6}{fit_s:>9.2f}{fit_cpu:>11.2f}{row[f'update_p50_ms_{n}']:>12.3f}"
            f"{row[f'update_p99_ms_{n}']:>9.3f}"
            f"{row[f'update_cpu_p99_ms_{n}']:>9.3f}{d50:>11.2f}",
            flush=True,
        )
        out.update(row)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", default=None, help="data set directory")
    ap.add_argument("--n", type=int, default=200, help="training trajectories")
    ap.add_argument("--test", type=int, default=20, help="trajectories to track")
    ap.add_argument(
        "--scale",
        default=",".join(map(str, SCALES)),
        help="task counts of the scale series ('' skips)",
    )
    args = ap.parse_args()
    Xw, yw = make_tasks(3, n_tasks=3, seed=5)
    MultiSDMClassifier(seed=0).fit(Xw, list(yw))  # load numba's kernels before any timing
    demos, source = _demos(args.data)
    rng = np.random.default_rng(0)
    order = rng.permutation(len(demos))
    train = [demos[i] for i in order[: args.n]]
    test = [demos[i] for i in order[: args.test]]
    t0 = time.perf_counter()
    clf = MultiSDMClassifier(seed=0, periodic=periodic_for(("joints",))).fit(
        [d.x for d in train], [d.task for d in train]
    )
    fit_s = time.perf_counter() - t0
    times, key_times = [], []
    for d in test:
        tracker = clf.tracker()
        for x in d.x:
            n0 = tracker.estimate.n_keyframes
            t = time.perf_counter()
            est = tracker.update(x)
            dt = (time.perf_counter() - t) * 1e3
            times.append(dt)
            if est.n_keyframes > n0:
                key_times.append(dt)
    dtw = NearestDTW()
    dtw.fit([d.x for d in train[:2]], [d.task for d in train[:2]])  # stats only; bank below
    dtw.X_ = [dtw._prep(d.x) for d in train]
    dtw.y_ = np.array([d.task for d in train])
    dtw_times = []
    for d in test[:5]:
        for frac in (0.25, 0.5, 0.75):
            t = time.perf_counter()
            dtw._distances(d.x[: max(2, int(frac * len(d.x)))])
            dtw_times.append((time.perf_counter() - t) * 1e3)
    p50, p99 = float(np.percentile(times, 50)), float(np.percentile(times, 99))
    k50 = float(np.percentile(key_times, 50)) if key_times else float("nan")
    d50 = float(np.median(dtw_times))
    print(f"data: {source}, {len(train)} training trajectories, {len(clf.classes_)} tasks")
    print(f"{'measure':<34}{'value':>12}")
    print(f"{'fit (incl. CV calibration) s':<34}{fit_s:>12.2f}")
    print(f"{'update p50 ms (every sample)':<34}{p50:>12.4f}")
    print(f"{'update p99 ms (every sample)':<34}{p99:>12.4f}")
    print(f"{'update p50 ms (keyframe samples)':<34}{k50:>12.4f}")
    print(f"{'baseline 1-NN DTW query p50 ms':<34}{d50:>12.3f}")
    print(f"{'DTW / multi-SDM p50 ratio':<34}{d50 / p50:>12.1f}")
    scales = tuple(int(v) for v in args.scale.split(",") if v)
    series = scale_series(scales) if scales else {}
    print(
        json.dumps(
            {
                **{k: round(v, 4) for k, v in series.items()},
                "update_p50_ms": round(p50, 4),
                "update_p99_ms": round(p99, 4),
                "update_keyframe_p50_ms": round(k50, 4),
                "fit_s": round(fit_s, 2),
                "dtw_query_p50_ms": round(d50, 3),
                "n_train": len(train),
                "data": source,
            }
        )
    )


if __name__ == "__main__":
    main()
