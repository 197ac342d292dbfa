"""telesdm.memory: Kanerva's sparse distributed memory, as the thesis builds it (Ch. 3, 5).

A plain library (no Zenoh, no msgpack): spaces and their distances, encoders, counter storage,
dynamic allocation, the :class:`SDM` itself, sequences of states (:class:`SequenceMemory`) and
the archive format they are saved in. See ``docs/memory.md``::

    from telesdm.memory import SDM, SequenceMemory, save_archive, load_archive
"""

from telesdm.memory.allocation import DynamicAllocation
from telesdm.memory.encoders import Encoder, Field, RealEncoder
from telesdm.memory.errors import CorruptMemoryFile, FieldRangeError, MemoryInputError
from telesdm.memory.persistence import load_archive, save_archive
from telesdm.memory.sdm import SDM, IterativeRead
from telesdm.memory.sequence import Completion, SequenceMemory
from telesdm.memory.spaces import BinarySpace, RealSpace

__all__ = [
    "SDM",
    "BinarySpace",
    "Completion",
    "CorruptMemoryFile",
    "DynamicAllocation",
    "Encoder",
    "Field",
    "FieldRangeError",
    "IterativeRead",
    "MemoryInputError",
    "RealEncoder",
    "RealSpace",
    "SequenceMemory",
    "load_archive",
    "save_archive",
]
