"""The live base's parts without a bus: places, the scripted tour, the localiser file."""

from __future__ import annotations

import doctest
import importlib
import itertools
from pathlib import Path

import numpy as np
import pytest

from telesdm.memory.errors import CorruptMemoryFile
from telesdm.memory.persistence import save_archive
from telesdm.mobile.layout import ROOMS, SIMILAR_ROOMS, place_of
from telesdm.mobile.localiser_file import TrainedRooms, load_localiser, save_localiser
from telesdm.mobile.tour import Tour
from telesdm.mobile.visits import Sensing

N_FEATURES = 722 + 36


@pytest.mark.parametrize(
    "name", ["telesdm.protocol.mobile", "telesdm.mobile.layout", "telesdm.mobile.tour"]
)
def test_docstring_examples_run(name: str) -> None:
    failures, tests = doctest.testmod(importlib.import_module(name))
    assert tests > 0 and failures == 0


def test_every_capture_point_is_its_own_place_and_the_corridor_between_them_is_none() -> None:
    for room in ROOMS:
        assert place_of(*room.capture_xy_m) == room.name
    assert place_of(6.5, 0.0) == ""  # between Hallway 1 (2.2) and Hallway 2 (11.0)
    assert place_of(2.0, 6.5) == ""  # behind Office 1's back wall


def test_the_tour_turns_at_every_capture_point_in_order_and_keeps_its_speed() -> None:
    rooms = [r for r in ROOMS if r.name in SIMILAR_ROOMS]
    tour = Tour(rooms, speed_m_s=0.8, turn_deg_s=60.0)
    spins = [leg for leg in tour.legs if leg.spin_at]
    assert [leg.spin_at for leg in spins] == [r.name for r in rooms]
    for leg, room in zip(spins, rooms, strict=True):
        x, y = room.capture_xy_m
        mid = leg.pose(leg.t0_s + leg.duration_s / 2)
        assert (mid.x_m, mid.y_m) == pytest.approx((x, y))
        assert leg.duration_s == pytest.approx(360.0 / 60.0)
    dt = 0.05
    poses = [tour.pose_at(t) for t in np.arange(0.0, tour.duration_s, dt)]
    steps = [np.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(poses)]
    assert max(steps) <= 0.8 * dt + 1e-9
    assert tour.pose_at(0.0) == tour.pose_at(tour.duration_s)  # it repeats


def _trained(seed: int = 0) -> TrainedRooms:
    rng = np.random.default_rng(seed)
    rooms = np.array(["Lab 1", "Office 1", "Office 3"])
    X = np.abs(rng.normal(3.0, 1.0, (9, N_FEATURES)))
    X[:, 722:] *= 40.0  # edge counts
    return TrainedRooms(X, rooms[np.arange(9) % 3], office_seed=seed, vision_weight=20.0)


def test_a_saved_localiser_loads_with_the_same_beliefs(tmp_path: Path) -> None:
    trained = _trained()
    path = tmp_path / "rooms.tsdm"
    save_localiser(path, trained)
    loaded = load_localiser(path)
    assert loaded.rooms == trained.rooms == ["Lab 1", "Office 1", "Office 3"]
    assert (loaded.office_seed, loaded.vision_weight, loaded.radius) == (0, 20.0, 0.0)
    queries = _trained(seed=1).X
    a = trained.localiser().predict_proba(queries)
    b = loaded.localiser().predict_proba(queries)
    assert np.array_equal(a, b)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rooms.tsdm"]  # no temporary left


def test_a_corrupt_or_foreign_localiser_file_is_refused_by_name(tmp_path: Path) -> None:
    good = tmp_path / "rooms.tsdm"
    save_localiser(good, _trained())
    flipped = tmp_path / "flipped.tsdm"
    raw = bytearray(good.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    flipped.write_bytes(bytes(raw))
    truncated = tmp_path / "truncated.tsdm"
    truncated.write_bytes(good.read_bytes()[:100])
    foreign = tmp_path / "memory.tsdm"
    save_archive(foreign, {"X": np.zeros((2, N_FEATURES))}, {"kind": "intent"})
    narrow = tmp_path / "narrow.tsdm"
    short = TrainedRooms(np.ones((3, 10)), np.array(["a", "b", "c"]), office_seed=0)
    save_localiser(narrow, short)
    for path, problem in [
        (flipped, "checksum"),
        (truncated, "truncated"),
        (foreign, "not a room localiser"),
        (narrow, r"expected \(n, 758\)"),
    ]:
        with pytest.raises(CorruptMemoryFile, match=problem) as info:
            load_localiser(path, Sensing())
        assert info.value.path == str(path)
        assert str(path) in str(info.value)
