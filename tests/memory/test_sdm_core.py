"""The SDM itself: metric laws, RAM behaviour, recall, storage, allocation, damage, cues."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.memory import SDM, BinarySpace, Encoder, Field, MemoryInputError, RealSpace
from telesdm.memory.allocation import min_separation
from telesdm.memory.spaces import pack_bits
from telesdm.memory.storage import CounterStorage

bits = st.lists(st.integers(0, 1), min_size=24, max_size=24)


@settings(max_examples=60, deadline=None)
@given(bits, bits, bits)
def test_hamming_distance_is_a_metric(x: list[int], y: list[int], z: list[int]) -> None:
    space = BinarySpace(24)
    rows = np.stack([space.to_row(v) for v in (x, y, z)])

    def d(i: int, j: int) -> int:
        return int(space.distances(rows[[i]], rows[j])[0])

    assert d(0, 0) == 0
    assert (d(0, 1) == 0) == (x == y)
    assert d(0, 1) == d(1, 0)
    assert d(0, 2) <= d(0, 1) + d(1, 2)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 31), st.integers(0, 7)), max_size=40), st.integers(0, 31))
def test_radius_zero_over_the_whole_space_is_a_ram(
    writes: list[tuple[int, int]], probe: int
) -> None:
    """Sect. 3.3.1: N' = N, r = 0, one bit per counter: an ordinary random-access memory."""
    n_addr, n_data = 5, 3

    def as_bits(v: int, n: int) -> list[int]:
        return [(v >> (n - 1 - i)) & 1 for i in range(n)]

    every = [as_bits(a, n_addr) for a in range(2**n_addr)]
    sdm = SDM(
        BinarySpace(n_addr), storage="bit", n_out=n_data, radius=0, fallback="none", locations=every
    )
    ram: dict[int, int] = {}
    for a, v in writes:
        sdm.write(as_bits(a, n_addr), as_bits(v, n_data))
        ram[a] = v
    for a in {probe, *ram}:
        got = sdm.read(as_bits(a, n_addr))
        if a in ram:
            assert got is not None and got.tolist() == as_bits(ram[a], n_data)
        else:
            assert got is None
    assert sdm.n_locations == 2**n_addr  # a fixed memory never allocates


def kanerva(seed: int, n_bits: int = 256, n_locations: int = 2000) -> SDM:
    # d ~ Binomial(256, 1/2): P(d <= 111) ~ 2 %, about 40 active locations per access
    return SDM(
        BinarySpace(n_bits), storage="counter", radius=111, n_locations=n_locations, seed=seed
    )


@settings(max_examples=5, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_recall_from_clean_and_noisy_cues(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sdm = kanerva(seed)
    patterns = rng.integers(0, 2, (10, 256), dtype=np.uint8)  # low load: 10 patterns
    for p in patterns:
        sdm.write(p, p)  # autoassociative
    for p in patterns:
        got = sdm.read(p)
        assert got is not None and np.array_equal(got, p)
    noisy = patterns[0].copy()
    noisy[rng.choice(256, 20, replace=False)] ^= 1  # well inside the critical distance
    res = sdm.read_iterative(noisy, max_iter=10)
    assert res.converged and np.array_equal(res.value, patterns[0])
    assert 1 <= res.iterations <= 10


def test_iterative_read_reports_failure_to_converge() -> None:
    sdm = kanerva(1)
    rng = np.random.default_rng(1)
    for p in rng.integers(0, 2, (5, 256), dtype=np.uint8):
        sdm.write(p, p)
    far = rng.integers(0, 2, 256, dtype=np.uint8)
    res = sdm.read_iterative(far, max_iter=1)  # one read of a random cue: not a fixed point
    assert res.iterations == 1 and not res.converged


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 400), st.integers(0, 400), st.sampled_from([8, 16]))
def test_counters_saturate_and_never_wrap(n_ones: int, n_zeros: int, counter_bits: int) -> None:
    store = CounterStorage(4, counter_bits=counter_bits)
    store.append(1)
    idx = np.array([0])
    limit = 2 ** (counter_bits - 1) - 1
    for _ in range(n_ones):
        store.write(idx, np.array([1, 1, 0, 1]))
    assert store.data[0].tolist() == [
        min(n_ones, limit),
        min(n_ones, limit),
        -min(n_ones, limit),
        min(n_ones, limit),
    ]
    for _ in range(n_zeros):
        store.write(idx, np.array([0, 0, 0, 0]))
    expect = max(-limit, min(n_ones, limit) - n_zeros)
    assert store.data[0, 0] == expect
    assert store.data[0, 2] == max(-limit, -min(n_ones, limit) - n_zeros)
    assert np.all(np.abs(store.data[0].astype(int)) <= limit)


