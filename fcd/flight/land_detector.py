"""The land detector: decides from the estimate whether the vehicle stands on the ground.

Airborne -> landed when, for ``LAND_DETECT_S``, the vertical speed estimate stays
below ``LAND_DETECT_VZ`` while the altitude reference runs more than
``LAND_DETECT_LAG`` below the estimate and the commanded thrust is below
``LAND_DETECT_THR`` of the hover thrust: the controller asks to go down, has cut
the thrust, and the vehicle does not move, which only the ground explains (as
ArduCopter's detector, which waits for the throttle at its lower limit).  Landed -> airborne is
decided by the flight core when a mode asks to take off.

Hover is the thrust the core has learned the vehicle hovers at
(:mod:`fcd.flight.hover_thrust`), so the fraction means the same on a vehicle
heavier or lighter than configured.  ``LAND_DETECT_THR`` = 0.95: a vehicle in
the air with 5 % less than its hover thrust accelerates downwards at 0.05 g =
0.49 m/s^2, and cannot stay within +-``LAND_DETECT_VZ`` for ``LAND_DETECT_S``
(which a change of 0.3 m/s in 1 s would break), so only the ground holds it
there.  The GNSS modes' altitude loop, whose integrator runs within 0.2 m of
its reference only, cuts no more than that on the ground with the Land
descent's 1 m lead: measured 0.936 of hover after Stabilize, 0.863 after
Guided, which the former 0.9 missed (the vehicle stood armed on the ground).

Without an accelerometer the filter's vertical speed is the model's alone: on
the ground the model, which knows nothing of the ground's reaction, keeps
predicting the descent the thrust would give, the estimate never comes back under
``LAND_DETECT_VZ`` (measured: -0.6 m/s, standing, after an accelerometer loss),
and the controller, believing it sinks too fast, holds the thrust near hover.
The core then says the velocity is not to be trusted, and the detector judges
from the altitude estimate, which the barometer holds: standing still is the
least-squares slope of the altitude over twice ``LAND_DETECT_S`` (which averages
the barometer's noise down), and in place of the thrust cut the vehicle must be
back within ``LAND_DETECT_LAG`` of the altitude it took off from.  Landing on
ground higher than that keeps the vehicle armed at the thrust it holds, for the
pilot to disarm, rather than risk a disarm in the air.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from fcd.params.registry import ParameterSet, declare

__all__ = ["LandDetector"]

declare("LAND_DETECT_S", float, 1.0, "s", 0.2, 10.0, "How long the landed condition must hold.")
declare("LAND_DETECT_VZ", float, 0.15, "m/s", 0.02, 1.0, "Largest vertical speed that counts as standing still.")
declare("LAND_DETECT_THR", float, 0.95, "", 0.3, 1.0,
        "Commanded thrust below this fraction of the learned hover thrust counts as cut.")
declare("LAND_DETECT_LAG", float, 0.5, "m", 0.1, 2.0, "How far the altitude reference must run below the estimate.")
declare("TKOFF_LIFT_M", float, 0.3, "m", 0.05, 2.0,
        "Climb above the take-off altitude estimate after which a take-off counts as lifted off.")


class LandDetector:
    """``landed`` starts True: the vehicle powers up on the ground."""

    def __init__(self) -> None:
        self.landed = True
        self._since_s: float | None = None
        self._altitudes: deque[tuple[float, float]] = deque()  # (t [s], z_hat [m]) over 2 LAND_DETECT_S
        self._ground_z_m = 0.0
        self.lifting_off = False

    def take_off(self, ground_z_m: float = 0.0) -> None:
        """Airborne from ``ground_z_m`` [m], the altitude estimate on the ground."""
        self.landed, self._since_s, self._ground_z_m = False, None, ground_z_m
        self.lifting_off = True
        self._altitudes.clear()

    def on_skids(self, z_hat_m: float, params: ParameterSet) -> bool:
        """Whether a take-off is still on the ground: ``TKOFF_LIFT_M`` not yet climbed since :meth:`take_off`.

        Once the altitude estimate has risen that far the vehicle has lifted off for the rest of
        the flight (until it lands again).
        """
        if self.lifting_off and z_hat_m - self._ground_z_m >= params["TKOFF_LIFT_M"]:
            self.lifting_off = False
        return self.lifting_off and not self.landed

    def update(self, t_s: float, z_ref_m: float, z_hat_m: float, dz_hat_mps: float, thrust_fraction: float,
               params: ParameterSet, velocity_trusted: bool = True) -> bool:
        """Advance with this period's reference, estimate and thrust (of hover); returns ``landed``.

        ``velocity_trusted`` False (the accelerometer lost): stillness is the altitude's own slope.
        """
        if self.landed:
            return True
        window_s = 2.0 * params["LAND_DETECT_S"]
        self._altitudes.append((t_s, z_hat_m))
        while self._altitudes[0][0] < t_s - window_s:
            self._altitudes.popleft()
        pressing = z_ref_m < z_hat_m - params["LAND_DETECT_LAG"]
        if velocity_trusted:
            pressing = pressing and abs(dz_hat_mps) < params["LAND_DETECT_VZ"] \
                and thrust_fraction < params["LAND_DETECT_THR"]
        else:
            pressing = pressing and abs(self._altitude_slope_mps(window_s)) < params["LAND_DETECT_VZ"] \
                and abs(z_hat_m - self._ground_z_m) < params["LAND_DETECT_LAG"]
        if not pressing:
            self._since_s = None
        elif self._since_s is None:
            self._since_s = t_s
        elif t_s - self._since_s >= params["LAND_DETECT_S"]:
            self.landed, self._since_s = True, None
        return self.landed

    def _altitude_slope_mps(self, window_s: float) -> float:
        """The altitude's least-squares slope [m/s]; infinite until a whole window is held."""
        if len(self._altitudes) < 3 or self._altitudes[-1][0] - self._altitudes[0][0] < 0.9 * window_s:
            return float("inf")
        t, z = np.array(self._altitudes).T
        t = t - t.mean()
        return float(t @ (z - z.mean()) / (t @ t))
