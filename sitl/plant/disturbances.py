"""Wind, periodic gusts and scripted pushes acting on the plant.

The thesis disturbs its simulations with periodic wind gusts (4.3.3) and manual
torque pushes (4.3.1); the altitude tests add a downward pull (4.3.2).  All of
them are forces in the ENU world frame [N] and torques in the thesis's input axes
(tau_psi, tau_theta, tau_phi) [N m], evaluated by the plant's kernel at every
integration step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fcd.errors import ParameterError

__all__ = ["Gusts", "Push", "Disturbances"]

Vector3 = tuple[float, float, float]


def _check_vector(name: str, value: Vector3) -> None:
    if len(value) != 3 or not all(math.isfinite(v) for v in value):
        raise ParameterError(name, value, "three finite numbers")


@dataclass(frozen=True)
class Gusts:
    """Periodic half-sine gusts: active for ``duration_s`` every ``period_s`` from ``start_s``
    until ``end_s`` (no gust starts at or after it).

    Parameters
    ----------
    peak_force_enu_n : tuple of float
        Force at the gust's peak, ENU [N].
    period_s : float
        Time between gust starts [s], > 0.
    duration_s : float
        Length of one gust [s], 0 < duration <= period.
    start_s : float
        Time of the first gust [s].
    end_s : float
        No gust starts at or after this time [s]; default never.
    """

    peak_force_enu_n: Vector3 = (0.0, 0.0, 0.0)
    period_s: float = 10.0
    duration_s: float = 1.0
    start_s: float = 0.0
    end_s: float = math.inf

    def __post_init__(self) -> None:
        _check_vector("gusts.peak_force_enu_n", self.peak_force_enu_n)
        if math.isnan(self.end_s) or self.end_s <= self.start_s:
            raise ParameterError("gusts.end_s", self.end_s, f"> start_s ({self.start_s} s)")
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ParameterError("gusts.period_s", self.period_s, "> 0 s")
        if not (math.isfinite(self.duration_s) and 0 < self.duration_s <= self.period_s):
            raise ParameterError("gusts.duration_s", self.duration_s, f"0 < duration_s <= period_s ({self.period_s} s)")
        if not math.isfinite(self.start_s):
            raise ParameterError("gusts.start_s", self.start_s, "a finite time in s")


@dataclass(frozen=True)
class Push:
    """A rectangular push: a constant force and torque held for ``duration_s`` from ``start_s``."""

    start_s: float
    duration_s: float
    force_enu_n: Vector3 = (0.0, 0.0, 0.0)
    torque_thesis_nm: Vector3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ParameterError("push.duration_s", self.duration_s, "> 0 s with a finite start")
        _check_vector("push.force_enu_n", self.force_enu_n)
        _check_vector("push.torque_thesis_nm", self.torque_thesis_nm)


@dataclass(frozen=True)
class Disturbances:
    """Everything that pushes the vehicle besides its motors and gravity."""

    steady_wind_force_enu_n: Vector3 = (0.0, 0.0, 0.0)
    gusts: Gusts | None = None
    pushes: tuple[Push, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        _check_vector("steady_wind_force_enu_n", self.steady_wind_force_enu_n)

    @property
    def quiet_until_s(self) -> float:
        """Until this time [s] nothing pushes: a flight with these disturbances and one with
        none are the same flight until then (``inf``: never pushes, 0: from the start).

        Examples
        --------
        >>> Disturbances(gusts=Gusts((1.0, 0.0, 0.0), start_s=8.0), pushes=(Push(20.0, 1.0, (0.0, 0.0, -2.0)),)).quiet_until_s
        8.0
        >>> Disturbances().quiet_until_s, Disturbances((0.5, 0.0, 0.0)).quiet_until_s
        (inf, 0.0)
        """
        if any(self.steady_wind_force_enu_n):
            return 0.0
        # A gust's half-sine is 0 at its start; a push acts from its start.
        starts = [p.start_s for p in self.pushes if any(p.force_enu_n) or any(p.torque_thesis_nm)]
        if self.gusts is not None and any(self.gusts.peak_force_enu_n):
            starts.append(self.gusts.start_s)
        return min(starts, default=math.inf)

    def pack(self) -> tuple[np.ndarray, np.ndarray]:
        """Arrays for the kernel: wind [steady(3), gust peak(3), start, period, duration, end], pushes (k, 8)."""
        g = self.gusts
        wind = np.zeros(10)
        wind[0:3] = self.steady_wind_force_enu_n
        if g is not None:
            wind[3:6] = g.peak_force_enu_n
            wind[6], wind[7], wind[8], wind[9] = g.start_s, g.period_s, g.duration_s, g.end_s
        else:
            wind[7], wind[8] = 1.0, 0.0
        pushes = np.zeros((max(len(self.pushes), 1), 8))
        if not self.pushes:
            pushes[0, 1] = -1.0  # an empty table: a push that never acts
        for i, p in enumerate(self.pushes):
            pushes[i] = (p.start_s, p.duration_s, *p.force_enu_n, *p.torque_thesis_nm)
        return wind, pushes
