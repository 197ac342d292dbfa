"""Encoders: Table 5.1, Gray and sum-code distance laws, range errors naming the field."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.memory import Encoder, Field, FieldRangeError, MemoryInputError, RealEncoder
from telesdm.memory.spaces import hamming


def test_table_5_1() -> None:
    binary = Encoder([Field("u", 0, 15, levels=16)], code="binary")  # 4 bits as in the table
    summ = Encoder([Field("u", 0, 8, levels=9)], code="sum")  # 8 bits, sc(u) = u - a
    rows = {
        0: ("0000", "00000000"),
        1: ("0001", "00000001"),
        3: ("0011", "00000111"),
        4: ("0100", "00001111"),
        8: ("1000", "11111111"),
    }
    for u, (b, s) in rows.items():
        assert "".join(map(str, binary.encode([u]))) == b
        assert "".join(map(str, summ.encode([u]))) == s


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 63), st.integers(0, 63))
def test_sum_code_hamming_is_arithmetic_distance(u: int, v: int) -> None:
    enc = Encoder([Field("a", 0, 63, levels=64)], code="sum")
    assert hamming(enc.encode([u]), enc.encode([v])) == abs(u - v)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 254))
def test_gray_neighbours_differ_in_one_bit(u: int) -> None:
    enc = Encoder([Field("a", 0, 255, levels=256)], code="gray")
    assert hamming(enc.encode([u]), enc.encode([u + 1])) == 1


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(["binary", "gray", "sum"]), st.lists(st.integers(0, 30), min_size=3, max_size=3)
)
def test_decode_inverts_encode(code: str, us: list[int]) -> None:
    fields = [
        Field("j1", -1.0, 2.0, levels=31),
        Field("x", 0.0, 0.5, levels=31),
        Field("i", 0, 30, levels=31),
    ]
    enc = Encoder(fields, code=code)  # type: ignore[arg-type]
    values = np.array([f.low + u / 30 * (f.high - f.low) for f, u in zip(fields, us, strict=True)])
    np.testing.assert_allclose(enc.decode(enc.encode(values)), values, atol=1e-12)
    np.testing.assert_array_equal(enc.decode_levels(enc.encode(values)), us)


def test_errors_name_the_field() -> None:
    enc = Encoder([Field("j1", -1, 1), Field("j2", -2, 2)])
    with pytest.raises(FieldRangeError) as info:
        enc.encode([0.0, 2.5])
    assert info.value.field == "j2" and info.value.value == 2.5 and "j2" in str(info.value)
    with pytest.raises(MemoryInputError, match="j1"):
        enc.encode([np.nan, 0.0])
    with pytest.raises(MemoryInputError, match="j2"):
        enc.encode({"j1": 0.0})
    with pytest.raises(MemoryInputError, match="bad"):
        Field("bad", 1.0, 1.0)
    with pytest.raises(FieldRangeError, match="j1"):
        RealEncoder([Field("j1", -1, 1)]).encode([3.0])


def test_masks_and_weights_cover_field_bits() -> None:
    enc = Encoder([Field("a", 0, 1, levels=8), Field("b", 0, 1, levels=4)], code="sum")
    assert enc.n_bits == 7 + 3
    np.testing.assert_array_equal(enc.mask(["b"]), [0] * 7 + [1] * 3)
    np.testing.assert_array_equal(enc.bit_weights({"a": 2.0, "b": 60.0}), [2.0] * 7 + [60.0] * 3)
    assert Encoder.from_dict(enc.to_dict()).slices == enc.slices


def test_real_encoder_round_trip() -> None:
    enc = RealEncoder([Field("j1", -3.0, 3.0), Field("z", 0.0, 1.5)], scale=2.0)
    v = np.array([1.5, 0.3])
    np.testing.assert_allclose(enc.encode(v), [1.5, 0.4])
    np.testing.assert_allclose(enc.decode(enc.encode(v)), v)
