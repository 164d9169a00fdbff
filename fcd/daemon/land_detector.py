"""The land detector: decides from the estimate whether the vehicle stands on the ground.

Airborne -> landed when, for ``LAND_DETECT_S``, the vertical speed estimate stays
below ``LAND_DETECT_VZ`` while the altitude reference runs more than
``LAND_DETECT_LAG`` below the estimate and the commanded thrust is below
``LAND_DETECT_THR`` of the hover thrust: the controller asks to go down, has cut
the thrust, and the vehicle does not move, which only the ground explains (as
ArduCopter's detector, which waits for the throttle at its lower limit).  Landed -> airborne is
decided by the flight core when a mode asks to take off.
"""

from __future__ import annotations

from fcd.params.registry import ParameterSet, declare

__all__ = ["LandDetector"]

declare("LAND_DETECT_S", float, 1.0, "s", 0.2, 10.0, "How long the landed condition must hold.")
declare("LAND_DETECT_VZ", float, 0.15, "m/s", 0.02, 1.0, "Largest vertical speed that counts as standing still.")
declare("LAND_DETECT_THR", float, 0.9, "", 0.3, 1.0, "Commanded thrust below this fraction of hover counts as cut.")
declare("LAND_DETECT_LAG", float, 0.5, "m", 0.1, 2.0, "How far the altitude reference must run below the estimate.")


class LandDetector:
    """``landed`` starts True: the vehicle powers up on the ground."""

    def __init__(self) -> None:
        self.landed = True
        self._since_s: float | None = None

    def take_off(self) -> None:
        self.landed, self._since_s = False, None

    def update(self, t_s: float, z_ref_m: float, z_hat_m: float, dz_hat_mps: float, thrust_fraction: float,
               params: ParameterSet) -> bool:
        """Advance with this period's reference, estimate and thrust (of hover); returns ``landed``."""
        if self.landed:
            return True
        pressing = z_ref_m < z_hat_m - params["LAND_DETECT_LAG"] and abs(dz_hat_mps) < params["LAND_DETECT_VZ"] \
            and thrust_fraction < params["LAND_DETECT_THR"]
        if not pressing:
            self._since_s = None
        elif self._since_s is None:
            self._since_s = t_s
        elif t_s - self._since_s >= params["LAND_DETECT_S"]:
            self.landed, self._since_s = True, None
        return self.landed
