"""The multi-SDM localiser (Sect. 8.2): Eq. 8.5, partial cues, and rooms told apart."""

from __future__ import annotations

import numpy as np
import pytest

from telesdm.errors import ConfigError, NotFittedError
from telesdm.mobile.cues import (
    balanced_vision_weight,
    belief,
    cue_weights,
    evidence_weights,
    margins,
)
from telesdm.mobile.layout import SIMILAR_ROOMS
from telesdm.mobile.localisation import MultiSDMLocaliser, NearestNeighbourRooms
from telesdm.mobile.visits import Sensing, collect, modality_blocks
from telesdm.mobile.world import OfficeWorld

ROOMS = list(SIMILAR_ROOMS)
BLOCKS = {"laser": slice(0, 4), "vision": slice(4, 6)}


def test_belief_is_eq_8_5_and_sums_to_one() -> None:
    theta = np.array([[2.0, 1.0, 3.0], [0.0, 0.0, 0.0]])
    psi = belief(theta)
    np.testing.assert_allclose(psi.sum(axis=1), 1.0)
    np.testing.assert_allclose(psi[0], [(6 - 2) / 12, (6 - 1) / 12, (6 - 3) / 12])
    np.testing.assert_allclose(psi[1], 1 / 3)  # no evidence: uniform


def test_partial_cues_mask_the_other_modality_and_keep_the_radius_meaning() -> None:
    spread = np.array([1.0, 1.0, 1.0, 1.0, 2.0, 2.0])
    laser = cue_weights(BLOCKS, 6, "laser", 20.0, spread=spread)
    vision = cue_weights(BLOCKS, 6, "vision", 20.0, spread=spread)
    full = cue_weights(BLOCKS, 6, "crossmodal", 20.0, spread=spread)
    assert np.all(laser[4:] == 0) and np.all(vision[:4] == 0)
    assert full.tolist() == [1, 1, 1, 1, 20, 20]
    for w in (laser, vision):  # same expected squared distance as the full cue
        assert np.dot(w, spread) == pytest.approx(np.dot(full, spread))


