"""telesdm.memory: sparse distributed memories (thesis Ch. 3, 5) and the intention service.

The SDM library (no zenoh, no msgpack)::

    from telesdm.memory import SDM, SequenceMemory, save_archive, load_archive
"""

from telesdm.memory.allocation import DynamicAllocation
from telesdm.memory.classifier import MultiSDMClassifier
from telesdm.memory.encoders import Encoder, Field, RealEncoder
from telesdm.memory.errors import CorruptMemoryFile, FieldRangeError, MemoryInputError
from telesdm.memory.intent_features import ARM_BLOCKS
from telesdm.memory.intent_store import MemoryStore, load_classifier, save_classifier
from telesdm.memory.persistence import load_archive, save_archive
from telesdm.memory.sdm import SDM, IterativeRead
from telesdm.memory.sequence import Completion, SequenceMemory
from telesdm.memory.spaces import BinarySpace, RealSpace
from telesdm.memory.tracker import Estimate, IntentTracker

__all__ = [
    "ARM_BLOCKS",
    "SDM",
    "BinarySpace",
    "Completion",
    "CorruptMemoryFile",
    "DynamicAllocation",
    "Encoder",
    "Estimate",
    "Field",
    "FieldRangeError",
    "IntentTracker",
    "IterativeRead",
    "MemoryInputError",
    "MemoryStore",
    "MultiSDMClassifier",
    "RealEncoder",
    "RealSpace",
    "SequenceMemory",
    "load_archive",
    "load_classifier",
    "save_archive",
    "save_classifier",
]
