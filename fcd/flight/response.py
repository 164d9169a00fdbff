"""What a failsafe or the geofence asks the flight core to do: a typed answer, not a string.

Each response but :attr:`Response.DISARM` names the flight mode it switches to (its value
is that mode's name).  :meth:`fcd.flight.core.FlightCore` carries them out: RTL and Brake
fall back to Land where they cannot be entered (no position), and a vehicle on the ground
disarms whatever the response.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["Response"]


class Response(StrEnum):
    """A failsafe's action.

    Examples
    --------
    >>> Response.RTL.mode, Response.DISARM.mode is None
    ('rtl', True)
    """

    RTL = "rtl"
    LAND = "land"
    BRAKE = "brake"
    ALTHOLD = "althold"
    DISARM = "disarm"

    @property
    def mode(self) -> str | None:
        """The flight mode it switches to (None: it disarms)."""
        return None if self is Response.DISARM else self.value

    @property
    def falls_back_to_land(self) -> bool:
        """Whether Land flies where its own mode cannot be entered (RTL and Brake need a position)."""
        return self in (Response.RTL, Response.BRAKE)
