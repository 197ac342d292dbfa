"""Distance scans over hard locations: compiled (numba) kernels and a pure-numpy fallback.

The scan is the cost of every SDM access (Sect. 5.1.5). Each public function checks dtype and
shape, then calls a branch-free kernel: ``backend="numba"`` (parallel for large memories),
``"numpy"`` (chunked, cross-checked bit for bit in the tests) or ``"auto"``.

>>> a = np.array([[0b1011], [0b0000]], dtype=np.uint64)
>>> hamming_distances(a, np.array([0b0001], dtype=np.uint64)).tolist()
[2, 1]
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telesdm.memory.errors import MemoryInputError

try:  # numba is a declared dependency; the fallback keeps the library importable without it
    import numba
    from numba import types
    from numba.extending import intrinsic

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is missing
    HAVE_NUMBA = False

__all__ = [
    "HAVE_NUMBA",
    "Backend",
    "bit_counts",
    "euclidean_radius_batch",
    "hamming_distances",
    "knn_indices",
    "pack_bits",
    "radius_indices",
    "scan_chunks",
    "sq_euclidean_distances",
    "unpack_bits",
]

Backend = Literal["auto", "numba", "numpy"]

#: Below this many address bytes a scan runs on one thread: thread start-up costs ~10 us, and on
#: a loaded machine a parallel region waits for its slowest (descheduled) thread.
PARALLEL_MIN_BYTES = 16 << 20

if HAVE_NUMBA:

    @intrinsic
    def _popcount(typingctx, x):  # type: ignore[no-untyped-def]
        """LLVM's ctpop on a uint64: one POPCNT instruction on x86-64."""
        sig = types.uint64(types.uint64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.ctpop(args[0])

        return sig, codegen

    # Each kernel is a serial loop over a row range; the parallel variant runs blocks of rows
    # on numba's threads. (Two njit variants of one Python function would share one cache
    # entry: numba keys its cache by the function's name, and one would load the other.)

    @numba.njit(cache=True)
    def _hamming_rows(addresses, query, out, lo, hi):  # type: ignore[no-untyped-def]
        n_words = addresses.shape[1]  # addresses (n_locations, n_words) uint64
        for i in range(lo, hi):
            s = 0
            for w in range(n_words):
                s += _popcount(addresses[i, w] ^ query[w])  # type: ignore[call-arg]
            out[i] = s

    @numba.njit(cache=True)
    def _hamming_masked_rows(addresses, query, masks, weights, out, lo, hi):  # type: ignore[no-untyped-def]
        n_words = addresses.shape[1]
        n_classes = masks.shape[0]  # masks (n_classes, n_words) uint64, weights (n_classes,)
        for i in range(lo, hi):
            s = 0.0
            for c in range(n_classes):
                sc = 0
                for w in range(n_words):
                    sc += _popcount((addresses[i, w] ^ query[w]) & masks[c, w])  # type: ignore[call-arg]
                s += weights[c] * sc
            out[i] = s

    # fastmath lets LLVM vectorise the reduction (2x); sums may differ from numpy's in the
    # last bits, but a zero distance stays exactly zero.
    @numba.njit(cache=True, fastmath=True)
    def _sqeuclid_rows(addresses, query, weights, out, lo, hi):  # type: ignore[no-untyped-def]
        for i in range(lo, hi):  # addresses (n_locations, n_dims) float
            out[i] = _sq_row(addresses, i, query, weights)

    @numba.njit(cache=True, fastmath=True, inline="always")
    def _sq_row(addresses, i, query, weights):  # type: ignore[no-untyped-def]
        """One row's weighted squared distance, in float64 (shared by single and batch scans)."""
        s = 0.0
        for j in range(addresses.shape[1]):
            diff = np.float64(addresses[i, j]) - np.float64(query[j])
            s += weights[j] * diff * diff
        return s

    @numba.njit(cache=True)
    def _batch_candidates(tile, g, a_norm, thr, queries, weights, r2, rows, cols):  # type: ignore[no-untyped-def]
        """Fused preselection and exact refinement for one tile of a batched radius scan.

        ``g`` (chunk, m) holds ``tile @ (w * queries).T``; a pair passes the preselection if
        ``a_norm - 2 g <= thr`` and is kept if its exact distance is <= ``r2``. Writes the
        pairs into ``rows`` / ``cols`` and returns their number (which may exceed the
        buffers' length: the caller then retries with larger buffers).
        """
        chunk, m = g.shape
        k = 0
        cap = rows.shape[0]
        for i in range(chunk):
            for j in range(m):
                if a_norm[i] - 2.0 * g[i, j] <= thr[j]:
                    if _sq_row(tile, i, queries[j], weights) <= r2:
                        if k < cap:
                            rows[k] = i
                            cols[k] = j
                        k += 1
        return k

    _BLOCK = 4096  # rows per parallel task

    @numba.njit(parallel=True, cache=True)
    def _hamming_par(addresses, query, out):  # type: ignore[no-untyped-def]
        n = addresses.shape[0]
        for b in numba.prange((n + _BLOCK - 1) // _BLOCK):
            _hamming_rows(addresses, query, out, b * _BLOCK, min(n, (b + 1) * _BLOCK))

    @numba.njit(parallel=True, cache=True)
    def _hamming_masked_par(addresses, query, masks, weights, out):  # type: ignore[no-untyped-def]
        n = addresses.shape[0]
        for b in numba.prange((n + _BLOCK - 1) // _BLOCK):
            lo, hi = b * _BLOCK, min(n, (b + 1) * _BLOCK)
            _hamming_masked_rows(addresses, query, masks, weights, out, lo, hi)

    @numba.njit(parallel=True, cache=True)
    def _sqeuclid_par(addresses, query, weights, out):  # type: ignore[no-untyped-def]
        n = addresses.shape[0]
        for b in numba.prange((n + _BLOCK - 1) // _BLOCK):
            _sqeuclid_rows(addresses, query, weights, out, b * _BLOCK, min(n, (b + 1) * _BLOCK))

    @contextmanager
    def _one_block_at_a_time() -> Iterator[None]:
        """Hand prange blocks to threads one at a time (not half the loop each), so a thread
        that the OS deschedules on a busy machine does not stall the whole scan."""
        old = numba.set_parallel_chunksize(1)
        try:
            yield
        finally:
            numba.set_parallel_chunksize(old)

    def _hamming_ser(addresses, query, out):  # type: ignore[no-untyped-def]
        _hamming_rows(addresses, query, out, 0, addresses.shape[0])

    def _hamming_masked_ser(addresses, query, masks, weights, out):  # type: ignore[no-untyped-def]
        _hamming_masked_rows(addresses, query, masks, weights, out, 0, addresses.shape[0])

    def _sqeuclid_ser(addresses, query, weights, out):  # type: ignore[no-untyped-def]
        _sqeuclid_rows(addresses, query, weights, out, 0, addresses.shape[0])

    @numba.njit(cache=True)
    def _bit_counts(words, idx, out):  # type: ignore[no-untyped-def]
        """out[64 w + b] += bit b of words[r, w] for r in idx; words (n, n_words) uint64."""
        one = np.uint64(1)
        for r in idx:
            for w in range(words.shape[1]):
                x = words[r, w]
                for b in range(64):
                    out[w * 64 + b] += (x >> np.uint64(b)) & one

    @numba.njit(cache=True)
    def _knn(dist, k):  # type: ignore[no-untyped-def]
        """Indices of the k smallest of ``dist`` (n,), nearest first; ties to the lower index."""
        n = dist.shape[0]
        k = min(k, n)
        best_d = np.empty(k, dtype=np.float64)
        best_i = np.empty(k, dtype=np.int64)
        m = 0
        for i in range(n):
            d = dist[i]
            if m < k:
                j = m
                m += 1
            elif d < best_d[k - 1]:
                j = k - 1
            else:
                continue
            while j > 0 and best_d[j - 1] > d:  # insertion keeps (distance, index) order
                best_d[j] = best_d[j - 1]
                best_i[j] = best_i[j - 1]
                j -= 1
            best_d[j] = d
            best_i[j] = i
        return best_i[:m]


def pack_bits(bits: ArrayLike) -> NDArray[np.uint64]:
    """Pack 0/1 values into uint64 words, little-endian bit order.

    Args:
        bits: Array of shape (..., n_bits) of 0/1 values.

    Returns:
        Array of shape (..., ceil(n_bits / 64)), uint64.

    >>> pack_bits([1, 0, 1]).tolist()
    [5]
    """
    b = np.asarray(bits, dtype=np.uint8)
    n_bits = b.shape[-1]
    n_words = -(-n_bits // 64)
    padded = np.zeros((*b.shape[:-1], n_words * 64), dtype=np.uint8)
    padded[..., :n_bits] = b
    as_bytes = np.packbits(padded, axis=-1, bitorder="little")  # (..., n_words * 8)
    return np.ascontiguousarray(as_bytes).view("<u8").astype(np.uint64, copy=False)


def unpack_bits(words: NDArray[np.uint64], n_bits: int) -> NDArray[np.uint8]:
    """Inverse of :func:`pack_bits`: array of shape (..., n_bits), uint8 0/1."""
    w = np.ascontiguousarray(words, dtype="<u8")
    as_bytes = w.view(np.uint8)
    return np.unpackbits(as_bytes, axis=-1, bitorder="little")[..., :n_bits]


def _use_numba(backend: Backend) -> bool:
    if backend == "numpy":
        return False
    if backend == "numba" and not HAVE_NUMBA:
        raise MemoryInputError("backend", "numba is not installed")
    return HAVE_NUMBA


def _check_packed(addresses: NDArray[np.uint64], query: NDArray[np.uint64]) -> None:
    if addresses.dtype != np.uint64 or query.dtype != np.uint64:
        raise MemoryInputError(
            "address", f"expected uint64 packed bits, got {addresses.dtype}/{query.dtype}"
        )
    if addresses.ndim != 2 or query.shape != (addresses.shape[1],):
        raise MemoryInputError(
            "address", f"shapes {addresses.shape} and {query.shape} do not match (n, n_words)"
        )


def hamming_distances(
    addresses: NDArray[np.uint64],
    query: NDArray[np.uint64],
    *,
    masks: NDArray[np.uint64] | None = None,
    weights: NDArray[np.float64] | None = None,
    backend: Backend = "auto",
) -> NDArray[np.int32] | NDArray[np.float64]:
    """Hamming distance from ``query`` to every row of ``addresses``.

    Args:
        addresses: Array of shape (n_locations, n_words), uint64, bit-packed addresses.
        query: Array of shape (n_words,), uint64.
        masks: Optional array of shape (n_classes, n_words), uint64: only masked bits count,
            class ``c`` weighted by ``weights[c]`` (Eq. 8.4 weighting of fields / modalities).
        weights: Array of shape (n_classes,), float64; required with ``masks``.
        backend: ``"auto"``, ``"numba"`` or ``"numpy"``.

    Returns:
        Array of shape (n_locations,): int32 bit counts, or float64 weighted counts with masks.
    """
    _check_packed(addresses, query)
    addresses = np.ascontiguousarray(addresses)
    n = addresses.shape[0]
    parallel = addresses.nbytes >= PARALLEL_MIN_BYTES
    if masks is None:
        out_i = np.empty(n, dtype=np.int32)
        if _use_numba(backend) and parallel:
            with _one_block_at_a_time():
                _hamming_par(addresses, query, out_i)
        elif _use_numba(backend):
            _hamming_ser(addresses, query, out_i)
        else:
            for lo, hi in scan_chunks(n, addresses.shape[1] * 8 * 2):
                np.sum(np.bitwise_count(addresses[lo:hi] ^ query), axis=1, out=out_i[lo:hi])
        return out_i
    masks = np.ascontiguousarray(masks, dtype=np.uint64)
    if weights is None or masks.ndim != 2 or masks.shape != (len(weights), addresses.shape[1]):
        raise MemoryInputError("masks", "masks (n_classes, n_words) need weights (n_classes,)")
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    out_f = np.empty(n, dtype=np.float64)
    if _use_numba(backend) and parallel:
        with _one_block_at_a_time():
            _hamming_masked_par(addresses, query, masks, weights, out_f)
    elif _use_numba(backend):
        _hamming_masked_ser(addresses, query, masks, weights, out_f)
    else:
        out_f[:] = 0.0
        for lo, hi in scan_chunks(n, addresses.shape[1] * 8 * 2):
            diff = addresses[lo:hi] ^ query  # (chunk, n_words)
            for c in range(masks.shape[0]):
                counts = np.bitwise_count(diff & masks[c]).sum(axis=1, dtype=np.int64)
                out_f[lo:hi] += weights[c] * counts
    return out_f


def sq_euclidean_distances(
    addresses: NDArray[np.floating],
    query: NDArray[np.floating],
    weights: NDArray[np.float64] | None = None,
    *,
    backend: Backend = "auto",
) -> NDArray[np.float64]:
    """Weighted squared Euclidean distance ``sum_j w_j (a_ij - q_j)^2`` to every row.

    Computed as differences (never as ``|a|^2 - 2 a.q + |q|^2``), so a distance of zero is
    exactly zero: radius-0 activation stays exact.

    Args:
        addresses: Array of shape (n_locations, n_dims), float32 or float64.
        query: Array of shape (n_dims,), same dtype as ``addresses``.
        weights: Array of shape (n_dims,), float64, >= 0 (0 masks a dimension); default all 1.
        backend: ``"auto"``, ``"numba"`` or ``"numpy"``.

    Returns:
        Array of shape (n_locations,), float64.
    """
    if addresses.ndim != 2 or query.shape != (addresses.shape[1],):
        raise MemoryInputError(
            "address", f"shapes {addresses.shape} and {query.shape} do not match (n, n_dims)"
        )
    query = np.ascontiguousarray(query, dtype=addresses.dtype)
    n, d = addresses.shape
    w = np.ones(d) if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
    out = np.empty(n, dtype=np.float64)
    if _use_numba(backend) and addresses.nbytes >= PARALLEL_MIN_BYTES:
        with _one_block_at_a_time():
            _sqeuclid_par(np.ascontiguousarray(addresses), query, w, out)
    elif _use_numba(backend):
        _sqeuclid_ser(np.ascontiguousarray(addresses), query, w, out)
    else:
        for lo, hi in scan_chunks(n, d * 8 * 2):
            diff = addresses[lo:hi].astype(np.float64) - query  # (chunk, n_dims)
            np.dot(diff * diff, w, out=out[lo:hi])
    return out


def euclidean_radius_batch(
    addresses: NDArray[np.floating],
    queries: NDArray[np.floating],
    radius: float,
    weights: NDArray[np.float64] | None = None,
    *,
    working_memory_mb: float = 4.0,
) -> list[NDArray[np.int64]]:
    """For each query, the indices of the rows within Euclidean ``radius`` (exact).

    Tiles of locations are compared with all queries at once through one matrix product,
    ``|a|^2 - 2 a.q + |q|^2`` in the addresses' dtype, which preselects candidates with a
    rounding margin; the candidates' distances are then recomputed as differences by the same
    code as single scans (one fused compiled pass per tile), so the result equals
    ``radius_indices(sq_euclidean_distances(...), radius**2)`` per query. No temporary
    exceeds ``working_memory_mb``.

    Args:
        addresses: Array of shape (n_locations, n_dims), float32 or float64.
        queries: Array of shape (n_queries, n_dims).
        radius: Activation radius (>= 0).
        weights: Per-dimension weights, shape (n_dims,), >= 0; default ones.
        working_memory_mb: Bound on the size of one tile of approximate distances.

    Returns:
        One int64 index array per query, in increasing index order.
    """
    if addresses.ndim != 2 or queries.ndim != 2 or queries.shape[1] != addresses.shape[1]:
        raise MemoryInputError(
            "queries", f"shapes {addresses.shape} and {queries.shape} do not fit"
        )
    n, d = addresses.shape
    m = len(queries)
    dt = addresses.dtype
    w = np.ones(d) if weights is None else np.asarray(weights, dtype=np.float64)
    q64 = np.asarray(queries, dtype=np.float64)
    qw = (q64 * w).astype(dt)  # (m, d)
    q_norm = (q64 * q64) @ w  # (m,)
    r2 = float(radius) ** 2
    eps = 8 * d * float(np.finfo(dt).eps)  # relative rounding bound of the expanded form
    found: list[list[NDArray[np.int64]]] = [[] for _ in range(m)]
    use_numba = HAVE_NUMBA
    buf_rows = np.empty(4096, dtype=np.int64)
    buf_cols = np.empty(4096, dtype=np.int64)
    for lo, hi in scan_chunks(n, m * dt.itemsize + d * dt.itemsize, working_memory_mb):
        tile = addresses[lo:hi]  # (chunk, d)
        a_norm = (tile.astype(np.float64) ** 2) @ w  # (chunk,)
        # |a|^2 - 2 a.q <= r^2 - |q|^2 + slack, with one slack bound per query for the tile
        thr = r2 - q_norm + eps * (float(a_norm.max()) + q_norm) + 1e-300  # (m,)
        g = tile @ qw.T  # (chunk, m) in the addresses' dtype, one BLAS call
        if use_numba:
            while True:
                k = _batch_candidates(tile, g, a_norm, thr, q64, w, r2, buf_rows, buf_cols)
                if k <= len(buf_rows):
                    break
                buf_rows, buf_cols = np.empty(2 * k, np.int64), np.empty(2 * k, np.int64)
            rows, cols = buf_rows[:k] + lo, buf_cols[:k]
        else:
            flat = np.flatnonzero(a_norm[:, None] - 2.0 * g <= thr[None, :])  # not 2-D nonzero
            rows, cols = np.divmod(flat, m)
            diff = tile[rows].astype(np.float64) - q64[cols]  # exact refinement
            keep = (diff * diff) @ w <= r2
            rows, cols = rows[keep] + lo, cols[keep]
        if len(rows) == 0:
            continue
        order = np.argsort(cols, kind="stable")
        rows, cols = rows[order], cols[order]
        bounds = np.searchsorted(cols, np.arange(m + 1))
        for j in range(m):
            if bounds[j + 1] > bounds[j]:
                found[j].append(rows[bounds[j] : bounds[j + 1]])
    return [np.concatenate(f).astype(np.int64) if f else np.empty(0, np.int64) for f in found]


def knn_indices(dist: NDArray[np.floating], k: int, *, backend: Backend = "auto") -> NDArray:
    """Indices of the ``k`` smallest distances, nearest first (ties: lower index first).

    Args:
        dist: Array of shape (n_locations,).
        k: Number of neighbours (>= 1); fewer come back when ``n_locations < k``.
        backend: ``"auto"``, ``"numba"`` or ``"numpy"``.

    Returns:
        Array of shape (min(k, n_locations),), int64.
    """
    if k < 1:
        raise MemoryInputError("k_active", f"must be >= 1, got {k}")
    if _use_numba(backend):
        return _knn(np.ascontiguousarray(dist, dtype=np.float64), k)  # type: ignore[no-any-return]
    order = np.argsort(dist, kind="stable")
    return order[:k].astype(np.int64)


def bit_counts(
    words: NDArray[np.uint64], idx: NDArray[np.int64], n_bits: int, *, backend: Backend = "auto"
) -> NDArray[np.int64]:
    """Number of set bits per bit position over the rows ``idx`` of packed ``words``.

    Args:
        words: Array of shape (n_rows, n_words), uint64, bit-packed rows.
        idx: Rows to count, shape (m,).
        n_bits: Number of bit positions to return.

    Returns:
        Array of shape (n_bits,), int64.
    """
    idx = np.ascontiguousarray(idx, dtype=np.int64)
    if _use_numba(backend):
        out = np.zeros(words.shape[1] * 64, dtype=np.int64)
        _bit_counts(np.ascontiguousarray(words, dtype=np.uint64), idx, out)
        return out[:n_bits]
    return unpack_bits(words[idx], n_bits).sum(axis=0, dtype=np.int64)


def radius_indices(dist: NDArray[np.floating], radius: float) -> NDArray[np.int64]:
    """Indices of every location with ``dist <= radius`` (the activation sphere, Sect. 5.1.3)."""
    return np.flatnonzero(dist <= radius)


def scan_chunks(
    n_rows: int, bytes_per_row: int, working_memory_mb: float = 16.0
) -> Iterator[tuple[int, int]]:
    """Split ``range(n_rows)`` into ``(lo, hi)`` chunks of at most ``working_memory_mb`` MB.

    Like scikit-learn's ``pairwise_distances_chunked``: temporaries of a scan (XOR results,
    query-by-location tiles) never exceed the bound, whatever the memory size.

    >>> list(scan_chunks(10, 1 << 20, working_memory_mb=4))
    [(0, 4), (4, 8), (8, 10)]
    """
    step = max(1, int(working_memory_mb * (1 << 20)) // max(1, bytes_per_row))
    for lo in range(0, n_rows, step):
        yield lo, min(n_rows, lo + step)
