"""A simulated pilot who holds altitude in Stabilize with the throttle stick, as a person would.

Stabilize has no altitude feedback: the throttle stick sets the total thrust
(:func:`fcd.modes.stabilize.pilot_thrust_n`, 0.5 is the nominal vehicle's hover).
Holding the nominal hover stick for a whole scenario measures how far the true
vehicle's weight is from the nominal one, not the attitude loop: a vehicle 30 %
lighter climbs away, one 30 % heavier sinks to the ground.  A person flying
Stabilize watches the height and keeps nudging the stick; :class:`ThrottlePilot`
does that, with what limits a person:

* a **reaction delay**: the pilot acts on what they saw ``reaction_delay_s`` ago.
  0.25 s is a typical simple visual reaction time and lies in the range of the
  effective delays McRuer and Jex's crossover model fits to pilots in
  compensatory tracking (about 0.1-0.4 s; "A review of quasi-linear pilot
  models", IEEE Trans. Human Factors in Electronics, 1967);
* a **bounded stick rate**: the stick moves at most ``stick_rate_per_s`` of its
  travel per second; 1.0 (the whole travel in 1 s) is a deliberate, smooth
  correction, not a flick;
* a **proportional-derivative habit**: the stick goes below the hover centre by
  ``alt_gain_per_m`` per metre above the target and by ``climb_gain_per_mps`` per
  metre per second of climb, no memory (integral) of past errors.  A vehicle
  whose hover stick is off-centre therefore settles off the target: with
  hover stick ``h``, ``(h - 0.5) / alt_gain_per_m`` metres below it (e.g. a
  vehicle 30 % heavier: h = 0.65, 1.9 m low with the default gains).

The pilot is pure: it is told the time and what it sees, and answers the stick.
It touches the throttle only; the scenario's attitude references are its own.

Examples
--------
>>> pilot = ThrottlePilot(target_alt_m=10.0)
>>> pilot.update(0.0, alt_m=15.0, climb_mps=0.0)  # 5 m high, not reacted yet
0.5
>>> round(pilot.update(0.3, alt_m=15.0, climb_mps=0.0), 3)  # wants 0.1; 0.3 s at 1 travel/s
0.2
"""

from __future__ import annotations

import math
from collections import deque

from fcd.errors import ParameterError
from fcd.modes.base import NEUTRAL

__all__ = ["ThrottlePilot", "HOVER_STICK"]

#: The throttle stick's centre, the nominal vehicle's hover in Stabilize (0..1 travel).
HOVER_STICK = NEUTRAL.throttle


def _check(name: str, value: float, low: float, high: float, unit: str) -> float:
    if not (math.isfinite(value) and low <= value <= high):
        raise ParameterError(name, value, f"{low} <= {name} <= {high} {unit}".rstrip())
    return float(value)


class ThrottlePilot:
    """A person holding ``target_alt_m`` with the throttle stick: delayed, rate-bounded, PD.

    Parameters
    ----------
    target_alt_m : float
        Altitude to hold [m] (the scenario's hover height, ENU up from home).
    reaction_delay_s : float
        What the pilot acts on is what they saw this long ago [s], 0 .. 1.
    stick_rate_per_s : float
        Largest stick speed [travel/s], 0.1 .. 10 (1.0: the whole travel in 1 s).
    alt_gain_per_m : float
        Stick below centre per metre above the target [travel/m], 0 .. 1.
    climb_gain_per_mps : float
        Stick below centre per m/s of climb [travel/(m/s)], 0 .. 1.
    stick : float
        The stick at the start [travel, 0..1]; default the hover centre.

    Notes
    -----
    Default gains: the vertical channel is a double integrator of 2 g per unit of
    stick (twice hover thrust at full stick), so with the 0.25 s delay they give a
    crossover near 2.1 rad/s with about 39 degrees of phase margin: a correction
    within a few seconds that overshoots a little, as a person's does.
    """

    #: The position axes the pilot holds (eq. 2.30 names): the height only.
    HOLDS = ("z",)

    def __init__(self, target_alt_m: float, reaction_delay_s: float = 0.25, stick_rate_per_s: float = 1.0,
                 alt_gain_per_m: float = 0.08, climb_gain_per_mps: float = 0.10,
                 stick: float = HOVER_STICK) -> None:
        self.target_alt_m = _check("target_alt_m", target_alt_m, -1e4, 1e4, "m")
        self.reaction_delay_s = _check("reaction_delay_s", reaction_delay_s, 0.0, 1.0, "s")
        self.stick_rate_per_s = _check("stick_rate_per_s", stick_rate_per_s, 0.1, 10.0, "1/s")
        self.alt_gain_per_m = _check("alt_gain_per_m", alt_gain_per_m, 0.0, 1.0, "1/m")
        self.climb_gain_per_mps = _check("climb_gain_per_mps", climb_gain_per_mps, 0.0, 1.0, "s/m")
        self.stick = _check("stick", stick, 0.0, 1.0, "")
        self._seen: deque[tuple[float, float, float]] = deque()
        self._last_t_s: float | None = None

    def update(self, t_s: float, alt_m: float, climb_mps: float) -> float:
        """Note what the pilot sees at ``t_s`` and return the throttle stick then [0..1].

        Parameters
        ----------
        t_s : float
            Time [s], non-decreasing from call to call.
        alt_m : float
            Altitude the pilot sees now [m].
        climb_mps : float
            Climb rate the pilot sees now [m/s], positive up.
        """
        self._seen.append((t_s, alt_m, climb_mps))
        dt_s = 0.0 if self._last_t_s is None else max(t_s - self._last_t_s, 0.0)
        self._last_t_s = t_s
        # The newest sight old enough to have been reacted to; older ones are no longer needed.
        acted_on = None
        while self._seen and self._seen[0][0] <= t_s - self.reaction_delay_s:
            acted_on = self._seen.popleft()
        if acted_on is None:
            return self.stick
        self._seen.appendleft(acted_on)
        _, alt_seen_m, climb_seen_mps = acted_on
        wanted = HOVER_STICK - self.alt_gain_per_m * (alt_seen_m - self.target_alt_m) \
            - self.climb_gain_per_mps * climb_seen_mps
        wanted = min(max(wanted, 0.0), 1.0)
        reach = self.stick_rate_per_s * dt_s
        self.stick += min(max(wanted - self.stick, -reach), reach)
        return self.stick
