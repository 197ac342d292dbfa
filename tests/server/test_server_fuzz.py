"""Fuzz the command and lease endpoints of a server subprocess over Zenoh.

Random bytes, wrong types, NaN and inf, huge arrays, stale and repeated sequence numbers: the
server keeps running, the arm never leaves its joint limits, and every command is counted
exactly once -- accepted, or rejected with the reason a model of the checks predicts.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from telesdm.protocol import (
    MAX_COMMAND_BYTES,
    JointCommand,
    Keys,
    LeaseReply,
    LeaseRequest,
    decode,
    encode,
    now_ns,
)
from telesdm.protocol.bus import BusConfig, open_session, zenoh
from telesdm.protocol.robot_link import RobotLink
from tests.support import free_port
from tests.support.processes import server_process

FUZZ_SETTINGS = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@dataclass
class Rig:
    proc: Any
    session: zenoh.Session
    link: RobotLink
    raw_pub: Any
    q_min: np.ndarray
    q_max: np.ndarray
    violations: list[np.ndarray] = field(default_factory=list)
    n_states: list[int] = field(default_factory=lambda: [0])
    last_seq: int = 0

    def counters(self) -> dict[str, int]:
        return self.link.health().counters

    def wait_counted(self, base: dict[str, int], n: int, prefix: tuple[str, ...]) -> dict[str, int]:
        """Wait until ``n`` more outcomes with these counter prefixes are counted."""
        deadline = time.monotonic() + 10.0
        while True:
            now = self.counters()
            total = sum(v - base.get(k, 0) for k, v in now.items() if k.startswith(prefix))
            if total >= n or time.monotonic() > deadline:
                return now
            time.sleep(0.01)


@pytest.fixture(scope="module")
def rig() -> Iterator[Rig]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        server_process(endpoint, "--lockstep") as proc,
        open_session(BusConfig(connect=(endpoint,))) as session,
        RobotLink(session, client_id="fuzzer") as link,
    ):
        info = link.info()
        assert link.acquire(duration_ms=10_000).granted
        r = Rig(
            proc=proc,
            session=session,
            link=link,
            raw_pub=session.declare_publisher(Keys("pa10").command),
            q_min=info.q_min,
            q_max=info.q_max,
        )

        def watch(state: Any) -> None:
            r.n_states[0] += 1
            if np.any(state.q < r.q_min - 1e-3) or np.any(state.q > r.q_max + 1e-3):
                r.violations.append(state.q)

        link.on_state(watch)
        r.last_seq = link.step(info.q_home).cmd_seq  # the server's sequence and the model's agree
        yield r
        r.raw_pub.undeclare()
        assert proc.poll() is None, "the server died during the fuzzing"
        assert not r.violations, f"arm left its limits: {r.violations[:3]}"


# -- command payloads: (payload bytes, predicted reason or None for 'any rejection') --------

finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def holder_command(draw: st.DrawFn) -> dict[str, Any]:
    return {
        "kind": "holder",
        "q": draw(st.lists(finite_or_not, min_size=6, max_size=6)),
        "seq_step": draw(st.sampled_from([-1, 0, 1, 1, 1, 7])),
        # -50: sent "from the future" (a clock that stepped forward): on time, it lowers the
        # server's delay floor by 50 ms, well inside the 500 ms bound.
        "age_ms": draw(st.sampled_from([0, 0, 0, 5_000, -50])),
    }


other_payload = st.one_of(
    st.binary(max_size=300).map(lambda b: {"kind": "raw", "payload": b}),
    st.integers(0, 300_000).map(lambda n: {"kind": "array", "n": n}),
    st.sampled_from(["intruder", ""]).map(lambda c: {"kind": "client", "client": c}),
    st.just({"kind": "robot"}),
    st.dictionaries(
        st.sampled_from(["v", "t", "r", "s", "ns", "q", "client", "x"]),
        st.one_of(
            st.none(),
            st.integers(-(2**63), 2**64 - 1),
            st.floats(),
            st.text(max_size=5),
            st.binary(max_size=30),
            st.lists(st.integers(0, 3), max_size=3),
        ),
        max_size=3,
    ).map(lambda d: {"kind": "mutate", "changes": d}),
)


def _build(rig: Rig, op: dict[str, Any]) -> tuple[bytes, bytes | None, str | None]:
    """The payload, its tag and the predicted reason ("" = accepted, None = some rejection).

    The holder's payloads carry the tag of the lease's key (whatever they hold); the others
    carry none, so that no mutation can make them acceptable."""
    key = rig.link.lease_key
    assert key is not None

    def tagged(payload: bytes, reason: str | None) -> tuple[bytes, bytes | None, str | None]:
        return payload, key.tag(payload), reason

    head = {"robot": "pa10", "stamp_ns": now_ns(), "client": "fuzzer"}
    kind = op["kind"]
    if kind == "holder":
        seq = max(rig.last_seq + op["seq_step"], 0)
        with np.errstate(over="ignore"):
            q32 = np.asarray(op["q"], dtype=np.float64).astype(np.float32)
        stamp = head["stamp_ns"] - op["age_ms"] * 1_000_000
        payload = encode(JointCommand(**{**head, "stamp_ns": stamp}, seq=seq, q=q32))
        if not np.isfinite(q32).all():
            return tagged(payload, "not_finite")
        if seq <= rig.last_seq:
            return tagged(payload, "seq_not_increasing")
        if op["age_ms"] > 0:
            return tagged(payload, "stale")
        rig.last_seq = seq
        return tagged(payload, "")
    if kind == "raw":
        return op["payload"], None, None
    if kind == "array":
        n = op["n"]
        payload = encode(JointCommand(**head, seq=rig.last_seq + 1, q=np.zeros(n, np.float32)))
        if n == 6:
            rig.last_seq += 1
            return tagged(payload, "")
        return tagged(payload, "too_large" if len(payload) > MAX_COMMAND_BYTES else "bad_shape")
    if kind == "client":
        cmd = JointCommand(**{**head, "client": op["client"]}, seq=10**9, q=np.zeros(6, np.float32))
        return tagged(encode(cmd), "no_lease")
    if kind == "robot":
        cmd = JointCommand(**{**head, "robot": "other"}, seq=10**9, q=np.zeros(6, np.float32))
        return tagged(encode(cmd), "wrong_robot")
    # From a client without the lease's key: nothing it changes makes it acceptable.
    intruder = {**head, "client": "intruder"}
    base = msgpack.unpackb(encode(JointCommand(**intruder, seq=1, q=np.zeros(6, np.float32))))
    base.update(op["changes"])
    return msgpack.packb(base, use_bin_type=True), None, None


@FUZZ_SETTINGS
@given(ops=st.lists(st.one_of(holder_command(), other_payload), min_size=1, max_size=8))
def test_fuzz_command_endpoint(rig: Rig, ops: list[dict[str, Any]]) -> None:
    before = rig.counters()
    built = [_build(rig, op) for op in ops]
    for payload, tag, _ in built:
        rig.raw_pub.put(payload, attachment=tag)
    after = rig.wait_counted(before, len(built), ("accepted", "rejected/"))
    delta = {k: v - before.get(k, 0) for k, v in after.items() if v != before.get(k, 0)}
    counted = {k: v for k, v in delta.items() if k == "accepted" or k.startswith("rejected/")}
    assert sum(counted.values()) == len(built), (counted, ops)
    predicted: dict[str, int] = {}
    for _, _, reason in built:
        if reason is not None:
            key = "accepted" if reason == "" else f"rejected/{reason}"
            predicted[key] = predicted.get(key, 0) + 1
    for key, n in predicted.items():
        assert counted.get(key, 0) >= n, (key, counted, predicted)
    n_unpredicted = sum(r is None for _, _, r in built)
    assert sum(counted.values()) - sum(predicted.values()) == n_unpredicted
    # Unpredicted payloads (random or mutated) must never have been accepted.
    assert counted.get("accepted", 0) == predicted.get("accepted", 0)


lease_payload = st.one_of(
    st.binary(max_size=200),
    st.builds(
        lambda client, action, duration, role, seq: encode(
            LeaseRequest(
                robot="pa10",
                seq=seq,
                stamp_ns=now_ns(),
                client=client,
                action=action,
                duration_ms=duration,
                role=role,
            )
        ),
        st.text(max_size=12).filter(lambda c: c != "fuzzer"),
        st.sampled_from(["acquire", "renew", "release", "steal", ""]),
        st.integers(-(2**63), 2**63 - 1),
        st.sampled_from(["teleop", "assist", "root"]),
        st.integers(0, 2**63),
    ),
)


@FUZZ_SETTINGS
@given(payloads=st.lists(lease_payload, min_size=1, max_size=5))
def test_fuzz_lease_endpoint(rig: Rig, payloads: list[bytes]) -> None:
    before = rig.counters()
    for payload in payloads:
        replies = [r.ok for r in rig.session.get(Keys("pa10").lease, payload=payload) if r.ok]
        assert len(replies) == 1, "every lease request gets exactly one reply"
        rep = decode(replies[0].payload.to_bytes(), LeaseReply)
        assert not rep.granted and rep.reason
        assert rep.holder == "fuzzer"
    after = rig.counters()
    refused = sum(v - before.get(k, 0) for k, v in after.items() if k.startswith("lease_rejected/"))
    assert refused == len(payloads)
    assert rig.link.holds_lease
