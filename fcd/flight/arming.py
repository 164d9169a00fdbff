"""Pre-arm checks: each failure is one line a pilot can act on.

The checks, as ArduCopter's: every sensor is healthy (first, as the cause
of most of the others: "gyro: stale: no sample for 0.30 s"), the estimator has converged, the attitude is sane,
the ESC gateway answers, the battery is above ``ARMING_VOLT_MIN``, a position mode
has a 3-D fix, a manual-throttle mode has the throttle low, no failsafe is active, and
the flight log can be written ("Logging failed: ...", as ArduPilot's "PreArm: Logging failed"), and an
enabled geofence allows it ("Fence: vehicle outside the fence: ...", as ArduCopter's "PreArm: Fence: ...";
:meth:`fcd.flight.fence.FenceMonitor.prearm_failure`).
``ARMING_CHECK`` = 0 skips them (forced arming, as MAVLink's magic 21196 does).
"""

from __future__ import annotations

import math

from fcd.flight.health import Health
from fcd.modes.base import FlightMode
from fcd.params.registry import ParameterSet, declare

__all__ = ["prearm_failures"]

declare("ARMING_CHECK", int, 1, "", 0, 1, "ArduPilot's meaning: 1 runs all the pre-arm checks before arming, 0 none. "
        "ArduPilot's per-check bits are refused (out of range): fcd does not skip single checks.",
        display_name="Pre-arm checks", values={0: "None", 1: "All"})
declare("ARMING_VOLT_MIN", float, 11.0, "V", 0.0, 60.0, "Lowest battery voltage that allows arming (0: no check).")
declare("ARMING_POS_SIGMA", float, 3.0, "m", 0.1, 100.0, "Largest horizontal position sigma that allows arming.")
declare("ARMING_TILT_MAX", float, 20.0, "deg", 1.0, 60.0, "Largest tilt that allows arming.")

#: Throttle below which a manual mode may arm.
THROTTLE_LOW = 0.1
#: The gateway must have answered within this to arm [s].
GATEWAY_FRESH_S = 0.5


def prearm_failures(health: Health, mode: FlightMode, params: ParameterSet, active_failsafes: list[str]) -> list[str]:
    """Every reason the vehicle may not arm now (empty: it may)."""
    reasons: list[str] = [f"{kind}: {reason}" for kind, reason in health.sensor_faults
                          if kind != "gnss" or mode.requires_position]
    if not health.estimate_aligned:
        reasons.append("estimator not aligned: waiting for GNSS, barometer and attitude")
    elif health.position_sigma_m > params["ARMING_POS_SIGMA"]:
        reasons.append(f"position not converged: sigma {health.position_sigma_m:.1f} m > "
                       f"ARMING_POS_SIGMA {params['ARMING_POS_SIGMA']:g} m")
    if health.estimator_failed:
        reasons.append("estimator failed in this period")
    if health.tilt_rad > math.radians(params["ARMING_TILT_MAX"]):
        reasons.append(f"attitude not level: tilt {math.degrees(health.tilt_rad):.0f} deg > ARMING_TILT_MAX")
    if health.gateway_age_s > GATEWAY_FRESH_S:
        reasons.append("ESC gateway not answering")
    minimum = params["ARMING_VOLT_MIN"]
    if minimum > 0:
        if health.battery_v is None:
            reasons.append("battery voltage not reported")
        elif health.battery_v < minimum:
            reasons.append(f"battery {health.battery_v:.2f} V below ARMING_VOLT_MIN {minimum:g} V")
    if mode.requires_position and health.gnss_fix_age_s > params["FS_GNSS_TIMEOUT"]:
        reasons.append(f"{mode.name} needs a 3D GNSS fix")
    if mode.manual_throttle and health.throttle > THROTTLE_LOW:
        reasons.append(f"throttle not low ({health.throttle:.2f}) in {mode.name}")
    if active_failsafes:
        reasons.append("failsafe active: " + ", ".join(active_failsafes))
    if health.logging_fault:
        reasons.append(f"Logging failed: {health.logging_fault}")
    if health.fence_prearm:
        reasons.append(health.fence_prearm)
    return reasons
