"""The wire contract: every message round-trips; decoding is strict and only raises ProtocolError."""

from __future__ import annotations

import dataclasses
import threading

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telesdm.protocol import (
    DECODE_REASONS,
    MAX_MESSAGE_BYTES,
    MESSAGE_TYPES,
    PROTOCOL_VERSION,
    ArmState,
    AssistReply,
    AssistRequest,
    Headers,
    Health,
    IntentEstimate,
    JointCommand,
    Keys,
    LeaseReply,
    LeaseRequest,
    ProtocolError,
    RobotInfo,
    decode,
    encode,
)
from telesdm.protocol.mobile import N_BEAMS, N_SLICES, BaseState, EdgeSlices, LaserScan, RoomBelief

V6 = np.arange(6, dtype=np.float32) * 0.1
HEAD = {"robot": "pa10", "seq": 7, "stamp_ns": 1_700_000_000_000_000_000}
MOBILE_SAMPLES = [  # the mobile base's (protocol/mobile.py)
    BaseState(**HEAD, x_m=2.0, y_m=3.4, heading_deg=90.0, room="Office 1", day=1000),
    LaserScan(**HEAD, ranges=np.linspace(0.1, 30, N_BEAMS).astype(np.float32), heading_deg=1.5),
    EdgeSlices(**HEAD, counts=np.arange(N_SLICES, dtype=np.float32), heading_deg=1.5),
    RoomBelief(
        **HEAD,
        scan_seq=7,
        rooms=["Lab 1", "Office 1"],
        belief=np.array([0.25, 0.75], np.float32),
        theta=np.array([3.0, 1.0], np.float32),
        best="Office 1",
        confidence=0.5,
    ),
]
SAMPLES = [
    JointCommand(**HEAD, client="op", q=V6),
    ArmState(
        **HEAD,
        q=V6,
        dq=V6,
        tau=V6,
        q_cmd=V6,
        tool_pos=V6[:3],
        tool_quat=np.array([1, 0, 0, 0], np.float32),
        force=V6[:3],
        touched="left_object",
        side="front",
        mode="teleop",
        controller="op",
        cmd_seq=3,
    ),
    LeaseRequest(
        **HEAD, client="op", action="acquire", duration_ms=500, role="assist", key=b"\x07" * 256
    ),
    LeaseReply(**HEAD, granted=True, holder="op", expires_ns=5, lease="1a2b", key=b"\x05" * 256),
    RobotInfo(
        **HEAD,
        joint_names=list("abcdef"),
        q_min=V6,
        q_max=V6,
        v_max=V6,
        q_home=V6,
        urdf="<robot/>",
        scene={"name": "s", "objects": [{"center": [1.0, 2.0, 3.0]}]},
        state_rate_hz=250.0,
    ),
    IntentEstimate(
        **HEAD,
        classes=["a", "b"],
        proba=np.array([0.25, 0.75], np.float32),
        belief=np.array([1.0, 2.0], np.float32),
        label="b",
        confidence=0.75,
        progress=0.5,
        decided=True,
        unknown=False,
        novelty=0.1,
        offer=True,
        trajectory="3f9a1c2b-7",
        keyframes=12,
        reason="",
    ),
    AssistRequest(**HEAD, client="viewer", action="accept", task="top_object"),
    AssistReply(**HEAD, state="running", task="top_object", success=False, detail="x"),
    *MOBILE_SAMPLES,
    Health(**HEAD, source="server", counters={"accepted": 3}, figures={"jitter": 0.5}),
]


def _eq(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray):
        return np.array_equal(a, np.asarray(b))
    return a == b


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg: object) -> None:
    out = decode(encode(msg), type(msg))  # type: ignore[arg-type]
    for f in dataclasses.fields(msg):  # type: ignore[arg-type]
        assert _eq(getattr(msg, f.name), getattr(out, f.name)), f.name


def test_every_type_has_a_sample() -> None:
    assert {type(m) for m in SAMPLES} == set(MESSAGE_TYPES.values())


def test_header_and_compact_arrays() -> None:
    raw = msgpack.unpackb(encode(SAMPLES[0]))
    assert raw["v"] == PROTOCOL_VERSION and raw["t"] == "cmd"
    assert (raw["r"], raw["s"], raw["ns"]) == ("pa10", 7, HEAD["stamp_ns"])
    assert raw["q"] == V6.astype("<f4").tobytes()
    assert len(encode(SAMPLES[0])) < 80


UNDECIDED = IntentEstimate(
    **HEAD,
    classes=["a", "b"],
    proba=np.array([0.5, 0.5], np.float32),
    belief=np.array([0.5, 0.5], np.float32),
    trajectory="3f9a1c2b-8",
    keyframes=3,
    reason="consecutive keyframes",
)


def test_an_estimate_says_its_trajectory_keyframes_and_why_it_is_not_decided() -> None:
    out = decode(encode(UNDECIDED), IntentEstimate)
    assert (out.trajectory, out.keyframes, out.reason, out.decided) == (
        "3f9a1c2b-8",
        3,
        "consecutive keyframes",
        False,
    )


def test_an_estimate_of_a_service_older_than_its_trajectory_fields_decodes() -> None:
    """A version-2 service from before ``trajectory``, ``keyframes`` and ``reason`` sends
    none of them: the estimate decodes with their defaults."""
    old = _raw(UNDECIDED, trajectory=None, keyframes=None, reason=None)
    assert not {"trajectory", "keyframes", "reason"} & set(msgpack.unpackb(old))
    out = decode(old, IntentEstimate)
    assert (out.trajectory, out.keyframes, out.reason) == ("", 0, "")
    assert out.classes == ["a", "b"]