def _toy(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two rooms told apart by the vision portion only (the laser portion is noise)."""
    rng = np.random.default_rng(seed)
    y = np.repeat(["a", "b"], 8)
    X = rng.normal(5.0, 1.0, (16, 6))
    X[y == "b", 4:] += 5.0
    return np.abs(X), y


@pytest.mark.parametrize("mode", ["sum", "arithmetic"])
def test_classes_and_probabilities_follow_scikit_learn(mode: str) -> None:
    X, y = _toy(0)
    clf = MultiSDMLocaliser(BLOCKS, vision_weight=5.0, mode=mode, seed=0)
    with pytest.raises(NotFittedError):
        clf.predict(X)
    clf.fit(X, y)
    proba = clf.predict_proba(X)
    assert list(clf.classes_) == ["a", "b"] and clf.n_features_in_ == 6
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    assert (clf.predict(X) == clf.classes_[proba.argmax(axis=1)]).all()
    Xt, yt = _toy(1)
    assert clf.score(Xt, yt, "vision") >= 0.9
    assert clf.score(Xt, yt, "laser") <= 0.8  # noise alone cannot tell them apart


def test_the_beliefs_rule_is_the_mean_of_the_unimodal_beliefs_and_ignores_the_weight() -> None:
    X, y = _toy(0)
    Xt, _ = _toy(1)
    vec = NearestNeighbourRooms(BLOCKS, vision_weight=5.0, metric="manhattan").fit(X, y)
    expected = (belief(vec.theta(Xt, "laser")) + belief(vec.theta(Xt, "vision"))) / 2
    assert not np.allclose(vec.predict_proba(Xt), expected)  # the vector rule differs
    for weight in (5.0, 500.0):  # Eq. 8.5 normalises each modality by its own errors
        bel = NearestNeighbourRooms(
            BLOCKS, vision_weight=weight, combine="beliefs", metric="manhattan"
        ).fit(X, y)
        np.testing.assert_allclose(bel.predict_proba(Xt), expected)
    assert balanced_vision_weight(BLOCKS) == 2.0


def test_evidence_weights_are_mean_over_variance_of_the_margins_and_unit_free() -> None:
    rng = np.random.default_rng(3)
    laser, vision = rng.normal(2.0, 4.0, 200), rng.normal(1.0, 0.5, 200)
    w = evidence_weights({"laser": laser, "vision": vision})
    assert w["laser"] == pytest.approx(laser.mean() / laser.var())
    assert w["vision"] > 10 * w["laser"]  # the steadier margin counts more
    scaled = evidence_weights({"laser": 1000.0 * laser, "vision": vision})
    assert scaled["laser"] == pytest.approx(w["laser"] / 1000.0)  # metres or millimetres
    assert evidence_weights({"laser": -np.abs(laser), "vision": vision})["laser"] == 0.0
    assert evidence_weights({"laser": [-1.0, -2.0], "vision": [0.0, -1.0]}) == {
        "laser": 1.0,
        "vision": 1.0,
    }
    theta = np.array([[3.0, 1.0, 2.0], [1.0, 5.0, 4.0]])
    np.testing.assert_allclose(margins(theta, np.array([1, 1])), [1.0, -4.0])


def _toy_days(seed: int, informative: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Three rooms on eight days; one modality tells them apart, the other barely does."""
    rng = np.random.default_rng(seed)
    y = np.tile(["a", "b", "c"], 8)
    days = np.repeat(np.arange(8), 3)
    X = rng.normal(5.0, 1.0, (24, 6))
    good, bad = (
        (slice(4, 6), slice(0, 4)) if informative == "vision" else (slice(0, 4), slice(4, 6))
    )
    for k, room in enumerate("abc"):
        X[y == room, good] += 2.5 * k
        X[y == room, bad] += 0.3 * k
    return np.abs(X), y, days


@pytest.mark.parametrize("informative", ["vision", "laser"])
def test_the_evidence_rule_weights_each_cue_by_its_leave_one_day_out_margins(
    informative: str,
) -> None:
    X, y, days = _toy_days(0, informative)
    Xt, yt, _ = _toy_days(1, informative)
    clf = MultiSDMLocaliser(BLOCKS, combine="evidence", radius=0.0).fit(X, y, days=days)
    other = "laser" if informative == "vision" else "vision"
    assert clf.evidence_[informative] > clf.evidence_[other]
    assert len(clf.validation_margins_["laser"]) == len(y)  # every day held out once
    expected = sum(clf.evidence_[k] * clf.theta(Xt, k) for k in ("laser", "vision"))
    np.testing.assert_allclose(clf.crossmodal_theta(Xt), expected)
    np.testing.assert_allclose(clf.predict_proba(Xt), belief(expected))
    assert clf.score(Xt, yt) >= clf.score(Xt, yt, informative) >= 0.9
    assert clf.score(Xt, yt) > clf.score(Xt, yt, other)
    fixed = MultiSDMLocaliser(
        BLOCKS, combine="evidence", radius=0.0, evidence={"laser": 1.0, "vision": 0.0}
    ).fit(X, y)
    np.testing.assert_array_equal(fixed.predict(Xt), fixed.predict(Xt, "laser"))


def test_the_evidence_rule_does_not_depend_on_the_vision_weight() -> None:
    """The partial cues' errors are rescaled with the weight; the margins' weights undo it."""
    X, y, days = _toy_days(2, "vision")
    Xt, _, _ = _toy_days(3, "vision")
    probas = [
        NearestNeighbourRooms(BLOCKS, vision_weight=w, combine="evidence", metric="manhattan")
        .fit(X, y, days=days)
        .predict_proba(Xt)
        for w in (1.0, 60.0)
    ]
    np.testing.assert_allclose(probas[0], probas[1])


def test_the_evidence_rule_needs_days_or_weights() -> None:
    X, y, _ = _toy_days(0, "vision")
    with pytest.raises(ConfigError, match="days"):
        MultiSDMLocaliser(BLOCKS, combine="evidence").fit(X, y)
    with pytest.raises(ConfigError, match="evidence"):
        NearestNeighbourRooms(BLOCKS, combine="evidence", evidence={"laser": 1.0})
    with pytest.raises(ConfigError, match="combine"):
        NearestNeighbourRooms(BLOCKS, combine="product")  # type: ignore[arg-type]
    clf = NearestNeighbourRooms(BLOCKS, combine="evidence", evidence={"laser": 1, "vision": 1})
    with pytest.raises(NotFittedError):
        clf.predict(X)


def test_the_radius_is_set_from_the_noise_of_one_place() -> None:
    """Radius 0 keeps every visit (an L1 nearest neighbour); 1.2 x the mean distance between
    two visits of one room merges them into fewer prototypes (Sect. 6.2)."""
    X, y = _toy(0)
    ram = MultiSDMLocaliser(BLOCKS, radius=0.0).fit(X, y)
    sdm = MultiSDMLocaliser(BLOCKS, radius=1.2).fit(X, y)
    assert sdm.noise_ == pytest.approx(ram.noise_) and sdm.noise_ > 0
    assert sdm.radius_ == pytest.approx(1.2 * sdm.noise_)
    assert [len(m.rows) for m in ram.memories_] == [8, 8]
    assert max(len(m.rows) for m in sdm.memories_) < 8
    nn = NearestNeighbourRooms(BLOCKS, vision_weight=20.0, metric="manhattan").fit(X, y)
    np.testing.assert_array_equal(ram.predict(X), nn.predict(X))  # radius 0 is the L1 NN


def test_the_sdm_localiser_beats_chance_and_nearest_neighbour_on_a_small_office() -> None:
    """Eight rooms (similar offices, archives, hallways), four training days each, three
    test days of each room across two seeds of the world; the evidence rule's crossmodal
    reading is at least as right as either partial cue of the same memory."""
    sensing = Sensing()
    sdm_right = nn_right = total = 0
    right = dict.fromkeys(("laser", "vision", "crossmodal"), 0)
    for seed in (0, 1):
        with OfficeWorld(seed=seed) as world:
            X, y, train = collect(world, sensing, {r: range(4) for r in ROOMS})
            Xt, yt, _ = collect(world, sensing, {r: range(50, 53) for r in ROOMS})
        blocks = modality_blocks(sensing)
        sdm = MultiSDMLocaliser(blocks, seed=seed).fit(X, y)
        nn = NearestNeighbourRooms(blocks).fit(X, y)
        sdm_right += int((sdm.predict(Xt) == yt).sum())
        nn_right += int((nn.predict(Xt) == yt).sum())
        total += len(yt)
        days = np.array([v.day for v in train])
        ev = MultiSDMLocaliser(blocks, seed=seed, combine="evidence").fit(X, y, days=days)
        for cue in right:
            right[cue] += int((ev.predict(Xt, cue) == yt).sum())  # type: ignore[arg-type]
    assert sdm_right >= 0.8 * total > 6 * total / len(ROOMS)  # chance is 1 in 8
    assert sdm_right >= nn_right
    assert right["crossmodal"] >= max(right["laser"], right["vision"])


@pytest.mark.parametrize(
    "model",
    [
        MultiSDMLocaliser(BLOCKS, radius=1.2),
        MultiSDMLocaliser(BLOCKS, radius=0.0, theta="location"),
        MultiSDMLocaliser(BLOCKS, mode="arithmetic", radius=1.2),
        NearestNeighbourRooms(BLOCKS, metric="euclidean"),
        NearestNeighbourRooms(BLOCKS, metric="manhattan"),
    ],
    ids=["sum", "location", "arithmetic", "nn_euclidean", "nn_manhattan"],
)
def test_the_cues_read_in_one_pass_give_each_cue_its_own_errors(model) -> None:  # type: ignore[no-untyped-def]
    """``thetas`` shares the triggers' preparation, never a cue's weights: every cue's errors
    are those it has read alone, and they differ from cue to cue."""
    X, y, days = _toy_days(4, "vision")
    Xt, _, _ = _toy_days(5, "vision")
    model.fit(X, y)
    cues = ("laser", "vision", "crossmodal")
    together = model.thetas(Xt, cues)
    assert list(together) == list(cues)
    for cue in cues:
        np.testing.assert_array_equal(together[cue], model.theta(Xt, cue))
    assert not np.allclose(together["laser"], together["vision"])
    if isinstance(model, NearestNeighbourRooms):  # against the distances written out
        w = model.weights("vision")
        Z, Zt = X / model.scale_, Xt / model.scale_
        diff = np.abs(Zt[:, None, :] - Z[None, :, :])
        d = diff @ w if model.metric == "manhattan" else np.sqrt(diff**2 @ w)
        want = np.stack([d[:, y == c].min(axis=1) for c in model.classes_], axis=1)
        np.testing.assert_allclose(together["vision"], want)
    evidence = type(model)(BLOCKS, combine="evidence").fit(X, y, days=days)
    alone = sum(evidence.evidence_[k] * evidence.theta(Xt, k) for k in ("laser", "vision"))
    np.testing.assert_array_equal(evidence.crossmodal_theta(Xt), alone)