def test_bit_storage_overwrites_and_thresholds_at_half() -> None:
    sdm = SDM(BinarySpace(8), storage="bit", n_out=4, radius=0, locations=[[0] * 8, [1] * 8])
    sdm.write([0] * 8, [1, 1, 1, 1])
    sdm.write([0] * 8, [1, 0, 1, 0])  # overwrite, not OR
    got = sdm.read([0] * 8)
    assert got is not None and got.tolist() == [1, 0, 1, 0]
    wide = SDM(
        BinarySpace(8),
        storage="bit",
        n_out=4,
        radius=8,
        locations=[[0] * 8, [1] * 8, [1] * 4 + [0] * 4],
    )
    wide.write([0] * 8, [1, 1, 0, 0])  # radius 8: all three locations
    wide.stores[0].data[1] = pack_bits([1, 0, 0, 0])  # second location disagrees on bit 1
    got = wide.read([0] * 8)
    assert got is not None and got.tolist() == [1, 1, 0, 0]  # 2 of 3 vote 1 on bit 1


@settings(max_examples=10, deadline=None)
@given(st.integers(2, 6), st.floats(0.2, 1.0), st.integers(0, 1000))
def test_dynamic_allocation_keeps_eq_3_11_and_min_active(f: int, radius: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    sdm = SDM(
        RealSpace(3), storage="real", radius=radius, min_active=f, max_locations=10_000, seed=seed
    )
    xs = rng.normal(size=(30, 3))
    for x in xs:
        sdm.write(x, x)
    rows = sdm.rows
    sep = min_separation(f, radius)
    for i, j in itertools.combinations(range(len(rows)), 2):
        assert np.linalg.norm(rows[i] - rows[j]) >= sep - 1e-9
    # every input activates at least one location and the memory stayed well below 30 * F
    for x in xs:
        idx, _ = sdm.activate(x)
        assert len(idx) >= 1
    assert sdm.n_locations <= 30 * f


@pytest.mark.parametrize("policy", ["remove", "merge"])
def test_size_cap_forgets_gracefully(policy: str) -> None:
    rng = np.random.default_rng(0)
    sdm = SDM(
        RealSpace(2), storage="real", radius=0.05, max_locations=50, at_capacity=policy, seed=0
    )  # type: ignore[arg-type]
    xs = rng.uniform(-1, 1, (400, 2))
    for x in xs:
        sdm.write(x, 2 * x)
    assert sdm.n_locations == 50
    recent = xs[-1]
    got = sdm.read(recent)
    assert got is not None
    np.testing.assert_allclose(got, 2 * recent, atol=0.3 if policy == "merge" else 1e-12)
    if policy == "merge":  # merged locations keep the writes of both
        assert sdm.stores[0].writes[: sdm.n_locations].max() > 1


@pytest.mark.parametrize("policy", ["remove", "merge"])
def test_at_the_cap_a_novel_address_still_gets_min_active_locations(policy: str) -> None:
    """Room is made for every location the write adds (F - F'), not for one, in binary and
    real spaces alike."""
    f = 4
    for space, radius, x_of in (
        (RealSpace(2), 0.2, lambda r: r.uniform(-5, 5, 2)),
        (BinarySpace(64), 12, lambda r: r.integers(0, 2, 64).astype(np.uint8)),
    ):
        rng = np.random.default_rng(1)
        sdm = SDM(
            space,
            storage="real" if isinstance(space, RealSpace) else "counter",
            radius=radius,
            min_active=f,
            max_locations=40,
            at_capacity=policy,  # type: ignore[arg-type]
            seed=0,
        )
        for _ in range(60):
            x = x_of(rng)
            sdm.write(x, x)
        assert sdm.n_locations == 40
        x = x_of(rng)  # a novel address, far from everything
        sdm.write(x, x)
        idx, _ = sdm.activate(x)
        assert len(idx) >= f - 1  # the separation rule may reject one random candidate
        assert sdm.n_locations <= 40


def test_damage_erases_a_fraction_deterministically() -> None:
    def build() -> SDM:
        s = SDM(RealSpace(2), storage="real", seed=3)
        for x in np.random.default_rng(0).normal(size=(100, 2)):
            s.write(x, x)
        return s

    a, b = build(), build()
    assert a.damage(0.25, seed=7) == 25 and a.n_locations == 75
    b.damage(0.25, seed=7)
    np.testing.assert_array_equal(a.rows, b.rows)
    assert a.damage(1.0) == 75 and a.read([0.0, 0.0]) is None
    with pytest.raises(MemoryInputError, match="fraction"):
        a.damage(1.5)


def test_partial_cue_and_field_weights() -> None:
    enc = Encoder([Field("j", 0, 15, levels=16), Field("img", 0, 15, levels=16)], code="sum")
    sdm = SDM(BinarySpace(enc.n_bits), storage="bit", k_active=1)
    for j, img in [(2, 3), (9, 12), (14, 14)]:
        sdm.write(enc.encode([j, img]), enc.encode([j, img]))
    cue = enc.encode([9, 3])  # right joints, image of another experience
    wrong = sdm.read(cue)
    assert wrong is not None and enc.decode(wrong).tolist() == [2.0, 3.0]  # nearest overall
    joints_only = sdm.read(cue, weights=enc.mask(["j"]))
    assert joints_only is not None and enc.decode(joints_only).tolist() == [9.0, 12.0]
    heavy = sdm.read(enc.encode([8, 3]), weights=enc.bit_weights({"j": 60.0, "img": 1.0}))
    assert heavy is not None and enc.decode(heavy).tolist() == [9.0, 12.0]  # Eq. 8.4 weighting


def test_same_seed_same_memory() -> None:
    def build(seed: int) -> SDM:
        s = SDM(RealSpace(4), storage="real", radius=0.5, min_active=4, seed=seed)
        for x in np.random.default_rng(1).normal(size=(40, 4)):
            s.write(x, x)
        return s

    np.testing.assert_array_equal(build(5).rows, build(5).rows)
    assert not np.array_equal(build(5).rows, build(6).rows)


def test_bad_input_names_the_problem() -> None:
    sdm = SDM(RealSpace(3), storage="real")
    with pytest.raises(MemoryInputError, match=r"address\[1\]"):
        sdm.write([0.0, np.nan, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(MemoryInputError, match="address"):
        sdm.write([0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(MemoryInputError, match="data"):
        sdm.write([0.0, 0.0, 0.0], [0.0, np.inf, 0.0])
    with pytest.raises(MemoryInputError, match="bits"):
        SDM(BinarySpace(4)).write([0, 2, 0, 1], [0, 1, 0, 1])
    with pytest.raises(MemoryInputError, match="radius"):
        SDM(RealSpace(3), radius=-1.0)
    assert sdm.nearest_distance([0.0, 0.0, 0.0]) == float("inf")


def test_distance_profile_eq_5_5() -> None:
    sdm = SDM(RealSpace(1), storage="real", locations=[[0.0], [1.0], [3.0]])
    assert sdm.distance_profile([0.5]) == (0.5, 0.5, pytest.approx((0.5 + 0.5 + 2.5) / 3))
