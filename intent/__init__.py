"""telesdm.intent: which task is the operator performing, while the motion is under way (Ch. 7).

One SDM per task (:class:`MultiSDMClassifier`, scikit-learn conventions), followed live by an
:class:`IntentTracker`; the arm's feature layout (:mod:`~telesdm.intent.arm`), the memory file
(:class:`MemoryStore`), the offer/accept state machine (:mod:`~telesdm.intent.live`), the
completion of an accepted task (:mod:`~telesdm.intent.assist`) and the Zenoh service around
them (:mod:`~telesdm.intent.service`). See ``docs/intention.md``. The names below are loaded on
first use, so ``telesdm.intent.config`` (the CLI's ``--help``) does not load the SDM kernels.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from telesdm.intent.arm import ARM_BLOCKS
    from telesdm.intent.classifier import MultiSDMClassifier
    from telesdm.intent.store import MemoryStore, load_classifier, save_classifier
    from telesdm.intent.tracker import Estimate, IntentTracker

_HOMES = {
    "ARM_BLOCKS": "telesdm.intent.arm",
    "Estimate": "telesdm.intent.tracker",
    "IntentTracker": "telesdm.intent.tracker",
    "MemoryStore": "telesdm.intent.store",
    "MultiSDMClassifier": "telesdm.intent.classifier",
    "load_classifier": "telesdm.intent.store",
    "save_classifier": "telesdm.intent.store",
}

__all__ = [
    "ARM_BLOCKS",
    "Estimate",
    "IntentTracker",
    "MemoryStore",
    "MultiSDMClassifier",
    "load_classifier",
    "save_classifier",
]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'telesdm.intent' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value
