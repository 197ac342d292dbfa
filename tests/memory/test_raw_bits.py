"""The thesis' bitwise mode: raw IEEE-754 bits of the doubles (Eq. 5.2, 832 bits)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.memory import Encoder, Field, FieldRangeError, MemoryInputError, SequenceMemory
from telesdm.memory.spaces import hamming

EQ_5_2 = [Field(n, -4.0, 4.0) for n in ("j1", "j2", "j3", "j4", "j5", "j6")]
EQ_5_2 += [Field(n, -2.0, 2.0) for n in ("x", "y", "z", "roll", "pitch", "yaw")]
EQ_5_2 += [
    Field("seq_id", 0, 63, levels=64, raw="uint32"),
    Field("i", 0, 999, levels=1000, raw="uint32"),
]
RAW = Encoder(EQ_5_2, code="ieee754")
doubles = st.floats(allow_nan=False, allow_infinity=True, allow_subnormal=True)


def bits_of(v: float) -> int:
    return int(np.array([v], dtype=np.float64).view(np.uint64)[0])


def test_eq_5_2_is_832_bits_with_the_machine_layout() -> None:
    assert RAW.n_bits == 12 * 64 + 2 * 32 == 832
    bits = RAW.encode([0.1234567] * 12 + [5, 17])
    assert "".join(map(str, bits[:12])) == "001111111011"  # sign 0, exponent 0x3fb of 0.12
    assert int("".join(map(str, bits[-32:])), 2) == 17  # i as a 4-byte integer


@settings(max_examples=200, deadline=None)
@given(st.lists(doubles, min_size=12, max_size=12), st.integers(0, 63), st.integers(0, 999))
def test_round_trip_is_exact(values: list[float], seq_id: int, i: int) -> None:
    state = np.array([*values, seq_id, i], dtype=np.float64)
    back = RAW.decode(RAW.encode(state))
    np.testing.assert_array_equal(back.view(np.uint64), state.view(np.uint64))  # -0.0 too


@settings(max_examples=200, deadline=None)
@given(doubles, doubles)
def test_hamming_distance_counts_the_differing_machine_bits(a: float, b: float) -> None:
    enc = Encoder([Field("v", -1.0, 1.0)], code="ieee754")
    assert hamming(enc.encode([a]), enc.encode([b])) == (bits_of(a) ^ bits_of(b)).bit_count()


@settings(max_examples=100, deadline=None)
@given(st.floats(-1e6, 1e6, allow_subnormal=False), st.integers(0, 63))
def test_flipping_bit_k_flips_bit_63_minus_k_of_the_double(v: float, k: int) -> None:
    enc = Encoder([Field("v", -1.0, 1.0)], code="ieee754")
    bits = enc.encode([v])
    bits[k] ^= 1
    flipped = enc.decode(bits)[0]
    assert bits_of(flipped) == bits_of(v) ^ (1 << (63 - k))
    assert hamming(bits, enc.encode([v])) == 1


def test_neighbouring_doubles_and_a_sign_flip() -> None:
    enc = Encoder([Field("v", -1.0, 1.0)], code="ieee754")
    x = 0.3
    b = bits_of(x)  # one ulp up: the carry through the trailing ones of the mantissa
    assert hamming(enc.encode([x]), enc.encode([np.nextafter(x, 1.0)])) == (b ^ (b + 1)).bit_count()
    assert hamming(enc.encode([x]), enc.encode([-x])) == 1  # only the sign bit
    # non-proportional: 0.5 and 0.4999999 are a hair apart but differ in most mantissa bits
    assert hamming(enc.encode([0.5]), enc.encode([0.4999999])) > 20


def test_float32_and_uint32_fields() -> None:
    enc = Encoder(
        [Field("f", -1, 1, raw="float32"), Field("n", 0, 9, levels=10, raw="uint32")],
        code="ieee754",
    )
    assert enc.n_bits == 64
    np.testing.assert_array_equal(enc.decode(enc.encode([0.1, 7])), [np.float32(0.1), 7.0])
    with pytest.raises(MemoryInputError, match="n"):
        enc.encode([0.0, 2.5])
    with pytest.raises(FieldRangeError, match="n"):
        enc.encode([0.0, 12])
    with pytest.raises(MemoryInputError, match="code"):
        enc.quantise([0.0, 1])
    with pytest.raises(MemoryInputError, match="raw"):
        Field("g", 0, 1, raw="int8")  # type: ignore[arg-type]


def test_a_sequence_memory_of_raw_bits_learns_saves_and_replays() -> None:
    t = np.linspace(0, 1, 40)[:, None]
    traj = np.hstack(
        [np.sin(3 * t + k) for k in range(12)] + [np.zeros_like(t), np.arange(40)[:, None]]
    )
    mem = SequenceMemory(14, mode="binary", encoder=RAW, radius=10, weights=[1.0] * 12 + [0, 0])
    mem.learn(traj)
    np.testing.assert_array_equal(mem.predict(traj[7]), traj[8])  # exact doubles back
    again = SequenceMemory.from_state_dict(*mem.state_dict())
    assert again.encoder is not None and again.encoder.code == "ieee754"
    np.testing.assert_array_equal(again.predict(traj[20]), traj[21])
