"""The mode manager: the only place the flight mode changes, refusing with a reason.

As ArduCopter's ``Copter::set_mode``: the request names the mode and why (a ground
station, a failsafe, the end of a mission); a mode that needs a position the
estimator cannot give, or that refuses on ``enter``, leaves the vehicle in its mode
and the caller gets the reason.  Every change is recorded with its time and reason.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from fcd.modes.base import FlightMode, ModeInputs

__all__ = ["ModeManager", "ModeChange"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ModeChange:
    """One accepted change."""

    t_s: float
    previous: str
    mode: str
    reason: str


class ModeManager:
    """Holds the modes by name and the current one.

    Parameters
    ----------
    modes : list of FlightMode
    initial : str
        The mode at power-on (entered without checks: it must need nothing).
    """

    def __init__(self, modes: list[FlightMode], initial: str = "stabilize") -> None:
        self.modes = {mode.name: mode for mode in modes}
        self.current: FlightMode = self.modes[initial]
        self.history: list[ModeChange] = []

    @property
    def name(self) -> str:
        return self.current.name

    def refusal(self, name: str, inputs: ModeInputs) -> str | None:
        """Why ``name`` cannot be entered now, or None."""
        mode = self.modes.get(name)
        if mode is None:
            return f"unknown mode {name!r}: one of {', '.join(self.modes)}"
        if mode.requires_position and not inputs.position_ok:
            return f"{name} needs a position: no GNSS fix or the estimate is not aligned"
        return None

    def set_mode(self, name: str, inputs: ModeInputs, reason: str) -> str | None:
        """Switch to ``name``; returns None on success or the reason it was refused."""
        refusal = self.refusal(name, inputs)
        if refusal is None:
            mode = self.modes[name]
            refusal = mode.enter(inputs)
            if refusal is not None:
                refusal = f"{name}: {refusal}"
        if refusal is not None:
            log.info("mode %s refused (%s): %s", name, reason, refusal)
            return refusal
        previous = self.current
        if mode is not previous:
            previous.exit()
        self.current = mode
        self.history.append(ModeChange(inputs.t_s, previous.name, name, reason))
        log.info("mode %s -> %s (%s)", previous.name, name, reason)
        return None
