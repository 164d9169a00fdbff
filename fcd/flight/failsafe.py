"""Failsafes: each watches one condition, fires once when it becomes true, and names its action.

=================  ===========================================  =======================================
failsafe           condition (parameters)                       action
=================  ===========================================  =======================================
gcs                no ground station for ``FS_GCS_TIMEOUT``      ``FS_GCS_ENABLE``: 1 RTL, 2 Land;
                   after one was heard                           disarm if landed
rc                 no pilot input for ``FS_RC_TIMEOUT`` after    ``FS_RC_ENABLE``: 1 RTL, 2 Land in the
                   some was received                             pilot's modes; disarm if landed
battery-low        below ``FS_BATT_LOW_V`` for ``FS_BATT_S``     RTL (latched)
battery-critical   below ``FS_BATT_CRT_V`` for ``FS_BATT_S``     Land (latched)
gnss               no 3-D fix for ``FS_GNSS_TIMEOUT`` in a       Altitude Hold, then Land after
                   position mode                                 ``FS_GNSS_LAND_S`` more without a fix
gateway            the ESC gateway silent ``FS_GW_TIMEOUT``      disarm (nothing else can drive the
                                                                 motors; the gateway stops them itself)
estimator          the filter reset or went non-finite           Land
inertial           the gyro, the accelerometer or the fused      Land (ArduCopter's EKF failsafe: the
                   attitude unhealthy (stale, stuck, NaN, out    attitude runs on the model alone);
                   of range)                                     disarm if landed
baro               the barometer unhealthy                       Land (the height runs on the
                                                                 accelerometer alone and drifts)
fence              beyond the geofence (``FENCE_ENABLE``,        ``FENCE_ACTION``: 1 RTL, 2 Land, 4 Brake
                   ``FENCE_TYPE``; :mod:`fcd.flight.fence`)      (Land where it cannot), 0 none; Land
                                                                 beyond 100 m; disarm if landed
=================  ===========================================  =======================================

A magnetometer failure has no failsafe of its own: the AHRS holds the heading
on the gyro alone (:mod:`fcd.flight.sensor_front_end`), and arming is refused.

RTL and Brake fall back to Land where they cannot be entered (no position).  A failsafe is
reported in the active set until its condition clears; the battery ones stay
until disarmed.  Nothing here acts: :meth:`FailsafeMonitor.evaluate` returns the
actions and the flight core carries them out through the mode manager.
"""

from __future__ import annotations

from dataclasses import dataclass

from fcd.flight.fence import fence_action
from fcd.flight.health import Health
from fcd.flight.response import Response
from fcd.modes.althold import AltHold
from fcd.modes.base import FlightMode
from fcd.modes.land import Land
from fcd.params.registry import ParameterSet, declare

__all__ = ["FailsafeAction", "FailsafeMonitor"]

declare("FS_GCS_ENABLE", int, 1, "", 0, 2, "Ground-station loss: 0 off, 1 RTL, 2 Land.",
        values={0: "Off", 1: "RTL", 2: "Land"})
declare("FS_GCS_TIMEOUT", float, 5.0, "s", 1.0, 120.0, "Ground-station silence that triggers its failsafe.")
declare("FS_RC_ENABLE", int, 1, "", 0, 2, "Pilot-input loss: 0 off, 1 RTL, 2 Land.",
        values={0: "Off", 1: "RTL", 2: "Land"})
declare("FS_RC_TIMEOUT", float, 1.0, "s", 0.1, 10.0, "Pilot-input silence that triggers its failsafe.")
declare("FS_BATT_LOW_V", float, 10.5, "V", 0.0, 60.0, "Battery voltage for RTL (0: off).")
declare("FS_BATT_CRT_V", float, 10.0, "V", 0.0, 60.0, "Battery voltage for Land (0: off).")
declare("FS_BATT_S", float, 2.0, "s", 0.0, 30.0, "Time below a battery threshold before it fires.")
declare("FS_GNSS_TIMEOUT", float, 3.0, "s", 1.1, 30.0, "Time without a 3-D fix that counts as GNSS loss.")
declare("FS_GNSS_LAND_S", float, 10.0, "s", 0.0, 300.0, "Time in Altitude Hold without GNSS before Land.")
declare("FS_GW_TIMEOUT", float, 0.5, "s", 0.05, 5.0, "ESC gateway silence that counts as its loss.")
declare("DISARM_DELAY", float, 10.0, "s", 0.0, 127.0, "Disarm after this long landed (0: never automatically).")

@dataclass(frozen=True)
class FailsafeAction:
    """A failsafe that fired: which, what to do and why."""

    failsafe: str
    action: Response
    reason: str


