"""The compiled scan kernels agree bit for bit with the numpy fallback and a naive loop."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.memory.errors import MemoryInputError
from telesdm.memory.kernels import (
    HAVE_NUMBA,
    PARALLEL_MIN_BYTES,
    bit_counts,
    euclidean_radius_batch,
    hamming_distances,
    knn_indices,
    radius_indices,
    scan_chunks,
    sq_euclidean_distances,
)
from telesdm.memory.spaces import pack_bits, unpack_bits

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")


def naive_hamming(bits: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.array([sum(int(a != b) for a, b in zip(row, q, strict=True)) for row in bits])


@st.composite
def packed_memories(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, int]:
    n_bits = draw(st.integers(1, 200))
    n = draw(st.integers(1, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    return (
        rng.integers(0, 2, (n, n_bits), dtype=np.uint8),
        rng.integers(0, 2, n_bits, dtype=np.uint8),
        seed,
    )


@settings(max_examples=40, deadline=None)
@given(packed_memories())
def test_hamming_backends_agree_with_naive_loop(mem: tuple[np.ndarray, np.ndarray, int]) -> None:
    bits, q, _ = mem
    want = naive_hamming(bits, q)
    for backend in ("numpy", "numba") if HAVE_NUMBA else ("numpy",):
        got = hamming_distances(pack_bits(bits), pack_bits(q), backend=backend)  # type: ignore[arg-type]
        assert got.dtype == np.int32
        np.testing.assert_array_equal(got, want)


@needs_numba
def test_parallel_kernel_agrees_on_a_large_memory() -> None:
    rng = np.random.default_rng(3)
    n_words = 16
    n = PARALLEL_MIN_BYTES // (8 * n_words) * 3  # well above the parallel threshold
    rows = rng.integers(0, 2**63, (n, n_words), dtype=np.uint64) * 2 + 1
    q = rows[17].copy()
    q[0] ^= np.uint64(0b1011)
    a = hamming_distances(rows, q, backend="numba")
    b = hamming_distances(rows, q, backend="numpy")
    np.testing.assert_array_equal(a, b)
    assert a[17] == 3


@settings(max_examples=30, deadline=None)
@given(packed_memories(), st.lists(st.floats(0, 5), min_size=1, max_size=3))
def test_masked_weighted_hamming_agrees(
    mem: tuple[np.ndarray, np.ndarray, int], ws: list[float]
) -> None:
    bits, q, seed = mem
    rng = np.random.default_rng(seed)
    cls = rng.integers(0, len(ws), bits.shape[1])
    masks = np.stack([pack_bits(cls == c) for c in range(len(ws))])
    weights = np.asarray(ws)
    per_bit = weights[cls]
    want = np.array([(row != q) @ per_bit for row in bits])
    for backend in ("numpy", "numba") if HAVE_NUMBA else ("numpy",):
        got = hamming_distances(
            pack_bits(bits), pack_bits(q), masks=masks, weights=weights, backend=backend
        )  # type: ignore[arg-type]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(
        hamming_distances(
            pack_bits(bits), pack_bits(q), masks=masks, weights=weights, backend="numpy"
        ),
        hamming_distances(pack_bits(bits), pack_bits(q), masks=masks, weights=weights),
    )


@settings(max_examples=30, deadline=None)
@given(
    st.integers(1, 50),
    st.integers(1, 30),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["float32", "float64"]),
)
def test_euclidean_backends_agree(n: int, d: int, seed: int, dtype: str) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, d)).astype(dtype)
    q = a[rng.integers(n)].copy()
    w = rng.random(d)
    want = (a.astype(np.float64) - q) ** 2 @ w
    for backend in ("numpy", "numba") if HAVE_NUMBA else ("numpy",):
        got = sq_euclidean_distances(a, q, w, backend=backend)  # type: ignore[arg-type]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        assert np.min(got) == 0.0  # the query is a row: exactly zero, whatever the order


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 20), min_size=1, max_size=60), st.integers(1, 10))
def test_knn_matches_stable_argsort(values: list[int], k: int) -> None:
    dist = np.asarray(values, dtype=np.float64)  # many ties: order must be (distance, index)
    want = np.argsort(dist, kind="stable")[:k]
    for backend in ("numpy", "numba") if HAVE_NUMBA else ("numpy",):
        np.testing.assert_array_equal(knn_indices(dist, k, backend=backend), want)  # type: ignore[arg-type]


def test_pack_unpack_round_trip() -> None:
    rng = np.random.default_rng(0)
    bits = rng.integers(0, 2, (5, 130), dtype=np.uint8)
    packed = pack_bits(bits)
    assert packed.shape == (5, 3) and packed.dtype == np.uint64
    np.testing.assert_array_equal(unpack_bits(packed, 130), bits)


def test_scan_chunks_cover_rows_within_the_bound() -> None:
    chunks = list(scan_chunks(1000, 1024, working_memory_mb=0.1))
    assert chunks[0][0] == 0 and chunks[-1][1] == 1000
    assert all(b == c for (_, b), (c, _) in itertools.pairwise(chunks))
    assert all((hi - lo) * 1024 <= 0.1 * (1 << 20) for lo, hi in chunks)


def test_bad_inputs_are_refused() -> None:
    rows = np.zeros((3, 2), np.uint64)
    with pytest.raises(MemoryInputError):
        hamming_distances(rows.astype(np.int64), np.zeros(2, np.uint64))  # type: ignore[arg-type]
    with pytest.raises(MemoryInputError):
        hamming_distances(rows, np.zeros(3, np.uint64))
    with pytest.raises(MemoryInputError):
        knn_indices(np.zeros(3), 0)


@settings(max_examples=25, deadline=None)
@given(
    st.integers(1, 300),
    st.integers(1, 8),
    st.integers(1, 6),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["float32", "float64"]),
)
def test_batched_radius_scan_is_exact(n: int, d: int, m: int, seed: int, dtype: str) -> None:
    rng = np.random.default_rng(seed)
    rows = rng.integers(-3, 4, (n, d)).astype(dtype)  # a lattice: many distances exactly at r
    queries = np.concatenate([rows[rng.integers(n, size=m)], rng.normal(size=(1, d)).astype(dtype)])
    w = rng.integers(0, 3, d).astype(np.float64)
    radius = float(rng.integers(0, 4))
    got = euclidean_radius_batch(rows, queries, radius, w, working_memory_mb=0.001)
    for q, idx in zip(queries, got, strict=True):
        want = radius_indices(sq_euclidean_distances(rows, q, w, backend="numpy"), radius**2)
        np.testing.assert_array_equal(idx, want)


@settings(max_examples=25, deadline=None)
@given(packed_memories())
def test_bit_counts_backends_agree(mem: tuple[np.ndarray, np.ndarray, int]) -> None:
    bits, _, seed = mem
    idx = np.random.default_rng(seed).choice(len(bits), size=min(len(bits), 7), replace=False)
    want = bits[idx].sum(axis=0)
    for backend in ("numpy", "numba") if HAVE_NUMBA else ("numpy",):
        got = bit_counts(pack_bits(bits), idx, bits.shape[1], backend=backend)  # type: ignore[arg-type]
        np.testing.assert_array_equal(got, want)