@pytest.mark.parametrize(
    "changes", [{"trajectory": 7}, {"keyframes": "3"}, {"keyframes": True}, {"reason": None}]
)
def test_an_estimates_trajectory_fields_of_the_wrong_type_are_refused(
    changes: dict[str, object],
) -> None:
    d = msgpack.unpackb(encode(UNDECIDED))
    d.update(changes)
    with pytest.raises(ProtocolError) as info:
        decode(msgpack.packb(d, use_bin_type=True), IntentEstimate)
    assert info.value.reason == "bad_field" and next(iter(changes)) in info.value.detail


def _raw(msg: object, **changes: object) -> bytes:
    d = msgpack.unpackb(encode(msg))  # type: ignore[arg-type]
    for k, v in changes.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    return msgpack.packb(d, use_bin_type=True)


@pytest.mark.parametrize(
    ("payload", "expected", "reason"),
    [
        (b"\xc1", None, "not_msgpack"),
        (msgpack.packb("x"), None, "bad_header"),
        (_raw(SAMPLES[0], v=PROTOCOL_VERSION + 1), None, "bad_version"),
        (_raw(SAMPLES[0], v=1), None, "bad_version"),  # a peer of the token era
        (_raw(SAMPLES[0], token="sniffed"), None, "unknown_field"),
        (_raw(SAMPLES[0], t="nope"), None, "unknown_type"),
        (encode(SAMPLES[0]), ArmState, "wrong_type"),
        (_raw(SAMPLES[0], client=None), None, "missing_field"),
        (_raw(SAMPLES[0], extra=1), None, "unknown_field"),
        (_raw(SAMPLES[0], client=5), None, "bad_field"),
        (_raw(SAMPLES[0], s=True), None, "bad_field"),
        (_raw(SAMPLES[0], s=-1), None, "bad_field"),
        (_raw(SAMPLES[0], q=[1.0] * 6), None, "bad_field"),
        (_raw(SAMPLES[0], q=b"\x00" * 5), None, "bad_shape"),
        (_raw(SAMPLES[0], q=np.zeros(5, "<f4").tobytes()), None, "bad_shape"),
        (_raw(SAMPLES[0], q=np.full(6, np.nan, "<f4").tobytes()), None, "not_finite"),
        (_raw(SAMPLES[-1], figures={"x": float("inf")}), None, "not_finite"),
        (b"\x90" * (MAX_MESSAGE_BYTES + 1), None, "too_large"),
    ],
)
def test_strict_decoding(payload: bytes, expected: type | None, reason: str) -> None:
    with pytest.raises(ProtocolError) as info:
        decode(payload, expected)
    assert info.value.reason == reason
    assert reason in DECODE_REASONS
    assert info.value.raw_size == len(payload)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_only_raise_protocol_error(payload: bytes) -> None:
    try:
        decode(payload)
    except ProtocolError:
        pass


_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=8)
    | st.binary(max_size=64),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4)
    ),
    max_leaves=10,
)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(SAMPLES),
    st.dictionaries(
        st.sampled_from(["v", "t", "r", "s", "ns", "q", "client", "scene", "counters", "proba"]),
        _values,
        max_size=3,
    ),
)
def test_mutated_messages_only_raise_protocol_error(
    msg: object, changes: dict[str, object]
) -> None:
    d = msgpack.unpackb(encode(msg))  # type: ignore[arg-type]
    d.update(changes)
    try:
        decode(msgpack.packb(d, use_bin_type=True))
    except ProtocolError:
        pass


def test_keys() -> None:
    k = Keys("arm2")
    assert (
        k.state == "telesdm/arm2/state"
        and k.alive("client", "op") == "telesdm/arm2/alive/client/op"
    )
    assert k.alive_all == "telesdm/arm2/alive/**"


def test_the_codec_module_is_re_exported_and_registers_every_type() -> None:
    """``protocol`` is the import path; ``codec`` holds the implementation behind it."""
    import telesdm.protocol as protocol
    import telesdm.protocol.codec as codec

    for name in codec.__all__:
        if name not in ("f32", "register"):
            assert getattr(protocol, name) is getattr(codec, name), name
    assert set(protocol.MESSAGE_TYPES.values()) == set(codec._TYPES.values())
    with pytest.raises(ValueError, match="taken"):
        codec.register(type("Fake", (protocol.JointCommand,), {}))


def test_headers_number_one_stream_without_gaps_or_repeats_across_threads() -> None:
    """Four threads sending on one stream (the intention service's estimates and replies)."""
    headers = Headers("pa10", clock_ns=lambda: 42)
    seqs: list[list[int]] = [[] for _ in range(4)]

    def send(out: list[int]) -> None:
        for _ in range(5000):
            out.append(headers.next()["seq"])

    threads = [threading.Thread(target=send, args=(out,)) for out in seqs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    every = sorted(s for out in seqs for s in out)
    assert every == list(range(1, 20_001)) and headers.seq == 20_000
    assert headers.at(7) == {"robot": "pa10", "seq": 7, "stamp_ns": 42}
    msg = JointCommand(**headers.next(), client="op", q=np.zeros(6, np.float32))
    assert decode(encode(msg), JointCommand).seq == 20_001
