"""One exception base for the project, with specific subclasses."""

from __future__ import annotations


class RabicError(Exception):
    """Base of every error raised by rabic-hil."""


class ParameterError(RabicError, ValueError):
    """A parameter or configuration value is invalid.

    Attributes:
        field: name of the offending field.
        allowed: what the field may hold.
    """

    def __init__(self, field: str, problem: str, allowed: str) -> None:
        self.field = field
        self.allowed = allowed
        super().__init__(f"{field}: {problem} (allowed: {allowed})")


class DecodeError(RabicError, ValueError):
    """A wire message does not match the contract.

    Attributes:
        reason: a short machine-readable reason, used as a counter key
            (``"malformed"``, ``"version"``, ``"dof"``, ``"type"``, ``"non_finite"``, ...).
    """

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


class SchemaMismatch(RabicError, ValueError):
    """The peer speaks another schema version or has another number of joints."""


class DeadlineMissed(RabicError, TimeoutError):
    """A command did not arrive before its deadline."""


class RobotUnavailable(RabicError, ConnectionError):
    """No robot answered (no ``meta`` reply, no state)."""
