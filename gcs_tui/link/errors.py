"""Typed errors of the link: what the pilot is told when something does not happen."""

from __future__ import annotations

__all__ = ["LinkError", "CommandTimeout", "CommandRefused", "MissionError", "ParamRefused", "VehicleNotHeard"]


class LinkError(Exception):
    """Something asked of the vehicle did not happen; ``str()`` is one line for the pilot."""


class CommandTimeout(LinkError):
    """No answer after every retry.

    Parameters
    ----------
    what : str
        What was asked ("COMMAND_LONG 400", "mission upload", ...).
    attempts : int
    """

    def __init__(self, what: str, attempts: int) -> None:
        super().__init__(f"{what}: no answer after {attempts} attempt{'s' if attempts != 1 else ''}")
        self.what, self.attempts = what, attempts


class CommandRefused(LinkError):
    """The vehicle answered COMMAND_ACK with a result other than ACCEPTED.

    Parameters
    ----------
    command : str
        The command's name.
    result : int
        MAV_RESULT.
    result_name : str
    reason : str
        The vehicle's own words (a STATUSTEXT sent with the refusal), or empty.
    """

    def __init__(self, command: str, result: int, result_name: str, reason: str = "") -> None:
        super().__init__(f"{command} refused ({result_name})" + (f": {reason}" if reason else ""))
        self.command, self.result, self.result_name, self.reason = command, result, result_name, reason


class MissionError(LinkError):
    """A mission transfer ended with a MISSION_ACK other than ACCEPTED, or broke off."""

    def __init__(self, message: str, result: int | None = None) -> None:
        super().__init__(message)
        self.result = result


class ParamRefused(LinkError):
    """A PARAM_SET came back with the old value (the vehicle's reason, when it sent one)."""

    def __init__(self, name: str, asked: float, kept: float, reason: str = "") -> None:
        super().__init__(f"{name} = {asked:g} refused, still {kept:g}" + (f": {reason}" if reason else ""))
        self.name, self.asked, self.kept, self.reason = name, asked, kept, reason


class VehicleNotHeard(LinkError):
    """The pilot chose a system id no HEARTBEAT has come from, so there is nothing to fly.

    Parameters
    ----------
    system_id : int
        The system id asked for.
    heard : tuple of int
        The system ids heard on this link, in order.
    """

    def __init__(self, system_id: int, heard: tuple[int, ...]) -> None:
        names = ", ".join(str(s) for s in heard) if heard else "none"
        super().__init__(f"system {system_id} not heard on this link (heard: {names})")
        self.system_id, self.heard = system_id, heard
