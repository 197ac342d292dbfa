"""The live base's parts without a bus: places, the scripted tour, the localiser file."""

from __future__ import annotations

import doctest
import importlib
import itertools
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from telesdm.errors import ConfigError
from telesdm.memory.errors import CorruptMemoryFile
from telesdm.memory.persistence import load_archive, save_archive
from telesdm.mobile.layout import ROOMS, SIMILAR_ROOMS, place_of
from telesdm.mobile.localisation import MultiSDMLocaliser
from telesdm.mobile.localiser_file import KIND, TrainedRooms, load_localiser, save_localiser
from telesdm.mobile.tour import Tour
from telesdm.mobile.visits import Sensing, modality_blocks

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


def _good_archive(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray], dict[str, Any]]:
    """A localiser file of visits with days, and its arrays (writable copies) and metadata."""
    good = tmp_path / "rooms.tsdm"
    save_localiser(good, _trained(days=True))
    arrays, meta = load_archive(good)
    return good, {k: np.array(v) for k, v in arrays.items()}, meta


def _trained(seed: int = 0, *, days: bool = False) -> TrainedRooms:
    """Nine visits of three rooms (three days of each room with ``days``)."""
    rng = np.random.default_rng(seed)
    rooms = np.array(["Lab 1", "Office 1", "Office 3"])
    X = np.abs(rng.normal(3.0, 1.0, (9, N_FEATURES)))
    X[:, 722:] *= 40.0  # edge counts
    X[:, :722] += np.arange(9)[:, None] % 3  # each room its own offsets: both modalities tell
    X[:, 722:] += 40.0 * (np.arange(9)[:, None] % 3)
    day = 10 + np.arange(9) // 3 if days else None
    return TrainedRooms(X, rooms[np.arange(9) % 3], office_seed=seed, vision_weight=20.0, days=day)


def _old_file(path: Path, trained: TrainedRooms) -> None:
    """What a version-1 ``save_localiser`` wrote: no days, no rule."""
    labels = np.array([trained.rooms.index(r) for r in trained.y.tolist()], dtype=np.int32)
    meta = {
        "kind": KIND,
        "version": 1,
        "rooms": trained.rooms,
        "office_seed": trained.office_seed,
        "vision_weight": trained.vision_weight,
        "radius": trained.radius,
    }
    save_archive(path, {"X": trained.X, "y": labels}, meta)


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


def test_a_localiser_file_keeps_the_days_and_reads_crossmodal_with_the_evidence_rule(
    tmp_path: Path,
) -> None:
    trained = _trained(days=True)
    assert trained.combine == "evidence"  # the default with days
    path = tmp_path / "rooms.tsdm"
    save_localiser(path, trained)
    arrays, meta = load_archive(path)
    assert meta["version"] == 3 and meta["combine"] == "evidence"
    assert arrays["days"].tolist() == [10, 10, 10, 11, 11, 11, 12, 12, 12]
    loaded = load_localiser(path)
    assert loaded.combine == "evidence" and loaded.days is not None
    assert np.array_equal(loaded.days, trained.days) and loaded.days.dtype == np.int64
    assert np.array_equal(loaded.X, trained.X) and np.array_equal(loaded.y, trained.y)
    save_localiser(tmp_path / "again.tsdm", loaded)  # a second round trip changes nothing
    assert (tmp_path / "again.tsdm").read_bytes() == path.read_bytes()

    # the loaded localiser is the evidence rule fitted on the days, as eval localisation reads
    live = loaded.localiser()
    ref = MultiSDMLocaliser(
        modality_blocks(Sensing()), vision_weight=20.0, radius=0.0, seed=0, combine="evidence"
    ).fit(trained.X, trained.y, days=trained.days)
    queries = _trained(seed=1).X
    assert live.combine == "evidence" and live.evidence_ == ref.evidence_
    assert min(live.evidence_.values()) > 0  # both cues weigh in
    assert np.array_equal(live.predict_proba(queries), ref.predict_proba(queries))
    assert np.array_equal(live.predict_proba(queries), trained.localiser().predict_proba(queries))
    vector = MultiSDMLocaliser(
        modality_blocks(Sensing()), vision_weight=20.0, radius=0.0, seed=0
    ).fit(trained.X, trained.y)
    assert not np.allclose(live.predict_proba(queries), vector.predict_proba(queries))


