"""The exception hierarchy shared by every telesdm component.

One root, :class:`TelesdmError`; subclasses carry the values that went wrong so that a boundary
(the server loop, the CLI) can turn them into a log line or a reply. Domain code raises.
"""

from __future__ import annotations


class TelesdmError(Exception):
    """Root of every error telesdm raises on purpose."""


class ConfigError(TelesdmError, ValueError):
    """A configuration value is invalid.

    Attributes:
        field: Dotted name of the offending field, e.g. ``"server.rate_hz"``.
        value: The value that was given.
    """

    def __init__(self, field: str, value: object, reason: str) -> None:
        super().__init__(f"{field}={value!r}: {reason}")
        self.field = field
        self.value = value
        self.reason = reason


class NotFittedError(TelesdmError, ValueError, AttributeError):
    """A model was used before ``fit`` (as scikit-learn's ``NotFittedError``)."""
