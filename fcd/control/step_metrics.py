"""Step-response figures as the thesis reports them: 2 % settling time and overshoot.

A pure function of a response, so the tuning procedure (:mod:`fcd.control.tuning`)
and the scenarios flown in SITL (:mod:`sitl.scenarios.flights`) judge a step the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["StepMetrics", "step_metrics"]


@dataclass(frozen=True)
class StepMetrics:
    """Figures of one reference step.

    ``settling_s`` is the time from the step until the response last enters the
    +-2 % band around the new reference (relative to the step's size) and stays in
    it; None if it never settles in the window.  ``overshoot_pct`` is the largest
    excursion beyond the new reference in the step's direction, in % of the step.
    """

    start_s: float
    initial: float
    final: float
    settling_s: float | None
    overshoot_pct: float
    final_error: float


def step_metrics(t_s: np.ndarray, y: np.ndarray, start_s: float, end_s: float,
                 initial: float, final: float, band: float = 0.02) -> StepMetrics:
    """Measure the response ``y(t)`` to a step from ``initial`` to ``final`` at ``start_s``.

    Examples
    --------
    >>> t = np.linspace(0, 10, 1001)
    >>> y = 1 - np.exp(-t)
    >>> m = step_metrics(t, y, 0.0, 10.0, 0.0, 1.0)
    >>> round(m.settling_s, 2), float(m.overshoot_pct)
    (3.92, 0.0)
    """
    size = final - initial
    if size == 0.0:
        raise ValueError("a step needs different initial and final values")
    window = (t_s >= start_s) & (t_s <= end_s)
    tw, yw = t_s[window], y[window]
    if tw.size == 0:
        raise ValueError("no samples in the step's window")
    outside = np.abs(yw - final) > band * abs(size)
    if not outside.any():
        settling = 0.0
    elif outside[-1]:
        settling = None
    else:
        last_out = int(np.flatnonzero(outside)[-1])
        settling = float(tw[last_out + 1] - start_s)
    excursion = (yw - final) * math.copysign(1.0, size)
    overshoot = max(0.0, float(excursion.max()) / abs(size) * 100.0)
    return StepMetrics(start_s, initial, final, settling, overshoot, float(yw[-1] - final))