def test_an_old_localiser_file_loads_with_the_vector_rule_and_says_so(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    trained = _trained()
    old = tmp_path / "old.tsdm"
    _old_file(old, trained)
    with caplog.at_level(logging.WARNING, logger="telesdm.mobile.localiser_file"):
        loaded = load_localiser(old)
    assert loaded.combine == "vector" and loaded.days is None
    assert (loaded.office_seed, loaded.vision_weight, loaded.radius) == (0, 20.0, 0.0)
    said = [r.getMessage() for r in caplog.records]
    assert any(str(old) in m and "version-1" in m and "vector rule" in m for m in said), said
    queries = _trained(seed=1).X
    vector = MultiSDMLocaliser(
        modality_blocks(Sensing()), vision_weight=20.0, radius=0.0, seed=0, combine="vector"
    ).fit(trained.X, trained.y)
    assert np.array_equal(loaded.localiser().predict_proba(queries), vector.predict_proba(queries))
    save_localiser(tmp_path / "new.tsdm", loaded)  # rewritten: version 2, still the vector rule
    again = load_localiser(tmp_path / "new.tsdm")
    assert again.combine == "vector" and again.days is None


def test_a_localiser_file_of_the_vector_rule_keeps_its_days_and_its_rule(tmp_path: Path) -> None:
    t = _trained(days=True)
    vector = TrainedRooms(t.X, t.y, 0, vision_weight=20.0, days=t.days, combine="vector")
    save_localiser(tmp_path / "vector.tsdm", vector)
    loaded = load_localiser(tmp_path / "vector.tsdm")
    assert loaded.combine == "vector" and np.array_equal(loaded.days, t.days)
    queries = _trained(seed=1).X
    read = loaded.localiser()
    assert read.combine == "vector" and not hasattr(read, "evidence_")  # no days-out fits
    old = TrainedRooms(t.X, t.y, 0, vision_weight=20.0).localiser()
    assert np.array_equal(read.predict_proba(queries), old.predict_proba(queries))


def test_two_training_days_are_enough_for_the_evidence_rule() -> None:
    t = _trained(days=True)
    assert t.days is not None
    two = t.days < 12  # days 10 and 11: six visits, each room twice
    few = TrainedRooms(t.X[two], t.y[two], 0, vision_weight=20.0, days=t.days[two])
    model = few.localiser()
    assert len(model.validation_margins_["laser"]) == 6  # every visit read once, held out
    assert (model.predict(t.X[~two]) == t.y[~two]).all()  # day 12, never learnt


def test_a_localiser_without_days_cannot_take_the_evidence_rule() -> None:
    t = _trained()
    with pytest.raises(ConfigError, match=r"days.*evidence rule needs"):
        TrainedRooms(t.X, t.y, 0, combine="evidence")
    with pytest.raises(ConfigError, match="one training day"):
        TrainedRooms(t.X, t.y, 0, days=np.zeros(9, np.int64))
    with pytest.raises(ConfigError, match=r"days=\(8,\).*one day per visit"):
        TrainedRooms(t.X, t.y, 0, days=np.arange(8))
    with pytest.raises(ConfigError, match="combine='beliefs'"):
        TrainedRooms(t.X, t.y, 0, days=np.arange(9), combine="beliefs")  # type: ignore[arg-type]


def test_a_localiser_file_with_a_bad_rule_or_bad_days_is_refused_naming_the_field(
    tmp_path: Path,
) -> None:
    good, arrays, meta = _good_archive(tmp_path)
    cases = {
        "no_days": ({k: v for k, v in arrays.items() if k != "days"}, meta, "days: missing"),
        "short_days": (arrays | {"days": arrays["days"][:5]}, meta, r"days: shape \(5,\)"),
        "float_days": (arrays | {"days": arrays["days"] + 0.5}, meta, "days: dtype float64"),
        "one_day": (arrays | {"days": np.zeros(9, np.int64)}, meta, "days: one training day"),
        "no_rule": (arrays, {k: v for k, v in meta.items() if k != "combine"}, "combine: None"),
        "bad_rule": (arrays, meta | {"combine": "beliefs"}, "combine: 'beliefs'"),
        "future": (arrays, meta | {"version": 4}, r"version 4, this telesdm reads \[1, 2, 3\]"),
    }
    for label, (a, m, problem) in cases.items():
        path = tmp_path / f"{label}.tsdm"
        save_archive(path, a, m)
        with pytest.raises(CorruptMemoryFile, match=problem) as info:
            load_localiser(path)
        assert info.value.path == str(path)
    # the checksum covers the days: flip a bit of the last day (the last array, before the
    # 32-byte digest)
    raw = bytearray(good.read_bytes())
    raw[-32 - 8] ^= 0x01
    flipped = tmp_path / "flipped_day.tsdm"
    flipped.write_bytes(bytes(raw))
    with pytest.raises(CorruptMemoryFile, match="checksum"):
        load_localiser(flipped)
    assert np.array_equal(load_localiser(good).days, arrays["days"])  # the good one is unharmed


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


def _v2_file(path: Path, v3: Path) -> None:
    """What a version-2 ``save_localiser`` wrote: days and rule, no evidence weights."""
    arrays, meta = load_archive(v3)
    old = {k: v for k, v in meta.items() if k != "evidence"} | {"version": 2}
    save_archive(path, {k: np.array(v) for k, v in arrays.items()}, old)


def test_a_localiser_file_keeps_the_evidence_weights_and_loads_without_refitting(
    tmp_path: Path,
) -> None:
    trained = _trained(days=True)
    assert trained.evidence is None
    fitted = MultiSDMLocaliser(
        modality_blocks(Sensing()), vision_weight=20.0, radius=0.0, seed=0, combine="evidence"
    ).fit(trained.X, trained.y, days=trained.days)
    path = tmp_path / "rooms.tsdm"
    save_localiser(path, trained)  # fits the weights it writes
    _, meta = load_archive(path)
    assert meta["evidence"] == fitted.evidence_  # exactly: JSON keeps a float's digits
    loaded = load_localiser(path)
    assert loaded.evidence == fitted.evidence_
    live = loaded.localiser()
    assert live.evidence_ == fitted.evidence_
    assert not hasattr(live, "validation_margins_")  # no leave-one-day-out fits on load
    queries = _trained(seed=1).X
    assert np.array_equal(live.predict_proba(queries), fitted.predict_proba(queries))
    assert np.array_equal(
        live.predict_proba(queries, "laser"), fitted.predict_proba(queries, "laser")
    )
    # the weights are what with_evidence fits, and a second round trip keeps them
    assert trained.with_evidence().evidence == fitted.evidence_
    save_localiser(tmp_path / "again.tsdm", loaded)
    assert (tmp_path / "again.tsdm").read_bytes() == path.read_bytes()


def test_a_version_2_localiser_file_still_loads_and_refits_its_weights(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    v3 = tmp_path / "rooms.tsdm"
    save_localiser(v3, _trained(days=True))
    v2 = tmp_path / "v2.tsdm"
    _v2_file(v2, v3)
    with caplog.at_level(logging.INFO, logger="telesdm.mobile.localiser_file"):
        old = load_localiser(v2)
        load_localiser(v3)
    said = [r.getMessage() for r in caplog.records]
    assert [m for m in said if "refitted" in m] == [
        f"{v2}: a version-2 room localiser (no evidence weights): they are refitted by "
        "leave-one-day-out on each load; save it again to keep them"
    ]
    assert old.combine == "evidence" and old.evidence is None and old.days is not None
    refit = old.localiser()
    assert hasattr(refit, "validation_margins_")  # refitted by leave-one-day-out
    new = load_localiser(v3)
    assert refit.evidence_ == new.evidence
    queries = _trained(seed=1).X
    assert np.array_equal(refit.predict_proba(queries), new.localiser().predict_proba(queries))
    # rewritten, it is a version-3 file with the weights
    save_localiser(tmp_path / "rewritten.tsdm", old)
    assert (tmp_path / "rewritten.tsdm").read_bytes() == v3.read_bytes()


def test_a_localiser_file_with_bad_evidence_weights_is_refused_naming_the_field(
    tmp_path: Path,
) -> None:
    good, arrays, meta = _good_archive(tmp_path)
    w = meta["evidence"]
    assert min(w.values()) > 0
    no_weights = {k: v for k, v in meta.items() if k != "evidence"}
    vector = TrainedRooms(_trained().X, _trained().y, 0, vision_weight=20.0)
    assert vector.combine == "vector"
    cases = {
        "missing": (no_weights, "evidence: missing"),
        "a_list": (meta | {"evidence": [1.0, 2.0]}, r"evidence: \[1.0, 2.0\], expected"),
        "one_cue": (meta | {"evidence": {"laser": 1.0}}, r"evidence: \{'laser': 1.0\}, expected"),
        "a_string": (meta | {"evidence": w | {"vision": "0.5"}}, "evidence: vision weight '0.5'"),
        "a_bool": (meta | {"evidence": w | {"laser": True}}, "evidence: laser weight True"),
        "negative": (meta | {"evidence": w | {"laser": -1.0}}, "evidence: laser weight -1.0"),
        "nan": (meta | {"evidence": w | {"vision": float("nan")}}, "evidence: vision weight nan"),
        "vector_rule": (meta | {"combine": "vector"}, "evidence: .* with the vector rule"),
    }
    for label, (m, problem) in cases.items():
        path = tmp_path / f"{label}.tsdm"
        save_archive(path, arrays, m)
        with pytest.raises(CorruptMemoryFile, match=problem) as info:
            load_localiser(path)
        assert info.value.path == str(path)
    # the checksum covers the weights: change one digit of the laser weight in the header
    raw = bytearray(good.read_bytes())
    at = raw.index(repr(w["laser"]).encode()) + len(repr(w["laser"])) - 1
    raw[at] = ord("1") if raw[at] != ord("1") else ord("2")
    changed = tmp_path / "changed_weight.tsdm"
    changed.write_bytes(bytes(raw))
    with pytest.raises(CorruptMemoryFile, match="checksum"):
        load_localiser(changed)
    assert load_localiser(good).evidence == w  # the good one is unharmed
    # nor can one be made: weights only for the evidence rule, two of them, finite and >= 0
    t = _trained(days=True)
    with pytest.raises(ConfigError, match="only the evidence rule"):
        TrainedRooms(t.X, t.y, 0, days=t.days, combine="vector", evidence=w)
    with pytest.raises(ConfigError, match="laser weight -1"):
        TrainedRooms(t.X, t.y, 0, days=t.days, evidence=w | {"laser": -1.0})
    assert vector.with_evidence() is vector  # the vector rule has none to fit
