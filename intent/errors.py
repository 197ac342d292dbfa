"""Errors of the intention-detection layer (classifier, tracker, service)."""

from __future__ import annotations

from telesdm.errors import TelesdmError

__all__ = ["IntentInputError", "UnknownTaskError"]


class IntentInputError(TelesdmError, ValueError):
    """An input to the classifier or tracker has the wrong shape, type or values.

    Attributes:
        name: The offending argument (``"X"``, ``"y"``, ``"x_t"``, ``"mask"``, ...).
        reason: What is wrong with it.
    """

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"{name}: {reason}")
        self.name = name
        self.reason = reason


class UnknownTaskError(TelesdmError, KeyError):
    """A task label the classifier has not learnt.

    Attributes:
        label: The label asked for.
        known: The labels the classifier knows.
    """

    def __init__(self, label: object, known: list[str]) -> None:
        super().__init__(f"unknown task {label!r}; known: {known}")
        self.label = label
        self.known = known
