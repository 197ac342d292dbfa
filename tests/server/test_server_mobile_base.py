"""The mobile base live (``--scene office``) and its room localiser, on a real Zenoh bus."""

from __future__ import annotations

import logging
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from telesdm.cli import parse
from telesdm.memory.persistence import load_archive, save_archive
from telesdm.mobile.layout import HALLWAY_REACH_M, ROOMS, SIMILAR_ROOMS
from telesdm.mobile.localisation import MultiSDMLocaliser
from telesdm.mobile.localiser_file import (
    TrainedRooms,
    load_localiser,
    save_localiser,
    train_rooms,
)
from telesdm.mobile.visits import Sensing, capture, collect, crossmodal_vector, modality_blocks
from telesdm.mobile.world import OfficeWorld
from telesdm.protocol import Headers, decode, encode
from telesdm.protocol.bus import BusConfig, open_session, zenoh
from telesdm.protocol.mobile import BaseState, EdgeSlices, LaserScan, MobileKeys, RoomBelief
from telesdm.server.config import ServerConfig
from telesdm.server.localise_service import LocaliseService, trained_rooms
from telesdm.server.mobile_base import MobileBaseServer
from telesdm.server.mobile_config import LocaliseConfig, OfficeConfig
from tests.support.processes import start_cli, stop_process

ROBOT = "base"
CAPTURE_XY = {r.name: r.capture_xy_m for r in ROOMS}


