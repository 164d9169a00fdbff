"""The MAVLink dialect fcd speaks: ArduPilot's (a superset of common), MAVLink 2 framing.

pymavlink picks the framing at import from ``$MAVLINK20``; it is set here before
the dialect module is imported so that every encoder fcd creates writes MAVLink 2.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

__all__ = ["mavlink", "encoder", "NED_FROM_ENU", "COPTER_MODE_NUMBERS"]

#: ArduCopter's custom mode numbers for our modes.
COPTER_MODE_NUMBERS = {"stabilize": 0, "althold": 2, "auto": 3, "guided": 4, "loiter": 5, "rtl": 6, "circle": 7,
                       "land": 9, "brake": 17}


def encoder(system_id: int = 1, component_id: int = 1) -> "mavlink.MAVLink":
    """A MAVLink 2 encoder that packs messages without writing them anywhere."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def NED_FROM_ENU(x_east: float, y_north: float, z_up: float) -> tuple[float, float, float]:
    """(north, east, down) of an ENU vector."""
    return y_north, x_east, -z_up
