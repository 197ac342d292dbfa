"""``telesdm intent``: the live intention service (thesis Sect. 7.4.4, Algorithm 3, Fig. 7.6).

Usage::

    telesdm intent --connect tcp/127.0.0.1:7447 --publish-hz 20
    telesdm intent --train-only --data data/rec data/pop --memory intent/data/memory.tsdm

It follows the robot's state, publishes the estimate on telesdm/<robot>/intent, offers to
complete a recognised task and completes it when accepted (docs/intention.md). Without a memory
it starts from the one shipped for the default scene; --train-only builds a memory and exits.
"""

from __future__ import annotations

import logging
from pathlib import Path

from telesdm.intent.config import IntentConfig
from telesdm.intent.learning import load_data_sets, train
from telesdm.intent.service import IntentService
from telesdm.intent.store import save_classifier
from telesdm.recording import record_dataset

__all__ = ["IntentConfig", "main"]

log = logging.getLogger(__name__)


def main(cfg: IntentConfig) -> int:
    """Run the intention service until interrupted, or (``--train-only``) build a memory."""
    if cfg.train_only:
        return _train_only(cfg)
    with IntentService(cfg, record=record_dataset) as svc:
        svc.serve_forever()
    return 0


def _train_only(cfg: IntentConfig) -> int:
    """Train on the data sets ``cfg.data`` together and write the memory to ``cfg.memory``
    (nothing else is written: no last-good copy beside it)."""
    assert cfg.data and cfg.memory is not None  # IntentConfig checks it
    demos = load_data_sets(cfg.data, cfg.modalities)
    clf = train(demos, cfg.modalities, cfg.reading(), cfg.keyframes)
    out = Path(cfg.memory).expanduser()
    out.parent.mkdir(parents=True, exist_ok=True)
    save_classifier(clf, out)
    log.info("memory of %s trained on %d demonstrations: %s", list(clf.classes_), len(demos), out)
    return 0