class Inbox:
    """Every message of the given keys, decoded, by key; waits on conditions."""

    def __init__(self, session: zenoh.Session, keys: dict[str, str]) -> None:
        self.got: dict[str, list] = {name: [] for name in keys}
        self._cond = threading.Condition()
        self._subs = [
            session.declare_subscriber(key, self._taker(name)) for name, key in keys.items()
        ]

    def _taker(self, name: str):  # type: ignore[no-untyped-def]
        def take(sample: zenoh.Sample) -> None:
            msg = decode(sample.payload.to_bytes())
            with self._cond:
                self.got[name].append(msg)
                self._cond.notify_all()

        return take

    def wait(self, condition, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
        with self._cond:
            return self._cond.wait_for(lambda: condition(self.got), timeout_s)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def test_the_office_server_publishes_722_beam_scans_with_their_edge_slices_and_pose(
    endpoint: str, tmp_path: Path
) -> None:
    log = tmp_path / "server.log"
    proc = start_cli(
        "server", "--scene", "office", "--robot", ROBOT, "--listen", endpoint,
        "--office-rooms", "Office 1", "Hallway 2", "--office-rate-hz", "5",
        log=log,
    )  # fmt: skip
    try:
        with open_session(BusConfig(robot=ROBOT, connect=(endpoint,))) as session:
            k = MobileKeys(ROBOT)
            inbox = Inbox(session, {"scan": k.scan, "edges": k.edges, "state": k.state})
            try:
                ok = inbox.wait(lambda got: min(len(v) for v in got.values()) >= 3, 60.0)
                assert ok, log.read_text()[-2000:]
            finally:
                inbox.close()
    finally:
        rc = stop_process(proc)
    assert rc == 0, log.read_text()[-2000:]
    scans: list[LaserScan] = inbox.got["scan"]
    edges = {m.seq: m for m in inbox.got["edges"]}
    states = {m.seq: m for m in inbox.got["state"]}
    for scan in scans:
        assert isinstance(scan, LaserScan) and scan.ranges.shape == (722,)
        assert 0.0 < scan.ranges.min() and scan.ranges.max() <= scan.max_range_m
        assert scan.max_range_m == 30.0
    paired = [s.seq for s in scans if s.seq in edges and s.seq in states]
    assert len(paired) >= 2
    for seq in paired:
        e, st = edges[seq], states[seq]
        assert isinstance(e, EdgeSlices) and e.counts.shape == (36,) and e.counts.sum() > 0
        assert isinstance(st, BaseState) and st.day == 1000
        assert abs((e.heading_deg - st.heading_deg + 180) % 360 - 180) < 5  # compass error
    assert {st.room for st in states.values()} <= {"", "Hallway 1", "Office 1", "Hallway 2"}
    assert [s.seq for s in scans] == sorted(s.seq for s in scans)


@pytest.fixture(scope="module")
def similar_rooms() -> TrainedRooms:
    """The localiser of --quick: the 8 rooms of SIMILAR_ROOMS, 3 training days each."""
    with OfficeWorld(seed=0) as world:
        return train_rooms(world, Sensing(), [r for r in ROOMS if r.name in SIMILAR_ROOMS], days=3)


@pytest.mark.slow
def test_the_localiser_names_the_true_room_for_most_of_a_tour(
    endpoint: str, similar_rooms: TrainedRooms
) -> None:
    """A tour of the 8 rooms, 8x real time, on a test day (1000) never trained on: right
    at the capture points (as trained) and mostly right on the way in and out as well."""
    office = OfficeConfig(
        rooms=SIMILAR_ROOMS, rate_hz=5.0, speed_m_s=1.0, turn_deg_s=90.0, time_scale=8.0
    )
    listen, connect = (
        BusConfig(robot=ROBOT, listen=(endpoint,)),
        BusConfig(robot=ROBOT, connect=(endpoint,)),
    )
    base = MobileBaseServer(ServerConfig(bus=listen, scene=Path("office"), office=office))
    tour_s = base.tour.duration_s / office.time_scale
    with base, open_session(connect) as session:
        k = MobileKeys(ROBOT)
        inbox = Inbox(session, {"state": k.state, "belief": k.belief})
        try:
            with LocaliseService(LocaliseConfig(bus=connect), similar_rooms, session):
                t0 = time.monotonic()
                done = threading.Event()
                while not done.wait(0.2):  # the whole tour, once
                    if time.monotonic() - t0 > tour_s:
                        done.set()
        finally:
            inbox.close()
    states = {m.seq: m for m in inbox.got["state"]}
    beliefs: list[RoomBelief] = inbox.got["belief"]
    scored = [(b, states[b.scan_seq]) for b in beliefs if b.scan_seq in states]
    scored = [(b, st) for b, st in scored if st.room in SIMILAR_ROOMS]
    at_place = [
        (b, st)
        for b, st in scored
        if np.hypot(st.x_m - CAPTURE_XY[st.room][0], st.y_m - CAPTURE_XY[st.room][1])
        <= HALLWAY_REACH_M
    ]
    hit = np.mean([b.best == st.room for b, st in scored])
    hit_at_place = np.mean([b.best == st.room for b, st in at_place])
    print(
        f"tour {tour_s:.0f} s: {len(beliefs)} beliefs of {base.captures} captures; "
        f"right room {hit:.2f} of {len(scored)} scans in a known room, "
        f"{hit_at_place:.2f} of {len(at_place)} within {HALLWAY_REACH_M} m of its capture point"
    )
    assert len(at_place) >= 15
    assert hit_at_place >= 0.8
    assert hit >= 0.65
    for b, _ in scored:
        assert b.rooms == sorted(SIMILAR_ROOMS)
        assert b.belief.sum() == pytest.approx(1.0, abs=1e-5)
        assert b.best == b.rooms[int(np.argmin(b.theta))]
        assert 0.0 <= b.confidence <= 1.0


def test_the_live_localiser_reads_crossmodal_with_the_evidence_rule(
    endpoint: str, tmp_path: Path
) -> None:
    """``LocaliseService`` trains 4 rooms x 3 days (writing the file) and answers captures of a
    test day on the bus: each belief's theta and best room are those of
    ``MultiSDMLocaliser(combine="evidence")`` fitted on the same visits with their days, not
    the vector rule's; the file it wrote loads with the same rule and days."""
    names = SIMILAR_ROOMS[:4]
    sensing = Sensing()
    path = tmp_path / "rooms.tsdm"
    listen = BusConfig(robot=ROBOT, listen=(endpoint,))
    cfg = LocaliseConfig(
        bus=BusConfig(robot=ROBOT, connect=(endpoint,)), localiser=path, rooms=names, train_days=3
    )
    with OfficeWorld(seed=cfg.office_seed) as world:  # the same visits, taken again
        X, y, visits = collect(world, sensing, {n: range(3) for n in names})
        world.set_day(1000)
        caps = [
            capture(world, sensing, world.visit(n, k), np.random.default_rng(k))
            for k in range(2)
            for n in names
        ]
    days = [v.day for v in visits]
    settings = {"vision_weight": cfg.vision_weight, "radius": cfg.radius, "seed": 0}
    blocks = modality_blocks(sensing)
    ref = MultiSDMLocaliser(blocks, combine="evidence", **settings).fit(X, y, days=days)
    vector = MultiSDMLocaliser(blocks, combine="vector", **settings).fit(X, y)
    k, headers = MobileKeys(ROBOT), Headers(ROBOT)
    sent: list[tuple[int, np.ndarray]] = []
    with open_session(listen) as session:
        inbox = Inbox(session, {"belief": k.belief})
        scans, edges = session.declare_publisher(k.scan), session.declare_publisher(k.edges)

        def send(cap) -> int:  # type: ignore[no-untyped-def]
            head = headers.next()
            ranges, counts = cap.ranges.astype(np.float32), cap.slices.astype(np.float32)
            edges.put(encode(EdgeSlices(**head, counts=counts, heading_deg=cap.heading_deg)))
            scans.put(encode(LaserScan(**head, ranges=ranges, heading_deg=cap.heading_deg)))
            sent.append((head["seq"], crossmodal_vector(sensing, ranges, cap.heading_deg, counts)))
            return head["seq"]

        def answered(seq: int):  # type: ignore[no-untyped-def]
            return lambda got: any(b.scan_seq == seq for b in got["belief"])

        try:
            with LocaliseService(cfg) as service:  # trains and writes the file
                assert service.localiser.combine == "evidence"
                while not inbox.wait(answered(send(caps[0])), 0.5):  # until it is subscribed
                    assert len(sent) < 60, "the localiser never answered"
                for cap in caps[1:]:
                    assert inbox.wait(answered(send(cap)), 20.0)
        finally:
            inbox.close()
    by_seq = {b.scan_seq: b for b in inbox.got["belief"]}
    answers = [(by_seq[seq], x) for seq, x in sent if seq in by_seq]
    assert len(answers) >= len(caps)
    for b, x in answers:
        assert b.cue == "crossmodal" and b.rooms == sorted(names)
        assert b.best == ref.predict(x)[0]
        assert np.allclose(b.theta, ref.crossmodal_theta(x)[0], rtol=1e-5)
        assert not np.allclose(b.theta, vector.theta(x)[0], rtol=1e-2)
    right = np.mean([b.best == names[i % len(names)] for i, (b, _) in enumerate(answers[-8:])])
    print(f"evidence rule live: {right:.2f} of the last 8 test captures named the true room")
    loaded = load_localiser(path, sensing)
    assert loaded.combine == "evidence" and loaded.days is not None
    assert sorted(loaded.days.tolist()) == sorted(days)
    again = trained_rooms(cfg, sensing).localiser(sensing)  # the file, loaded
    xs = np.stack([x for _, x in answers])
    assert np.array_equal(again.crossmodal_theta(xs), ref.crossmodal_theta(xs))


def test_the_live_localiser_reads_an_old_file_with_the_vector_rule_and_says_so(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    rng = np.random.default_rng(0)
    X, labels = rng.random((6, 758)), np.arange(6, dtype=np.int32) % 2
    old = tmp_path / "rooms.tsdm"
    meta = {"kind": "telesdm.mobile.room_localiser", "version": 1, "rooms": ["a", "b"]}
    save_archive(
        old, {"X": X, "y": labels}, meta | {"office_seed": 0, "vision_weight": 60.0, "radius": 0.0}
    )
    before = old.read_bytes()
    with caplog.at_level(logging.WARNING):
        service = LocaliseService(LocaliseConfig(localiser=old))  # loads; no bus until start
    assert service.trained.combine == "vector" and service.localiser.combine == "vector"
    said = " ".join(r.getMessage() for r in caplog.records)
    assert "version-1" in said and "vector rule" in said and "not --combine evidence" in said
    vector = MultiSDMLocaliser(modality_blocks(Sensing()), vision_weight=60.0, radius=0.0)
    vector.fit(X, np.array(["a", "b"])[labels])
    assert np.array_equal(service.localiser.theta(X[:2]), vector.theta(X[:2]))
    assert old.read_bytes() == before  # read, not rewritten


@pytest.mark.parametrize("damage", ["a_bit_of_the_vectors", "the_days_taken_out"])
def test_a_corrupt_localiser_file_is_refused_by_name(tmp_path: Path, damage: str) -> None:
    bad = tmp_path / "rooms.tsdm"
    rng = np.random.default_rng(0)
    days = np.array([0, 0, 1, 1])
    save_localiser(bad, TrainedRooms(rng.random((4, 758)), np.array(["a", "b"] * 2), 0, days=days))
    if damage == "a_bit_of_the_vectors":
        raw = bytearray(bad.read_bytes())
        raw[-100 - 8 * len(days)] ^= 0x01  # one bit of the vectors (the days come after them)
        bad.write_bytes(bytes(raw))
        problem = "checksum mismatch"
    else:  # a whole, checksummed file of the evidence rule without its days
        arrays, meta = load_archive(bad)
        save_archive(bad, {k: v for k, v in arrays.items() if k != "days"}, meta)
        problem = "days: missing"
    before = bad.read_bytes()
    out = subprocess.run(
        [sys.executable, "-m", "telesdm.cli", "localise", "--localiser", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1
    assert f"{bad}: {problem}" in out.stderr, out.stderr[-2000:]
    assert bad.read_bytes() == before  # refused, not replaced by a retrained one


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["server", "--scene", "office", "--office-rooms", "Nowhere"], "office.rooms='Nowhere'"),
        (["server", "--scene", "office", "--office-rate-hz", "0"], "office.rate_hz=0.0"),
        (["localise", "--rooms", "Lab 1", "Lab 1"], "a room is named twice"),
        (["localise", "--train-only"], "--train-only needs a file"),
    ],
)
def test_the_mobile_flags_are_checked_when_parsed(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        parse(argv)
    assert message in capsys.readouterr().err
