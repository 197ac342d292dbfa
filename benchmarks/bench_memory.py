"""SDM benchmark: binary scans at 100k / 1M hard locations and arithmetic batched reads.

Usage::

    python benchmarks/bench_memory.py                   # the issue's sizes
    python benchmarks/bench_memory.py --sizes 20000 --arith-n 20000 --repeats 3   # quick
    telesdm bench --name memory -- --sizes 100000

Binary mode: 1024-bit addresses, N fixed random hard locations (Kanerva), radius chosen so
that about 0.5 % are active, Furber bit storage. Reported: median read and write times, the
compiled scan's bandwidth (address bytes per second) next to the numpy fallback's, and the
machine's memory-read bandwidth measured in the same run (reductions over a 256 MB array:
numpy's single-thread sum and a two-thread compiled reduction; the larger one counts).
Arithmetic mode: N x d float32 addresses, radius for ~0.5 % active; single reads and
64-query batched reads, against 64 single reads as the baseline.

The last line is one JSON object with the figures.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # two BLAS threads on 2 shared cores: slower

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numba
import numpy as np

from telesdm.memory import SDM, BinarySpace, RealSpace
from telesdm.memory.kernels import hamming_distances

BEST: dict[str, float] = {}  # best-of-N times, robust to other processes on a shared machine


def median_s(fn: Callable[[], object], repeats: int, warmup: int = 1, name: str = "") -> float:
    """Median wall time of ``fn`` over ``repeats`` calls; the minimum goes to ``BEST[name]``."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    if name:
        BEST[name] = min(times)
    return statistics.median(times)


