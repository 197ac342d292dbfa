"""The localise service and its file: it writes the evidence rule's weights and loads them."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from telesdm.memory.persistence import load_archive, save_archive
from telesdm.mobile.layout import SIMILAR_ROOMS
from telesdm.mobile.localisation import MultiSDMLocaliser
from telesdm.mobile.visits import Sensing, modality_blocks
from telesdm.server.localise_service import LocaliseService, trained_rooms
from telesdm.server.mobile_config import LocaliseConfig


def test_the_service_writes_the_evidence_weights_and_loads_them_without_refitting(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Trained in the office (3 rooms x 2 days), written; loaded by the service (no bus until
    start): the stored weights are leave-one-day-out's on the same visits, the loaded
    localiser reads with them (no days-out fits) and gives the same crossmodal errors. A
    version-2 file of the same visits (no weights) loads too and refits them."""
    path = tmp_path / "rooms.tsdm"
    cfg = LocaliseConfig(localiser=path, rooms=SIMILAR_ROOMS[:3], train_days=2)
    sensing = Sensing()
    trained = trained_rooms(cfg, sensing)  # trains and writes
    arrays, meta = load_archive(path)
    assert meta["version"] == 3 and meta["evidence"] == trained.evidence
    assert trained.days is not None
    ref = MultiSDMLocaliser(
        modality_blocks(sensing),
        vision_weight=cfg.vision_weight,
        radius=cfg.radius,
        seed=cfg.office_seed,
        combine="evidence",
    ).fit(trained.X, trained.y, days=trained.days)
    assert trained.evidence == ref.evidence_
    queries = trained.X[::2] * 1.03  # not the training vectors themselves

    service = LocaliseService(cfg)  # the file exists: loaded
    assert service.trained.evidence == ref.evidence_
    assert not hasattr(service.localiser, "validation_margins_")  # weights read, not refitted
    got = service.localiser.crossmodal_theta(queries)
    assert np.array_equal(got, ref.crossmodal_theta(queries))

    v2 = tmp_path / "v2.tsdm"
    save_archive(
        v2,
        {k: np.array(v) for k, v in arrays.items()},
        {k: v for k, v in meta.items() if k != "evidence"} | {"version": 2},
    )
    before = v2.read_bytes()
    with caplog.at_level(logging.INFO, logger="telesdm.mobile.localiser_file"):
        old = LocaliseService(LocaliseConfig(localiser=v2))
    assert old.trained.evidence is None and old.localiser.evidence_ == ref.evidence_
    assert hasattr(old.localiser, "validation_margins_")  # refitted on load
    assert np.array_equal(old.localiser.crossmodal_theta(queries), got)
    assert any("version-2" in r.getMessage() for r in caplog.records)
    assert v2.read_bytes() == before  # read, not rewritten
