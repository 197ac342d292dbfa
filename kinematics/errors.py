"""Errors raised by :mod:`telesdm.kinematics`: :class:`KinematicsError` and its subclasses.

Each is a :class:`telesdm.errors.TelesdmError` carrying the offending values, so that a boundary
(the client loop, the CLI) can report them.
"""

from __future__ import annotations

from telesdm.errors import TelesdmError


class KinematicsError(TelesdmError):
    """Root of the kinematics errors."""


class InvalidInputError(KinematicsError, ValueError):
    """An array argument has the wrong shape or holds NaN/inf.

    Attributes:
        name: Name of the argument, e.g. ``"target_pos"``.
        shape: Shape that was given.
        expected: Expected shape, e.g. ``(3,)``.
        reason: What is wrong with it.
    """

    def __init__(
        self, name: str, shape: tuple[int, ...], expected: tuple[int, ...], reason: str
    ) -> None:
        super().__init__(f"{name}: {reason} (shape {shape}, expected {expected})")
        self.name = name
        self.shape = shape
        self.expected = expected
        self.reason = reason


class ModelError(KinematicsError, ValueError):
    """A URDF cannot be used as a serial arm model.

    Attributes:
        path: The URDF file.
        reason: Why it was rejected (missing frame, unsupported joint type, ...).
    """

    def __init__(self, path: object, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = path
        self.reason = reason
