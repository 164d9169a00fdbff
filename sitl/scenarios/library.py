"""The thesis's closed-loop scenarios (chapter 4), as data: initial state, references, disturbances.

=============== ========= ====================================================================
scenario        mode      what happens (times in s)
=============== ========= ====================================================================
stabilize-steps stabilize hover at 10 m, held by a simulated pilot on the throttle; steps of
                          0.3 rad on psi (5-15), 0.15 rad on theta (15-20) and phi (25-30),
                          each returned to 0; torque pushes of 0.05 N m for 0.2 s on psi
                          (35), theta (40) and phi (45)
                          (Fig. 4.4 / 4.7)
althold-step    althold   hover at 2 m; 1 m step at 10 s; a 5 N downward pull for 1 s at 40 s
                          (Fig. 4.8 / 4.11, 5.8)
gnss-square     gnss      hover at (0, 0, 2); from 5 s the reference goes round a 2 m square
                          at 0.5 m/s with a 2 s pause at each corner, three laps; a 2 N
                          half-sine gust of 1 s along +x every 12 s from 8 s to the
                          square's end
                          (Fig. 4.12-4.17, 5.11)
=============== ========= ====================================================================

Figures: the 2 % settling time and overshoot of each step (:mod:`fcd.control.step_metrics`);
for a disturbance, the recovery time: from its start until the deviation from an
identical run without that disturbance last exceeds the recovery band (0.01 rad
for attitude, 0.05 m for position), the worst over the scenario's disturbances.

Stabilize scenarios fly with a simulated pilot, not with the throttle fixed.
Stabilize has no altitude feedback: the pilot's throttle sets the thrust.  Held at
the nominal vehicle's hover, it measures the plant's weight instead of the attitude
loop (a vehicle 30 % lighter climbs past 1 km in 50 s, one 30 % heavier sinks to the
ground, where it rests level and no attitude step can be flown).  Judging attitude
alone would pass the first, a flight nobody flies, and could not measure the second;
and the thrust sets the motors' headroom, which the attitude loop needs.  So a pilot
holds the scenario's height with the throttle stick as a person would: with a reaction
delay, a bounded stick rate and a proportional-derivative habit
(:class:`sitl.scenarios.pilot.ThrottlePilot` gives the values and why).  The pilot touches
only the throttle; the attitude references are the scenario's.

A flight is judged on what its mode holds (:func:`sitl.scenarios.flights.judge`): it fails
if it tilts too far (lost control) or a position axis that its mode, or its pilot,
holds goes too far from home ("diverged"): the height in stabilize-steps and
althold-step, all three axes in gnss-square.  Stabilize and Alt Hold have no
horizontal control and the plant no drag, so a tilt transient leaves the vehicle
coasting for ever; that is reported as ``horizontal_drift_m``, not as a failure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fcd.control.references import GNSS_SQUARE, GNSS_SQUARE_DURATION_S, GNSS_SQUARE_END_S, square_reference
from fcd.models.linearization import STATE_NAMES
from sitl.plant.disturbances import Disturbances, Gusts, Push

__all__ = ["Step", "ScenarioSpec", "SCENARIO_SPECS"]


@dataclass(frozen=True)
class Step:
    """A reference step of ``variable`` from ``initial`` to ``final`` at ``start_s``, judged until ``end_s``."""

    variable: str
    start_s: float
    end_s: float
    initial: float
    final: float
    #: End of the window the step is judged in (default ``end_s``), e.g. before a later push.
    judge_until_s: float | None = None


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario: everything needed to fly and judge it."""

    name: str
    mode: str
    duration_s: float
    hover_m: tuple[float, float, float]
    steps: tuple[Step, ...]
    disturbances: Disturbances
    recovery_variables: tuple[str, ...]
    recovery_band: float
    #: Disturbance start times for the recovery figure.
    disturbance_starts_s: tuple[float, ...]
    #: Time after which the position error against the reference is averaged.
    track_from_s: float | None = None
    square: dict = field(default_factory=dict)

    def reference(self, t_s: float) -> np.ndarray:
        """The eq. 2.30 reference at ``t_s``."""
        r = np.zeros(12)
        r[0], r[2], r[4] = self.hover_m
        for step in self.steps:
            if step.start_s <= t_s < step.end_s:
                r[STATE_NAMES.index(step.variable)] = step.final
        if self.square:
            r[0], r[2], r[1], r[3] = square_reference(t_s, **self.square)
        return r


_GUST_STARTS = tuple(8.0 + 12.0 * k for k in range(int((GNSS_SQUARE_END_S - 8.0) // 12.0) + 1))
assert _GUST_STARTS[-1] + 12.0 > GNSS_SQUARE_END_S

SCENARIO_SPECS: dict[str, ScenarioSpec] = {
    "stabilize-steps": ScenarioSpec(
        name="stabilize-steps", mode="stabilize", duration_s=50.0, hover_m=(0.0, 0.0, 10.0),
        steps=(Step("psi", 5.0, 15.0, 0.0, 0.3), Step("theta", 15.0, 20.0, 0.0, 0.15),
               Step("phi", 25.0, 30.0, 0.0, 0.15)),
        disturbances=Disturbances(pushes=(
            Push(35.0, 0.2, torque_thesis_nm=(0.05, 0.0, 0.0)),
            Push(40.0, 0.2, torque_thesis_nm=(0.0, 0.05, 0.0)),
            Push(45.0, 0.2, torque_thesis_nm=(0.0, 0.0, 0.05)))),
        recovery_variables=("psi", "theta", "phi"), recovery_band=0.01,
        disturbance_starts_s=(35.0, 40.0, 45.0)),
    "althold-step": ScenarioSpec(
        name="althold-step", mode="althold", duration_s=60.0, hover_m=(0.0, 0.0, 2.0),
        steps=(Step("z", 10.0, 60.0, 2.0, 3.0, judge_until_s=40.0),),
        disturbances=Disturbances(pushes=(Push(40.0, 1.0, force_enu_n=(0.0, 0.0, -5.0)),)),
        recovery_variables=("z",), recovery_band=0.05, disturbance_starts_s=(40.0,)),
    "gnss-square": ScenarioSpec(
        name="gnss-square", mode="gnss", duration_s=GNSS_SQUARE_DURATION_S, hover_m=(0.0, 0.0, 2.0),
        steps=(),
        disturbances=Disturbances(gusts=Gusts(peak_force_enu_n=(2.0, 0.0, 0.0), period_s=12.0,
                                              duration_s=1.0, start_s=8.0, end_s=GNSS_SQUARE_END_S)),
        recovery_variables=("x", "y", "z"), recovery_band=0.05,
        disturbance_starts_s=_GUST_STARTS, track_from_s=GNSS_SQUARE["start_s"], square=GNSS_SQUARE),
}
