"""Errors raised by the SDM library; each carries the values that went wrong."""

from __future__ import annotations

from telesdm.errors import TelesdmError

__all__ = ["CorruptMemoryFile", "FieldRangeError", "MemoryInputError"]


class MemoryInputError(TelesdmError, ValueError):
    """An input to a memory has the wrong shape, dtype or holds NaN / inf.

    Attributes:
        name: Name of the offending argument or field (``"traj"``, ``"address"``, ``"j1"``).
        reason: What is wrong with it.
    """

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"{name}: {reason}")
        self.name = name
        self.reason = reason


class FieldRangeError(MemoryInputError):
    """A field value lies outside the range its encoder declared.

    Attributes:
        field: Field name, e.g. ``"j1"``.
        value: The offending value.
        low: Lower bound of the declared range.
        high: Upper bound of the declared range.
    """

    def __init__(self, field: str, value: float, low: float, high: float) -> None:
        super().__init__(field, f"value {value!r} outside the declared range [{low}, {high}]")
        self.field = field
        self.value = value
        self.low = low
        self.high = high


class CorruptMemoryFile(TelesdmError):
    """A memory archive is truncated, corrupted or of an unknown format version.

    Attributes:
        path: The file that was refused.
        problem: What check failed (``"truncated"``, ``"checksum mismatch"``, ...).
    """

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem
