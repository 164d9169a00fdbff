"""The runtime controller: one class runs any :class:`ControllerDesign`.

Per period: e = r + tau r' - y_hat (tau the design's reference lead, r' the
reference's rate; tau = 0 unless the design leads), v = [e; x_hat], du = C_c x_c + D_c v + F_c x_ref, then
x_c <- A_c x_c + B_c v, where x_ref is the reference state (the mode's states in
eq. 2.30 order; r is its outputs' entries).  The caller adds u_bar, compensates
the thrust and mixes.

Anti-windup
    Conditional integration: when the mixer reports that the previous output
    saturated, no error entry of v advances the state (they are taken as 0), so
    an LQI's integrals hold and do not wind up while the motors cannot deliver,
    and an H-infinity controller's states go on following the estimate: holding
    them all, as before, stopped its dynamics, and a vehicle whose motors touched
    their limits now and then (20 % heavier, uneven motors, 25-45 ms lags, a CG
    offset) saturated 20 to 60 s of a 60 s Alt Hold flight and lost control; it
    now saturates 0.2 to 0.7 s and flies.  A design may also carry an integration band
    (integral separation): an error entry larger than its band does not advance
    the state, so a large reference change is not integrated into an overshoot.
Bumpless transfer
    :meth:`LinearController.transfer` sets the new controller's state so that its
    first output equals the output of the controller it replaces (least squares
    through C_c), for a switch between LQI and H-infinity or between modes.
"""

from __future__ import annotations

import numpy as np

from fcd.control.design import ControllerDesign
from fcd.kernels import kernel

__all__ = ["LinearController", "leash_reference", "POSITION_LEASH_M"]

#: Largest position error a controller is shown [m] (:func:`leash_reference`).
POSITION_LEASH_M = 1.0
_POSITIONS = (0, 2, 4)


def leash_reference(reference: np.ndarray, estimate: np.ndarray, leash_m: float = POSITION_LEASH_M) -> np.ndarray:
    """Keep the position reference within ``leash_m`` of the estimate, per axis.

    Both are eq. 2.30 vectors.  A linear controller answers a position error in
    proportion; a reference jump, a mode entered far from its target or a GNSS
    fix that jumps by metres would otherwise ask for more tilt than the
    linearization (and the motors) allow.  As ArduPilot's position controller
    leashes its target, the reference is pulled towards the estimate so that the
    controller sees at most ``leash_m`` of position error on each axis.

    Examples
    --------
    >>> r = np.zeros(12); r[0] = 5.0
    >>> float(leash_reference(r, np.zeros(12))[0])
    1.0
    """
    out = reference.copy()
    for i in _POSITIONS:
        error = out[i] - estimate[i]
        if error > leash_m:
            out[i] = estimate[i] + leash_m
        elif error < -leash_m:
            out[i] = estimate[i] - leash_m
    return out


class LinearController:
    """Run a designed controller period by period.

    Parameters
    ----------
    design : ControllerDesign

    Examples
    --------
    >>> from fcd.control.lqi import design_lqi
    >>> ctl = LinearController(design_lqi("stabilize"))
    >>> du = ctl.step(np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(6))
    >>> du.shape
    (4,)
    """

    def __init__(self, design: ControllerDesign) -> None:
        self.design = design
        self.mode, self.kind = design.mode, design.controller
        self._a, self._b, self._c, self._d, self._f = design.a_c, design.b_c, design.c_c, design.d_c, design.f_c
        self.n_y = len(design.output_names)
        self.n_x = len(design.state_names)
        self._output_index = np.array([design.state_names.index(n) for n in design.output_names])
        self._yaw_output = design.output_names.index("psi") if "psi" in design.output_names else -1
        self._v = np.zeros(self.n_y + self.n_x)
        self._band = np.asarray(design.integration_band, dtype=float)
        self._lead = np.asarray(design.reference_lead_s, dtype=float)
        self._rate_index = np.array([design.state_names.index("d" + n) if "d" + n in design.state_names else -1
                                     for n in design.output_names], dtype=np.int64)
        self.state = np.zeros(design.order)
        self._next_state = np.zeros(design.order)
        self.saturated_periods = 0

    def reset(self) -> None:
        """Forget the controller's state (integrals and dynamics)."""
        self.state[:] = 0.0
        self.saturated_periods = 0

    def _run(self, reference: np.ndarray, estimate: np.ndarray, advance: bool, saturated: bool = False) -> np.ndarray:
        du = np.empty(4)
        _step(self._a, self._b, self._c, self._d, self._f, self._band, self._lead, self._rate_index,
              self._output_index, self._yaw_output,
              self.state, self._next_state, np.asarray(reference, dtype=float), np.asarray(estimate, dtype=float),
              self._v, du, advance, saturated)
        if advance:
            self.state, self._next_state = self._next_state, self.state
        return du

    def output(self, reference: np.ndarray, estimate: np.ndarray) -> np.ndarray:
        """du for this period without advancing the state."""
        return self._run(reference, estimate, False)

    def step(self, reference: np.ndarray, estimate: np.ndarray, saturated: bool = False) -> np.ndarray:
        """du = u - u_bar for this period, then advance the state (without the errors when ``saturated``).

        Parameters
        ----------
        reference : ndarray, shape (n_x,)
            The reference state, laid out as ``design.state_names``.
        estimate : ndarray, shape (n_x,)
            The mode's state estimate (``design.state_names``).
        saturated : bool
            Whether the mixer saturated the previous output.
        """
        if saturated:
            self.saturated_periods += 1
        return self._run(reference, estimate, True, saturated)

    def transfer(self, previous_du: np.ndarray, reference: np.ndarray, estimate: np.ndarray) -> None:
        """Initialise the state so that this period's output continues ``previous_du``."""
        if not self.state.size:
            return
        self.state[:] = 0.0
        free = self._run(reference, estimate, False)  # the output with a zero state
        target = np.asarray(previous_du, dtype=float) - free
        self.state, *_ = np.linalg.lstsq(self._c, target, rcond=None)
        self._next_state = np.zeros_like(self.state)


@kernel("void(f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], i8[::1], i8[::1], i8, "
        "f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], b1, b1)")
def _step(a, b, c, d, f, band, lead, rate_index, output_index, yaw_output, state, next_state, reference, estimate, v,
          du, advance, saturated):
    """One period of the common form, compiled: it runs every control period."""
    n_y = output_index.size
    n_x = estimate.size
    for i in range(n_y):
        e = reference[output_index[i]] - estimate[output_index[i]]
        if lead[i] != 0.0 and rate_index[i] >= 0:
            e += lead[i] * reference[rate_index[i]]  # follow r + tau r'
        if i == yaw_output:
            e = (e + np.pi) % (2.0 * np.pi) - np.pi  # heading error the short way round
        v[i] = e
    for j in range(n_x):
        v[n_y + j] = estimate[j]
    for r in range(du.size):
        acc = 0.0
        for k in range(state.size):
            acc += c[r, k] * state[k]
        for k in range(v.size):
            acc += d[r, k] * v[k]
        for k in range(n_x):
            acc += f[r, k] * reference[k]
        du[r] = acc
    if advance:
        for i in range(n_y):
            if saturated or abs(v[i]) >= band[i]:
                v[i] = 0.0  # integral separation; saturated: no error enters the state (anti-windup)
        for r in range(state.size):
            acc = 0.0
            for k in range(state.size):
                acc += a[r, k] * state[k]
            for k in range(v.size):
                acc += b[r, k] * v[k]
            next_state[r] = acc
