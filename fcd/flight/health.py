"""The vehicle's health in one period, as the pre-arm checks and the failsafes read it."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Health"]


@dataclass(frozen=True, slots=True)
class Health:
    """What the core knows about its sensors, links and estimator at ``t_s``.

    Attributes
    ----------
    t_s : float
    estimate_aligned : bool
        Position, altitude and attitude have been set from measurements.
    position_sigma_m : float
        Largest horizontal position standard deviation of the filter [m].
    tilt_rad : float
        Largest of |theta|, |phi| [rad].
    estimator_failed : bool
        The filter reset or produced a non-finite estimate in this period.
    gnss_fix_age_s : float
        Time since the last 3-D fix [s] (inf if none yet).
    gateway_age_s : float
        Time since the ESC gateway last answered [s].
    battery_v : float or None
        Vehicle battery voltage [V] (None: not reported yet).
    gcs_age_s : float or None
        Time since a ground station was last heard [s] (None: none heard yet).
    rc_age_s : float or None
        Time since the last pilot input [s] (None: none yet).
    throttle : float
        The pilot's throttle 0..1 (0.5 without a pilot).
    sensor_faults : tuple of (str, str)
        Every unhealthy sensor as (kind, one-line reason), kinds of
        :data:`fcd.sensors.plausibility.KINDS` (empty: all healthy).
    logging_fault : str
        Why the flight log cannot be written ('' while it can; :mod:`fcd.mavlink.tlog`).
    fence_breach : str
        The geofence limits the vehicle is beyond, named ('' inside or no fence; :mod:`fcd.flight.fence`).
    fence_outside_m : float
        How far beyond the fence [m] (0 inside).
    fence_prearm : str
        Why the fence forbids arming ('' when it does not).
    """

    t_s: float
    estimate_aligned: bool
    position_sigma_m: float
    tilt_rad: float
    estimator_failed: bool
    gnss_fix_age_s: float
    gateway_age_s: float
    battery_v: float | None
    gcs_age_s: float | None
    rc_age_s: float | None
    throttle: float
    sensor_faults: tuple[tuple[str, str], ...] = ()
    logging_fault: str = ""
    fence_breach: str = ""
    fence_outside_m: float = 0.0
    fence_prearm: str = ""

    def sensor_fault(self, kind: str) -> str:
        """Why sensor ``kind`` is unhealthy ('' when it is not)."""
        for name, reason in self.sensor_faults:
            if name == kind:
                return reason
        return ""
