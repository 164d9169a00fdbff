"""Jacobian linearization of the non-linear models about hover (thesis 2.3.1, eq. 2.42-2.47).

The Jacobians are taken numerically from the same compiled model the plant
integrates (:mod:`fcd.models.rigid_body`), in the thesis's state coordinates
(eq. 2.30), so the linear model the controllers use is provably the one of the
plant, and :func:`thesis_matrices` (eq. 2.47 typed in by hand) is the check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcd.models import rigid_body as rb
from fcd.models.state import STATE_NAMES
from fcd.models.vehicle import VehicleParameters

__all__ = ["STATE_NAMES", "INPUT_NAMES", "LinearModel", "linearize", "thesis_matrices", "hover_input"]

#: Eq. 2.24: the order of the inputs.
INPUT_NAMES = ("T", "tau_psi", "tau_theta", "tau_phi")


@dataclass(frozen=True)
class LinearModel:
    """x' = A x + B u about (x_bar, u_bar), thesis coordinates."""

    a: np.ndarray
    b: np.ndarray
    x_bar: np.ndarray
    u_bar: np.ndarray


def hover_input(vehicle: VehicleParameters) -> np.ndarray:
    """The equilibrium input u_bar = [m g, 0, 0, 0] (eq. 2.43)."""
    return np.array([vehicle.hover_thrust_n, 0.0, 0.0, 0.0])


def _thesis_rate(model: int, x: np.ndarray, u: np.ndarray, params: np.ndarray, step: float) -> np.ndarray:
    """dx/dt in thesis coordinates: the internal derivative mapped through the state conversion.

    The conversion's Jacobian is applied as a central directional difference of
    length ``step`` along the internal derivative, exact to O(step^2).
    """
    s = np.empty(12)
    rb.internal_from_thesis(model, x, s)
    ds = np.empty(12)
    zero3 = np.zeros(3)
    rb.derivative(model, s, u, params, zero3, zero3, ds)
    norm = float(np.linalg.norm(ds))
    if norm == 0.0:
        return np.zeros(12)
    direction = ds / norm
    plus, minus = np.empty(12), np.empty(12)
    rb.thesis_state(model, s + step * direction, plus)
    rb.thesis_state(model, s - step * direction, minus)
    return (plus - minus) * (norm / (2.0 * step))


def linearize(vehicle: VehicleParameters, model: str = "newton-euler",
              x_bar: np.ndarray | None = None, step: float = 1e-5) -> LinearModel:
    """Central-difference Jacobians A = df/dx, B = df/du at (x_bar, u_bar) (eq. 2.45-2.47).

    Parameters
    ----------
    vehicle : VehicleParameters
        Mass, gravity and inertias.
    model : {'newton-euler', 'euler-lagrange'}
        Which non-linear model to linearize.
    x_bar : array_like, optional
        Equilibrium state (eq. 2.42); default hover at the origin.  Only
        positions may be non-zero for a true equilibrium.
    step : float
        Finite-difference step, in the variables' own units.

    Examples
    --------
    >>> lin = linearize(VehicleParameters())
    >>> [round(float(v), 6) for v in (lin.a[1, 8], lin.a[3, 10], lin.b[5, 0])]
    [9.807, 9.807, 0.637755]
    """
    code = rb.MODEL_NAMES[model]
    params = rb.pack_params(vehicle.mass_kg, vehicle.gravity_mps2, *vehicle.inertia_diag_kgm2)
    xb = np.zeros(12) if x_bar is None else np.asarray(x_bar, dtype=float)
    ub = hover_input(vehicle)
    inner = 1e-6
    a = np.empty((12, 12))
    for j in range(12):
        dx = np.zeros(12)
        dx[j] = step
        a[:, j] = (_thesis_rate(code, xb + dx, ub, params, inner)
                   - _thesis_rate(code, xb - dx, ub, params, inner)) / (2.0 * step)
    b = np.empty((12, 4))
    for j in range(4):
        du = np.zeros(4)
        du[j] = step
        b[:, j] = (_thesis_rate(code, xb, ub + du, params, inner)
                   - _thesis_rate(code, xb, ub - du, params, inner)) / (2.0 * step)
    return LinearModel(a, b, xb, ub)


def thesis_matrices(vehicle: VehicleParameters) -> tuple[np.ndarray, np.ndarray]:
    """A and B exactly as printed in eq. 2.47, for checking :func:`linearize`."""
    g, m = vehicle.gravity_mps2, vehicle.mass_kg
    a = np.zeros((12, 12))
    for i in range(0, 12, 2):
        a[i, i + 1] = 1.0
    a[1, 8] = g
    a[3, 10] = g
    b = np.zeros((12, 4))
    b[5, 0] = 1.0 / m
    b[7, 1] = 1.0 / vehicle.jzz_kgm2
    b[9, 2] = 1.0 / vehicle.jyy_kgm2
    b[11, 3] = 1.0 / vehicle.jxx_kgm2
    return a, b