class FailsafeMonitor:
    """The failsafes' state across periods."""

    def __init__(self) -> None:
        self.active: set[str] = set()
        self._low_since: dict[str, float | None] = {"battery-low": None, "battery-critical": None}
        self._gnss_althold_since_s: float | None = None
        self.fired: list[tuple[float, FailsafeAction]] = []

    def reset(self) -> None:
        """Forget latched failsafes (on disarm)."""
        self.active.clear()
        self._low_since = dict.fromkeys(self._low_since)
        self._gnss_althold_since_s = None

    def evaluate(self, health: Health, params: ParameterSet, armed: bool, landed: bool,
                 mode: FlightMode) -> list[FailsafeAction]:
        """The actions of the failsafes that fire in this period, in the flight mode ``mode``.

        An RC loss acts in the modes a pilot flies (:attr:`~fcd.modes.base.FlightMode.piloted`),
        a GNSS loss in those that need a position (``requires_position``), a ground-station
        loss in every mode but Land.
        """
        actions: list[FailsafeAction] = []
        if not armed:
            self.active.discard("gateway")
            return actions
        t = health.t_s

        def fire(name: str, condition: bool, action: Response, reason: str) -> None:
            if condition and name not in self.active:
                self.active.add(name)
                actions.append(FailsafeAction(name, Response.DISARM if landed else action, reason))
            elif not condition and name in self.active and not name.startswith("battery"):
                self.active.discard(name)

        gcs_lost = health.gcs_age_s is not None and health.gcs_age_s > params["FS_GCS_TIMEOUT"]
        if params["FS_GCS_ENABLE"]:
            fire("gcs", gcs_lost and not isinstance(mode, Land),
                 Response.RTL if params["FS_GCS_ENABLE"] == 1 else Response.LAND,
                 f"ground station lost for {params['FS_GCS_TIMEOUT']:g} s")
        rc_lost = health.rc_age_s is not None and health.rc_age_s > params["FS_RC_TIMEOUT"]
        if params["FS_RC_ENABLE"]:
            fire("rc", rc_lost and mode.piloted, Response.RTL if params["FS_RC_ENABLE"] == 1 else Response.LAND,
                 f"pilot input lost for {params['FS_RC_TIMEOUT']:g} s")
        for name, key, action in (("battery-critical", "FS_BATT_CRT_V", Response.LAND),
                                  ("battery-low", "FS_BATT_LOW_V", Response.RTL)):
            threshold = params[key]
            low = threshold > 0 and health.battery_v is not None and health.battery_v < threshold
            if not low:
                self._low_since[name] = None
            elif self._low_since[name] is None:
                self._low_since[name] = t
            persistent = low and t - self._low_since[name] >= params["FS_BATT_S"]
            if persistent and name == "battery-low" and "battery-critical" in self.active:
                continue  # the critical one already acted
            fire(name, persistent, action, f"battery {health.battery_v or 0.0:.2f} V below {key} {threshold:g} V")
        gnss_lost = health.gnss_fix_age_s > params["FS_GNSS_TIMEOUT"]
        if not gnss_lost:
            self.active.discard("gnss")
            self._gnss_althold_since_s = None
        elif mode.requires_position and "gnss" not in self.active:
            fire("gnss", True, Response.ALTHOLD, "GNSS lost in a position mode")
            self._gnss_althold_since_s = t
        elif "gnss" in self.active and isinstance(mode, AltHold) and not landed \
                and self._gnss_althold_since_s is not None and t - self._gnss_althold_since_s >= params["FS_GNSS_LAND_S"]:
            self._gnss_althold_since_s = None
            actions.append(FailsafeAction("gnss", Response.LAND, f"no GNSS for {params['FS_GNSS_LAND_S']:g} s more"))
        fire("gateway", health.gateway_age_s > params["FS_GW_TIMEOUT"], Response.DISARM,
             f"ESC gateway silent for {params['FS_GW_TIMEOUT']:g} s")
        fire("estimator", health.estimator_failed, Response.LAND, "estimator failed")
        inertial = next((f"{kind} {reason}" for kind, reason in health.sensor_faults
                         if kind in ("gyro", "accel", "attitude")), "")
        fire("inertial", bool(inertial), Response.LAND, inertial)
        baro = health.sensor_fault("baro")
        fire("baro", bool(baro), Response.LAND, f"baro {baro}")
        fence = fence_action(params, health.fence_outside_m) if health.fence_breach else None
        fire("fence", fence is not None, fence, f"fence breached: {health.fence_breach}")
        for action in actions:
            self.fired.append((t, action))
        return actions