@numba.njit(parallel=True, cache=True)
def _xor_reduce(a: np.ndarray) -> int:  # pragma: no cover - compiled
    acc = np.zeros(a.shape[0] // 4096 + 1, dtype=np.uint64)
    for b in numba.prange(acc.shape[0]):
        s = np.uint64(0)
        for i in range(b * 4096, min(a.shape[0], (b + 1) * 4096)):
            s ^= a[i]
        acc[b] = s
    r = np.uint64(0)
    for v in acc:
        r ^= v
    return r


def big_array(mb: int) -> np.ndarray:
    """An array larger than the caches, for the memory-read bandwidth."""
    return np.random.default_rng(0).integers(0, 2**62, size=mb * (1 << 20) // 8, dtype=np.uint64)


def paired_ratio(
    scan: Callable[[], object], scan_bytes: int, big: np.ndarray, repeats: int
) -> float:
    """Median over repeats of (scan bandwidth) / (memory bandwidth) measured back to back.

    Each repeat times the scan right after both reductions, so a busy spell of other
    processes slows both sides of the ratio alike.
    """
    ratios = []
    for _ in range(repeats):
        t = []
        for fn in (big.sum, lambda: _xor_reduce(big), scan):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
        mem = big.nbytes / min(t[0], t[1])
        ratios.append(scan_bytes / t[2] / mem)
    return statistics.median(ratios)


def memory_bandwidth(a: np.ndarray, repeats: int) -> tuple[float, float]:
    """GB/s of numpy's sum and of a 2-thread compiled reduction over ``a``."""
    t_np = median_s(lambda: a.sum(), repeats, name="mem_np")
    t_nb = median_s(lambda: _xor_reduce(a), repeats, name="mem_nb")
    BEST["mem_gbps"] = a.nbytes / min(BEST["mem_np"], BEST["mem_nb"]) / 1e9
    return a.nbytes / t_np / 1e9, a.nbytes / t_nb / 1e9


def sdm_bytes(n: int, n_bits: int) -> int:
    """Bytes of ``n`` packed ``n_bits``-bit addresses."""
    return n * (-(-n_bits // 64)) * 8


def binary_case(
    n: int, n_bits: int, active: float, repeats: int, seed: int, big: np.ndarray
) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    space = BinarySpace(n_bits)
    probe = SDM(space, storage="bit", radius=0, n_locations=n, seed=seed)
    q0 = space.to_row(rng.integers(0, 2, n_bits))
    d0 = np.sort(hamming_distances(probe.rows, q0))
    radius = int(d0[max(0, int(active * n) - 1)])
    sdm = SDM(space, storage="bit", radius=radius, n_locations=0, seed=seed)
    sdm.allocation = None
    sdm.add_locations(probe.rows)
    del probe
    cues = rng.integers(0, 2, (repeats + 1, n_bits), dtype=np.uint8)
    data = rng.integers(0, 2, (repeats + 1, n_bits), dtype=np.uint8)
    it = iter(range(10**9))
    t_write = median_s(lambda: sdm.write(cues[next(it) % len(cues)], data[0]), repeats)
    it = iter(range(10**9))
    t_read = median_s(lambda: sdm.read(cues[next(it) % len(cues)]), repeats, name=f"read_{n}")
    q = space.to_row(cues[0])
    t_scan = median_s(
        lambda: hamming_distances(sdm.rows, q, backend="numba"), repeats, name=f"scan_{n}"
    )
    t_numpy = median_s(
        lambda: hamming_distances(sdm.rows, q, backend="numpy"), max(3, repeats // 3)
    )
    n_active = int(np.count_nonzero(hamming_distances(sdm.rows, q) <= radius))
    return {
        "n": n,
        "radius": radius,
        "active": n_active,
        "read_ms": t_read * 1e3,
        "write_ms": t_write * 1e3,
        "scan_ms": t_scan * 1e3,
        "numpy_scan_ms": t_numpy * 1e3,
        "scan_gbps": sdm.rows.nbytes / t_scan / 1e9,
        "numpy_scan_gbps": sdm.rows.nbytes / t_numpy / 1e9,
        "paired_ratio": paired_ratio(
            lambda: hamming_distances(sdm.rows, q), sdm.rows.nbytes, big, repeats
        ),
    }


def arithmetic_case(
    n: int, d: int, batch: int, active: float, repeats: int, seed: int
) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    space = RealSpace(d, dtype="float32")
    sdm = SDM(space, storage="real", radius=0.0, n_locations=n, seed=seed)
    store = sdm.stores[0]
    store.data[:n] = rng.normal(size=(n, d))  # contents as if learnt
    store.writes[:n] = 1
    queries = rng.normal(size=(batch, d)).astype(np.float32)
    d0 = np.sort(space.distances(sdm.rows, queries[0]))
    sdm.radius = float(d0[max(0, int(active * n) - 1)])
    sdm._radius_key = space.key_of(sdm.radius)
    t_single = median_s(lambda: sdm.read(queries[0]), repeats)
    t_loop = median_s(lambda: [sdm.read(q) for q in queries], max(3, repeats // 5))
    t_batch = median_s(lambda: sdm.read_many(queries), max(3, repeats // 5))
    a, b = sdm.read_many(queries[:4]), [sdm.read(q) for q in queries[:4]]
    same = all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))  # type: ignore[arg-type]
    return {
        "n": n,
        "d": d,
        "single_read_ms": t_single * 1e3,
        "loop_read_ms_per_query": t_loop / batch * 1e3,
        "batch_read_ms_per_query": t_batch / batch * 1e3,
        "batch_equals_single": same,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    parser.add_argument("--bits", type=int, default=1024)
    parser.add_argument("--active", type=float, default=0.005, help="fraction of active locations")
    parser.add_argument("--arith-n", type=int, default=100_000)
    parser.add_argument("--arith-d", type=int, default=32)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--bandwidth-mb", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    load_before = os.getloadavg()[0]
    big = big_array(args.bandwidth_mb)
    bw_np, bw_nb = memory_bandwidth(big, max(3, args.repeats // 3))
    mem_gbps = max(bw_np, bw_nb)
    rows = [
        binary_case(n, args.bits, args.active, args.repeats, args.seed, big) for n in args.sizes
    ]
    arith = arithmetic_case(
        args.arith_n, args.arith_d, args.batch, args.active, args.repeats, args.seed
    )

    print(
        f"memory-read bandwidth ({args.bandwidth_mb} MB): numpy sum {bw_np:.1f} GB/s, 2-thread compiled {bw_nb:.1f} GB/s"
    )
    load_after = os.getloadavg()[0]
    print(
        f"numba threads: {numba.get_num_threads()}; load average {load_before:.2f} -> {load_after:.2f} on {os.cpu_count()} cores"
    )
    print("scan/mem: median of scan / memory bandwidth timed back to back (paired)")
    print("medians below; best-of-N figures (robust to other processes) are in the JSON as best_*")
    print()
    print(f"binary mode, {args.bits}-bit addresses, bit storage, ~{args.active:.1%} active")
    head = f"{'N':>9} {'r':>4} {'active':>6} {'read ms':>8} {'write ms':>8} {'reads/s':>8} {'writes/s':>8} {'scan GB/s':>9} {'numpy GB/s':>10} {'scan/mem':>8} {'vs numpy':>8}"
    print(head)
    for r in rows:
        print(
            f"{r['n']:>9} {r['radius']:>4} {r['active']:>6} {r['read_ms']:>8.2f} {r['write_ms']:>8.2f} "
            f"{1e3 / r['read_ms']:>8.0f} {1e3 / r['write_ms']:>8.0f} {r['scan_gbps']:>9.1f} "
            f"{r['numpy_scan_gbps']:>10.1f} {r['paired_ratio']:>8.2f} {r['numpy_scan_ms'] / r['scan_ms']:>7.1f}x"
        )
    print()
    print(
        f"arithmetic mode, N={arith['n']} x d={arith['d']} float32, radius for ~{args.active:.1%} active"
    )
    print(f"  single read            {arith['single_read_ms']:.3f} ms")
    print(
        f"  {args.batch} single reads       {arith['loop_read_ms_per_query']:.3f} ms/query (baseline)"
    )
    print(
        f"  {args.batch}-query batched read {arith['batch_read_ms_per_query']:.3f} ms/query "
        f"({arith['loop_read_ms_per_query'] / arith['batch_read_ms_per_query']:.1f}x; same result: {arith['batch_equals_single']})"
    )

    def tag(n: int) -> str:
        return f"{n // 1_000_000}m" if n % 1_000_000 == 0 else f"{n // 1000}k"

    out: dict[str, float | bool] = {
        "mem_read_gbps": round(mem_gbps, 2),
        "mem_read_gbps_numpy_sum": round(bw_np, 2),
    }
    for r in rows:
        t = tag(int(r["n"]))
        out[f"bin_read_ms_{t}"] = round(r["read_ms"], 3)
        out[f"bin_write_ms_{t}"] = round(r["write_ms"], 3)
        out[f"scan_gbps_{t}"] = round(r["scan_gbps"], 2)
        out[f"numpy_scan_ms_{t}"] = round(r["numpy_scan_ms"], 3)
        out[f"scan_to_mem_ratio_{t}"] = round(r["paired_ratio"], 3)
        best_scan = sdm_bytes(int(r["n"]), args.bits) / BEST[f"scan_{r['n']}"] / 1e9
        out[f"best_bin_read_ms_{t}"] = round(BEST[f"read_{r['n']}"] * 1e3, 3)
        out[f"best_scan_gbps_{t}"] = round(best_scan, 2)
        out[f"best_scan_to_mem_ratio_{t}"] = round(best_scan / BEST["mem_gbps"], 3)
    out["arith_single_read_ms"] = round(arith["single_read_ms"], 4)
    out["arith_loop_read_ms_per_query"] = round(arith["loop_read_ms_per_query"], 4)
    out["arith_batch_read_ms_per_query"] = round(arith["batch_read_ms_per_query"], 4)
    out["arith_batch_equals_single"] = bool(arith["batch_equals_single"])
    out["best_mem_read_gbps"] = round(BEST["mem_gbps"], 2)
    out["loadavg_1m"] = round(max(load_before, load_after), 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
