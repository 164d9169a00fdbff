"""The internal command API's results: what MAVLink's COMMAND_ACK and the tests both read.

The numbering is MAVLink's MAV_RESULT, so the endpoint passes it through; nothing
here imports MAVLink.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

__all__ = ["CommandResult", "Outcome", "Severity"]


class CommandResult(IntEnum):
    """A command's result, numbered as MAVLink's MAV_RESULT (what COMMAND_ACK carries)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


class Severity(IntEnum):
    """Event severities, numbered as MAVLink's MAV_SEVERITY (and syslog)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True)
class Outcome:
    """A command's result and, when refused, the one-line reason."""

    result: CommandResult
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.result == CommandResult.ACCEPTED

    @classmethod
    def accepted(cls) -> "Outcome":
        return cls(CommandResult.ACCEPTED)

    @classmethod
    def denied(cls, reason: str) -> "Outcome":
        return cls(CommandResult.DENIED, reason)

    @classmethod
    def failed(cls, reason: str) -> "Outcome":
        return cls(CommandResult.FAILED, reason)
