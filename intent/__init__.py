"""telesdm.intent: which task is the operator performing, while the motion is under way (Ch. 7).

One SDM per task (:class:`MultiSDMClassifier`, scikit-learn conventions), followed live by an
:class:`IntentTracker`; the arm's feature layout (:mod:`~telesdm.intent.arm`), the memory file
(:class:`MemoryStore`), the offer/accept state machine (:mod:`~telesdm.intent.live`), the
completion of an accepted task (:mod:`~telesdm.intent.assist`) and the Zenoh service around
them (:mod:`~telesdm.intent.service`). See ``docs/intention.md``.
"""

from telesdm.intent.arm import ARM_BLOCKS
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.store import MemoryStore, load_classifier, save_classifier
from telesdm.intent.tracker import Estimate, IntentTracker

__all__ = [
    "ARM_BLOCKS",
    "Estimate",
    "IntentTracker",
    "MemoryStore",
    "MultiSDMClassifier",
    "load_classifier",
    "save_classifier",
]
