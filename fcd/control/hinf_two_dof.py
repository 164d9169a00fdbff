"""Our tuned H-infinity design per mode: the two-degree-of-freedom signal-based problem, in the common form.

``design='tuned'``, :class:`~fcd.control.weights.TwoDofHinfWeights`; the thesis's
mixed-sensitivity design it departs from is :mod:`fcd.control.hinf_mixed_sensitivity`
(its steps 1-6 are referred to below), the tools both use :mod:`fcd.control.hinf_synthesis`.

A two-degree-of-freedom, signal-based H-infinity problem (Skogestad & Postlethwaite,
*Multivariable Feedback Control*, 2nd ed., 2005, ch. 9, signal-based H-infinity
control), still one ``SB10AD`` synthesis per design, in the thesis's spirit:

* exogenous inputs w = [r; d; n]: the weighted outputs' references r; disturbances d
  at the plant's input, scaled by W_d (``disturbance_scale``: N, N m; in the GNSS
  modes also horizontal forces on x and y, ``wind_force_n``), which make the problem
  the "4-block" S / SG / KS / T_i one; measurement noise n, W_n = n_j s / (s + w_n)
  per output (high-pass: a constant error of y is a bias the loop cannot tell from
  the truth, and a flat W_n would bound gamma below by W_s(0) W_n(0));
* errors z = [W_s (M r - y); rho (M r - y); W_k u] with the thesis's W_s and W_k
  forms (eq. 4.28) and a reference model M per weighted output,
  M = (1 + kappa q s / w_m) / (1 + s / w_m)^q (kappa = 0: no overshoot; kappa = 1:
  no lag on a ramp);
* the controller measures [r; y + W_n n], so K = [K_r K_y]: the feedback K_y is
  shaped by d and n (disturbance rejection, integral action, noise, robustness) and
  the reference path K_r by M; in the GNSS modes also the Kalman filter's rates
  [y' + W_n' n'] and a weight on the input sensitivity ("Measured rates", below).

Why not the 1-DOF four-block problem (the same w, the controller measuring r - y):
it rejects input disturbances, but with the plant's double integrators and the
integral action the loop from r to e = r - y is of type 3, so the integral of e over
a step response is zero and the response must overshoot by as much area as it
lagged: 13-42 % on the althold z step in the linear loop, and a stiff loop there
also asks 13-36 N for a 1 m step.  Glover-McFarlane loop shaping, in its usual
one-degree-of-freedom form, shares that limit.  The steps:

T1. **Plant** (:func:`two_dof_plant`).  No regularization: with d entering where u
    does, the rank condition that the thesis's problem fails at omega = 0 holds
    (``regularization_eps`` 0; in the GNSS modes only with the horizontal-force
    channel, without which SB10AD still refuses it).
T2. **Gamma**: the smallest admissible gamma by geometric bisection on ``SB10AD``'s
    job 4 to :data:`~fcd.control.hinf_synthesis.GAMMA_RTOL` (``gamma_initial``); deterministic and about 15
    Riccati pairs; the rank conditions are tested first (:func:`~fcd.control.hinf_synthesis.synthesis_conditions`),
    so a failure the bisection sees is a gamma SB10AD does not admit.  (SLICOT's BLAS
    runs single-threaded meanwhile, in both problems' syntheses, see
    :func:`~fcd.control.hinf_synthesis.single_threaded_blas`: on a loaded two-core machine its threads made one
    30-state synthesis take 1.5 s instead of 10 ms.)
T3. **Normalization** as the thesis's step 3, backed off by :data:`TWO_DOF_BACKOFF`;
    ``gamma_normalized`` is evaluated independently (:func:`~fcd.control.hinf_synthesis.hinf_norm`).
T4. **Reduction**: the controller's modes slower than :data:`SLOW_MODE_RADS` (its
    integral action, poles near -w_s) are kept as they are; the HSV rule
    (``hsv_tolerance``) reduces the rest.  The slow modes' HSVs are 1e3-1e4 times
    the others', so the thesis's rule on the whole controller drops states that
    shape the response: in althold it keeps 14 of 32, and the z step then settles
    in 12 s with 7 % overshoot instead of 2.4 s and 0.9 %.  ``gamma_reduced`` is
    the reduced controller's norm (the loop is checked for stability as every
    design is; its margins are reported, step T6).
T5. **The common form** (:func:`_pack_two_dof`), with r = e + y.  The controller
    state starts at zero on a mode's entry, so a controller that read the absolute
    position would take the hover point for a step of the reference: flown, althold
    dived from 2 m to the ground.  For the outputs whose value at entry is arbitrary
    (:data:`RELATIVE_OUTPUTS`: x, y, z, psi) the absolute y is replaced by xi, with
    xi' = y' - lambda xi driven by the rate in x_hat (``rate_leak_rads``): a
    high-pass of y, which is how far the vehicle has moved since entry.  theta and
    phi are read as they are (zero at hover).  The price, measured: an overshoot
    tail of about (lag of M) * lambda after a step (0.9 % on the z step at
    lambda = 1e-2 rad/s, 0.1 % at 1e-3, 2.8 % and a 16 s tail at 3e-2), and a bias b
    of a rate estimate moves xi by b / lambda (the Kalman filter's -0.027 m/s on z'
    in althold-step leaves 2.4 cm).  Then Tustin.
T6. **Check**: stable loop on the discrete model, and the loop-at-a-time margins at
    each plant input (:func:`input_loop_margins`) are reported; the tuning that picked
    the weights (:mod:`fcd.control.tuning`) required them >= 0.5 on the nominal vehicle.

W_s's pole is 1e-3 rad/s, not the thesis's 2.2e-6 or 1e-4 rad/s: with W_s(0) =
1 / M_s near 1e6 the controllers SB10AD returns exceed the gamma it admits at low
frequency (0.053 against 0.047; 0.56 against 0.115).  The weights themselves come
from :func:`fcd.control.tuning.tune_hinf`.

Rate lead (GNSS modes).  The controller cannot tell a jump of the position estimate
from a step of the reference (both are a jump of e).  Reference models with full
lead (M = (1 + q s / w_m) / (1 + s / w_m)^q, no lag on a ramp) therefore answered
every estimate jump with the derivative kick meant for a reference: 4.5 rad of tilt
per metre in the linear loop, and with ``thesis-phone`` or ``gnss-module`` noise the
vehicle flipped within 0.12 s of entry, where the leash shows the controller 1 m of
the GNSS offset (with ideal sensors a 0.3 m reference offset on the true state flips
it as fast; the noisier filter settings alone, with exact sensors, do not: 0.036 m).
The lead now comes from the reference's own rate: x and y get third-order models
without lead (2 rad/s) and the controller follows r + tau r', tau = q / w_m = 1.5 s
(``rate_lead``, ``ControllerDesign.reference_lead_s``): on the square's ramps the
response is the full-lead one, while a step of r or of the estimate, which has no
rate, gets none (0.11 rad per metre, within the tuned LQI's 0.15).

Measured rates (GNSS modes).  The design above measured the outputs only.  With
0.7 rad of noise on theta and phi it closed the attitude loop mostly through x and
y and answered a 0.5 m/s jump of the velocity estimate with 0.65 rad of tilt (the
tuned LQI: 0.13 rad); the phone's GNSS fixes move the estimate by ~1 m and its
velocity by ~0.3 m/s at once, and with ``thesis-phone`` noise the vehicle lost
control at 10.6 s (tilt 5.6 rad).  Smaller theta and phi noise levels left a
modulus margin of 0.03-0.24 at tau_theta.  Two changes to the generalized plant
(:func:`two_dof_plant`) fix both:

* **The rates are measured** (``rate_noise_scale``): the controller also reads
  y' = C_r x_hat, the Kalman filter's estimates of x' y' z' psi' theta' phi' (as
  the LQI reads all of x_hat), with a flat W_n' per rate (a constant error of a rate
  estimate is rejected by the integral action, so it bounds nothing at DC).  The
  measurements become [r; y_m; y'_m] and K = [K_r K_y K_y'];
  :func:`_pack_two_dof` feeds K_y' from x_hat directly.  Small levels on theta,
  phi and their rates (0.05 rad, 0.05 rad/s) let the attitude loop be stiff;
  large ones on x' and y' (1 m/s) and 0.3 m on x and y keep the position and
  velocity feedback gentle.  A velocity estimate that jumps still reaches the
  controller mostly through the leaky integral xi of step T5, which it moves
  like a drift of the position; the x and y noise levels are what bound that.
* **The input sensitivity is weighted** (``input_sensitivity_weight``): with the
  attitude measured well, nothing in the problem kept the loop at each torque
  from becoming lightly damped (its crossover at 20-30 rad/s, where neither W_s
  nor W_k W_d is large; modulus margin 0.1, also at a 1 ms sample time, so not a
  discretization effect).  An error output z_i = w_i W_d^-1 (u + W_d d_u), the
  plant's whole input, makes d_u -> z_i equal to w_i W_d^-1 S_i W_d, whose
  diagonal entries are the loop-at-a-time sensitivities 1 / (1 + L_j) that
  :func:`input_loop_margins` measures, so |1 + L_j| >= w_i / gamma.  It also
  weights u from the other inputs by w_i / W_d, which costs gamma (1.2 -> 3.8
  with 0.3 on each torque and W_d = 0.1 N m; at 0.01 N m, 3.3, and on tau_psi
  too, 7.4); the thrust is left out (its margin is 0.56 without it).

Measured (linear loop; flown with the Kalman filter): modulus margins 0.56 / 0.78
/ 0.69 / 0.66 at T / tau_psi / tau_theta / tau_phi (before: 0.51 / 0.73 / 0.52 /
0.51), 0.13 rad per metre of position jump, 0.18 rad per 0.5 m/s of velocity jump
(:data:`fcd.control.tuning.MAX_TILT_PER_HALF_MPS_RAD` limits it to 0.2), and
gnss-square at 0.13 m with ideal sensors (before: 0.097 m), 4.5 m from the truth
and 1.1 m from the estimate with ``thesis-phone`` (tilt at most 0.24 rad), 1.6 m and
0.26 m with ``gnss-module``.  The full order stays 38 (W_n' and z_i are static);
the reduction keeps 31 states (4 of them slow), 35 with the rate integrators
(before: 30).  Stabilize and althold keep the outputs-only problem, whose margins
and tests already hold.
"""

from __future__ import annotations

import time
import warnings
from typing import NamedTuple

import control
import numpy as np
import slycot
from slycot.exceptions import SlycotError, SlycotResultWarning

from fcd.control import hinf_synthesis as synthesis
from fcd.control.design import ControllerDesign, DesignError, check_design, closed_loop_poles
from fcd.control.weights import TwoDofHinfWeights
from fcd.models.reduced import ModeModel

__all__ = ["RELATIVE_OUTPUTS", "SLOW_MODE_RADS", "TWO_DOF_BACKOFF", "two_dof_plant", "input_loop_margins",
           "two_dof_from_model"]

#: Outputs whose value at a mode's entry is arbitrary (where the vehicle is, where it
#: points): the two-degree-of-freedom controller sees them through e and the leaky
#: integral of their rates, never as absolute values (module docstring, step T5).
RELATIVE_OUTPUTS = ("x", "y", "z", "psi")
#: Controller modes slower than this [rad/s] (the integral action) are kept as they
#: are by the reduction of a two-degree-of-freedom design; the HSV rule reduces the rest.
SLOW_MODE_RADS = 1e-2
#: The two-degree-of-freedom re-synthesis's gamma above the optimum, relative: at 1e-2 the
#: central controller's norm sits on the bound within the solver's accuracy (1.00003).
TWO_DOF_BACKOFF = 5e-2
#: SB10AD's errors that mean "no admissible controller at this gamma": too small a gamma (6),
#: a Riccati equation without the stabilizing solution (7, 8), no stabilizing controller (12).
_NOT_ADMISSIBLE = (6, 7, 8, 12)


def _reference_model(omega: float, order: int, lead: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, C, D) of M = (1 + lead q s / omega) / (1 + s / omega)^q as a chain of q lags.

    With m_0 = r and m_i = omega / (s + omega) m_{i-1}, s m_q = omega (m_{q-1} - m_q), so
    M r = m_q + lead q (m_{q-1} - m_q).
    """
    a = -omega * np.eye(order) + omega * np.eye(order, k=-1)
    b = np.zeros((order, 1))
    b[0, 0] = omega
    c = np.zeros((1, order))
    c[0, -1] = 1.0 - lead * order
    d = 0.0
    if order > 1:
        c[0, -2] += lead * order
    else:
        d = lead * order
    return a, b, c, d


class _Layout(NamedTuple):
    """Sizes, and where each block starts in the generalized plant's state and exogenous input."""

    n_x: int  # plant states
    n_u: int  # controlled inputs
    n_y: int  # outputs
    n_d: int  # disturbances
    n_w: int  # weighted outputs
    n_v: int  # measured rates (0 or n_y)
    i_m: int  # state: the reference models
    i_s: int  # state: W_s
    i_k: int  # state: W_k
    i_n: int  # state: W_n
    n: int  # states
    i_r: int  # input: r
    i_d: int  # input: d
    i_e: int  # input: n
    i_v: int  # input: n_r
    n_in: int  # exogenous inputs


def _layout(n_x: int, n_u: int, n_y: int, n_d: int, n_w: int, n_v: int, n_m: int) -> _Layout:
    i_m, i_s, i_k, i_n = n_x, n_x + n_m, n_x + n_m + n_w, n_x + n_m + n_w + n_u
    i_r, i_d, i_e, i_v = 0, n_w, n_w + n_d, n_w + n_d + n_y
    return _Layout(n_x, n_u, n_y, n_d, n_w, n_v, i_m, i_s, i_k, i_n, i_n + n_y, i_r, i_d, i_e, i_v, i_v + n_v)


def _plant_dynamics(a, b, c, b_d, w: TwoDofHinfWeights, rows: list[int], models: list, lay: _Layout):
    """The state equations [A_p, B_w, B_u], and y_M - y_w as a row block over [state; w] (err_x, err_w)."""
    n_x, n_u, n_y, n_w, n, n_in = lay.n_x, lay.n_u, lay.n_y, lay.n_w, lay.n, lay.n_in
    i_s, i_k, i_n, i_r, i_d, i_e, i_v = lay.i_s, lay.i_k, lay.i_n, lay.i_r, lay.i_d, lay.i_e, lay.i_v
    a_p = np.zeros((n, n))
    b_w = np.zeros((n, n_in))
    b_u = np.zeros((n, n_u))
    a_p[:n_x, :n_x] = a
    b_u[:n_x] = b
    b_w[:n_x, i_d:i_e] = b_d
    err_x = np.zeros((n_w, n))
    err_w = np.zeros((n_w, n_in))
    err_x[:, :n_x] = -c[rows]
    k = lay.i_m
    for j, (am, bm, cm, dm) in enumerate(models):
        q = am.shape[0]
        a_p[k:k + q, k:k + q] = am
        b_w[k:k + q, i_r + j] = bm[:, 0]
        err_x[j, k:k + q] = cm[0]
        err_w[j, i_r + j] = dm
        k += q
    sens = w.sensitivity
    a_p[i_s:i_k] += err_x
    a_p[i_s:i_k, i_s:i_k] -= sens.ws_rads * np.eye(n_w)
    b_w[i_s:i_k] += err_w
    a_p[i_k:i_n, i_k:i_n] = -sens.ck * sens.wk_rads * np.eye(n_u)
    b_u[i_k:i_n] = np.eye(n_u)
    a_p[i_n:, i_n:] = -w.noise_corner_rads * np.eye(n_y)
    b_w[i_n:, i_e:i_v] = np.eye(n_y)
    return a_p, b_w, b_u, err_x, err_w


def _performance_outputs(w: TwoDofHinfWeights, err_x, err_w, lay: _Layout, scale: float, input_scale, input_weight):
    """[z_s; z_m; z_k; z_i] over [state; w; u], divided by ``scale``: (C_z, D_zw, D_zu)."""
    n_u, n_d, n_w, n, n_in, i_s, i_k, i_n, i_d = (lay.n_u, lay.n_d, lay.n_w, lay.n, lay.n_in, lay.i_s, lay.i_k,
                                                  lay.i_n, lay.i_d)
    sens = w.sensitivity
    wk_d = sens.ck / sens.mk
    wk_c = wk_d * (sens.wk_rads - sens.ck * sens.wk_rads)
    blocks_x = [np.hstack([np.zeros((n_w, i_s)), sens.ws_rads / sens.ms * np.eye(n_w), np.zeros((n_w, n - i_k))])]
    blocks_w = [np.zeros((n_w, n_in))]
    blocks_u = [np.zeros((n_w, n_u))]
    if w.matching_weight > 0:
        blocks_x.append(w.matching_weight * err_x)
        blocks_w.append(w.matching_weight * err_w)
        blocks_u.append(np.zeros((n_w, n_u)))
    zk_x = np.zeros((n_u, n))
    zk_x[:, i_k:i_n] = wk_c * np.eye(n_u)
    blocks_x.append(zk_x)
    blocks_w.append(np.zeros((n_u, n_in)))
    blocks_u.append(wk_d * np.eye(n_u))
    if input_weight is not None and np.any(input_weight > 0):
        # z_i = w_i W_d^-1 (u + W_d d_u): the plant's whole input, so that d_u -> z_i is w_i W_d^-1 S_i W_d
        if input_scale is None or len(input_scale) != n_u or n_d < n_u:
            raise ValueError("an input-sensitivity weight needs input_scale, the W_d of the first n_u disturbances")
        on = np.flatnonzero(input_weight > 0)
        inverse = input_weight / np.asarray(input_scale, dtype=float)
        blocks_x.append(np.zeros((on.size, n)))
        zi_w = np.zeros((n_u, n_in))
        zi_w[:, i_d:i_d + n_u] = np.diag(input_weight)
        blocks_w.append(zi_w[on])
        blocks_u.append(np.diag(inverse)[on])
    return tuple(np.vstack(bl) / scale for bl in (blocks_x, blocks_w, blocks_u))


def _measured_outputs(c, w: TwoDofHinfWeights, c_rate, lay: _Layout):
    """The controller's measurements [r; y + W_n n] (and [y'_m] with rates): their C rows and D_w."""
    n_x, n_y, n_w, n_v, n, n_in = lay.n_x, lay.n_y, lay.n_w, lay.n_v, lay.n, lay.n_in
    noise = np.diag(np.asarray(w.noise_scale, dtype=float))
    c_r = np.zeros((n_w, n))
    d_rw = np.zeros((n_w, n_in))
    d_rw[:, lay.i_r:lay.i_d] = np.eye(n_w)
    c_y = np.zeros((n_y, n))
    c_y[:, :n_x] = c
    c_y[:, lay.i_n:] = -w.noise_corner_rads * noise
    d_yw = np.zeros((n_y, n_in))
    d_yw[:, lay.i_e:lay.i_v] = noise
    c_m, d_mw = [c_r, c_y], [d_rw, d_yw]
    if n_v:
        c_v = np.zeros((n_v, n))
        c_v[:, :n_x] = c_rate
        d_vw = np.zeros((n_v, n_in))
        d_vw[:, lay.i_v:] = np.diag(np.asarray(w.rate_noise_scale, dtype=float))
        c_m.append(c_v)
        d_mw.append(d_vw)
    return c_m, np.vstack(d_mw)


def two_dof_plant(a: np.ndarray, b: np.ndarray, c: np.ndarray, weights: TwoDofHinfWeights,
                  weighted_rows: list[int] | tuple[int, ...], b_disturbance: np.ndarray,
                  scale: float = 1.0, c_rate: np.ndarray | None = None,
                  input_scale: np.ndarray | None = None, input_weight=None) -> control.StateSpace:
    """The generalized plant of the two-degree-of-freedom signal-based problem.

    Inputs [r (n_w); d (n_d); n (n_y); n_r (n_y, with rates); u (n_u)], outputs
    [z_s (n_w); z_m (n_w, when rho > 0); z_k (n_u); r (n_w); y_m (n_y); y'_m (n_y,
    with rates)] with

    * r the references of the ``weighted_rows`` of y, y_M = M r their reference models;
    * d the disturbances, entering the plant through ``b_disturbance`` (already scaled by W_d);
    * z_s = W_s (y_M - y_w), z_m = rho (y_M - y_w), z_k = W_k u, all divided by ``scale``;
    * y_m = y + W_n n, W_n = diag(noise_scale) s / (s + noise_corner_rads);
    * with ``weights.rate_noise_scale`` set, the measured rates
      y'_m = C_r x + diag(rate_noise_scale) n_r, ``c_rate`` (n_y, n_x) picking each
      output's rate from the plant's state (a flat W_n: a constant error of a rate
      estimate is rejected by the integral action, so it bounds nothing at DC);
    * the controller measuring [r; y_m] or [r; y_m; y'_m].

    State [x_G; x_M; x_Ws; x_Wk; x_Wn].

    Examples
    --------
    >>> import dataclasses
    >>> from fcd.control.weights import TUNED_HINF
    >>> from fcd.models.reduced import reduced_model
    >>> m = reduced_model("althold")
    >>> g = m.continuous
    >>> outputs_only = dataclasses.replace(TUNED_HINF["althold"], rate_noise_scale=None,
    ...                                    input_sensitivity_weight=None)
    >>> p = two_dof_plant(g.A, g.B, g.C, outputs_only, [0, 1, 2, 3], g.B)
    >>> p.ninputs, p.noutputs
    (16, 20)
    """
    a, b, c = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (a, b, c))
    b_d = np.atleast_2d(np.asarray(b_disturbance, dtype=float))
    w = weights
    n_x, n_u, n_y, n_d = a.shape[0], b.shape[1], c.shape[0], b_d.shape[1]
    rows = list(weighted_rows)
    n_w = len(rows)
    if len(w.reference_rads) != n_w or len(w.noise_scale) != n_y:
        raise ValueError(f"the weights have {len(w.reference_rads)} reference models and {len(w.noise_scale)} noise "
                         f"levels; the problem has {n_w} weighted outputs and {n_y} outputs")
    n_v = 0 if w.rate_noise_scale is None else n_y  # measured rates
    input_weight = None if input_weight is None else np.asarray(input_weight, dtype=float)
    if n_v and (c_rate is None or np.shape(c_rate) != (n_y, n_x)):
        raise ValueError(f"measured rates need c_rate of shape {(n_y, n_x)}, got "
                         f"{None if c_rate is None else np.shape(c_rate)}")
    models = [_reference_model(*spec) for spec in zip(w.reference_rads, w.reference_order, w.reference_lead)]
    lay = _layout(n_x, n_u, n_y, n_d, n_w, n_v, sum(m[0].shape[0] for m in models))
    a_p, b_w, b_u, err_x, err_w = _plant_dynamics(a, b, c, b_d, w, rows, models, lay)
    c_z, d_zw, d_zu = _performance_outputs(w, err_x, err_w, lay, scale, input_scale, input_weight)
    c_m, d_m = _measured_outputs(c, w, c_rate, lay)
    return control.ss(a_p, np.hstack([b_w, b_u]), np.vstack([c_z, *c_m]),
                      np.block([[d_zw, d_zu], [d_m, np.zeros((d_m.shape[0], n_u))]]))


def _admissible(plant: control.StateSpace, n_meas: int, n_con: int, gamma: float) -> bool:
    """Whether SB10AD designs a controller at ``gamma``; its other errors propagate."""
    try:
        synthesis.sb10ad(plant, n_meas, n_con, gamma, job=4)
        return True
    except SlycotError as exc:
        if getattr(exc, "info", None) in _NOT_ADMISSIBLE:
            return False
        raise


def _gamma_optimum(plant: control.StateSpace, n_meas: int, n_con: int, rtol: float = synthesis.GAMMA_RTOL) -> float:
    """The smallest admissible gamma within ``rtol`` (an admissible one), by geometric bisection.

    SB10AD's own bisection (job 1) runs a variable number of Riccati pairs down to an
    absolute tolerance; this one calls job 4 about 20 times and is deterministic.
    """
    high = 1.0
    while not _admissible(plant, n_meas, n_con, high):
        high *= 10.0
        if high > 1e8:
            raise SlycotError("no admissible gamma below 1e8", 12)
    low = high / 10.0
    while _admissible(plant, n_meas, n_con, low):
        high, low = low, low / 10.0
        if low < 1e-8:
            return high
    while high / low > 1.0 + rtol:
        middle = float(np.sqrt(low * high))
        if _admissible(plant, n_meas, n_con, middle):
            high = middle
        else:
            low = middle
    return high


def _split_truncate(k: control.StateSpace, order: int, slow_rads: float) -> control.StateSpace:
    """Balanced truncation of K's fast modes to a total ``order``; the slow ones are kept."""
    a, b, c = (np.asarray(m, dtype=float) for m in (k.A, k.B, k.C))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SlycotResultWarning)
        _, a_r, b_r, c_r, *_ = slycot.ab09md("C", "B", "N", a.shape[0], b.shape[1], c.shape[0], a, b, c,
                                             alpha=-slow_rads, nr=order, tol=0.0)
    return control.ss(a_r, b_r, c_r, k.D)


def _pack_two_dof(k: control.StateSpace, model: ModeModel, active: list[int], weighted: list[int],
                  relative: list[int], leak_rads: float, lead_s: np.ndarray | None = None,
                  c_rate: np.ndarray | None = None) -> ControllerDesign:
    """K(r_w, y[, y']) into the common form, in the mode's coordinates (module docstring, step T5).

    r_w = e_w + y_w; the absolute y of the relative outputs is replaced by xi, with
    xi' = y' - leak xi (y' the rate in x_hat), so the controller never sees where the
    vehicle is, only how far from the reference and how it has moved.  With
    ``c_rate`` (n_y, n_x) the controller's last n_y inputs are the rates C_r x_hat,
    read from x_hat as they are.
    """
    names, outputs = model.state_names, model.output_names
    n_x, n_y, n_w, n_r = model.n_states, len(outputs), len(weighted), len(relative)
    c = np.asarray(model.continuous.C, dtype=float)
    a_k, b_k, c_k, d_k = (np.asarray(m, dtype=float) for m in (k.A, k.B, k.C, k.D))
    n_k, n_u = a_k.shape[0], c_k.shape[0]
    pick = np.eye(n_y)[weighted]
    b_e, d_e = b_k[:, :n_w], d_k[:, :n_w]
    b_y = b_k[:, :n_w] @ pick + b_k[:, n_w:n_w + n_y]
    d_y = d_k[:, :n_w] @ pick + d_k[:, n_w:n_w + n_y]
    absolute = [j for j in range(n_y) if j not in relative]
    a_c = np.zeros((n_k + n_r, n_k + n_r))
    b_c = np.zeros((n_k + n_r, n_y + n_x))
    c_c = np.zeros((n_u, n_k + n_r))
    d_c = np.zeros((n_u, n_y + n_x))
    a_c[:n_k, :n_k] = a_k
    a_c[:n_k, n_k:] = b_y[:, relative]
    a_c[n_k:, n_k:] = -leak_rads * np.eye(n_r)
    b_c[:n_k, weighted] = b_e
    b_c[:n_k, n_y:] = b_y[:, absolute] @ c[absolute]
    c_c[:, :n_k] = c_k
    c_c[:, n_k:] = d_y[:, relative]
    d_c[:, weighted] = d_e
    d_c[:, n_y:] = d_y[:, absolute] @ c[absolute]
    if c_rate is not None:
        b_c[:n_k, n_y:] += b_k[:, n_w + n_y:] @ c_rate
        d_c[:, n_y:] += d_k[:, n_w + n_y:] @ c_rate
    for i, j in enumerate(relative):
        b_c[n_k + i, n_y + names.index("d" + outputs[j])] = 1.0
    k_d = control.c2d(control.ss(a_c, b_c, c_c, d_c), model.sample_time_s, method=synthesis.DISCRETIZATION)
    n_c = n_k + n_r
    c_full = np.zeros((model.continuous.ninputs, n_c))
    d_full = np.zeros((model.continuous.ninputs, n_y + n_x))
    c_full[active] = np.asarray(k_d.C, dtype=float)
    d_full[active] = np.asarray(k_d.D, dtype=float)
    return ControllerDesign(
        mode=model.mode, controller="hinf",
        a_c=np.asarray(k_d.A, dtype=float).reshape(n_c, n_c),
        b_c=np.asarray(k_d.B, dtype=float).reshape(n_c, n_y + n_x),
        c_c=c_full, d_c=d_full, sample_time_s=model.sample_time_s,
        state_names=names, output_names=outputs, reference_lead_s=lead_s,
    )


def _rate_lead_s(weights: TwoDofHinfWeights, model: ModeModel, weighted: list[int]) -> np.ndarray:
    """Per output, the reference lead tau = (1 - kappa) q / omega_m of the outputs that lead (else 0)."""
    lead = np.zeros(len(model.output_names))
    for i, j in enumerate(weighted):
        if weights.rate_lead is not None and weights.rate_lead[i]:
            lead[j] = (1.0 - weights.reference_lead[i]) * weights.reference_order[i] / weights.reference_rads[i]
    return lead


def input_loop_margins(design: ControllerDesign, model: ModeModel, points: int = 600) -> dict[str, list]:
    """Margins of the discrete loop broken at each plant input in turn, the others closed.

    For input j the loop gain L_j(e^{j w t_k}) is evaluated on a log grid from
    1e-3 rad/s to the Nyquist frequency.  Returned per input (inputs the model
    cannot move are skipped):

    * ``modulus_margin``: min |1 + L_j|, the distance of the Nyquist curve from -1;
      it guarantees the gain margins 1 / (1 +- m) and a phase margin 2 asin(m / 2);
    * ``gain_margin_db``: 20 log10(1 / (1 - m)), the guaranteed upward gain margin;
    * ``phase_margin_deg``: 180 deg - |arg L_j| at the gain crossings |L_j| = 1, the least.

    Examples
    --------
    >>> from fcd.control.lqi import design_lqi
    >>> from fcd.models.reduced import reduced_model
    >>> margins = input_loop_margins(design_lqi("althold"), reduced_model("althold"))
    >>> margins["inputs"], min(margins["modulus_margin"]) > 0.5
    (['T', 'tau_psi', 'tau_theta', 'tau_phi'], True)
    """
    a, b, c = (np.asarray(m, dtype=float) for m in (model.discrete.A, model.discrete.B, model.discrete.C))
    n_x, t_k = a.shape[0], model.sample_time_s
    v = np.vstack([-c, np.eye(n_x)])
    omega = np.logspace(-3.0, np.log10(np.pi / t_k), points)
    z = np.exp(1j * omega * t_k)
    result: dict[str, list] = {"inputs": [], "modulus_margin": [], "gain_margin_db": [], "phase_margin_deg": []}
    for j in range(b.shape[1]):
        if not np.any(b[:, j]):
            continue
        b_closed = b.copy()
        b_closed[:, j] = 0.0  # input j is driven by the test signal only
        a_l = np.block([[a + b_closed @ design.d_c @ v, b_closed @ design.c_c],
                        [design.b_c @ v, design.a_c]])
        b_l = np.vstack([b[:, [j]], np.zeros((design.order, 1))])
        c_l = -np.hstack([design.d_c[[j]] @ v, design.c_c[[j]]])
        eye = np.eye(a_l.shape[0])
        loop = np.array([(c_l @ np.linalg.solve(zi * eye - a_l, b_l))[0, 0] for zi in z])
        modulus = float(np.abs(1.0 + loop).min())
        gain = np.abs(loop)
        crossings = np.flatnonzero(np.diff(np.sign(gain - 1.0)) != 0)
        phase = [180.0 - abs(float(np.degrees(np.angle(loop[i])))) for i in crossings]
        result["inputs"].append(model.continuous.input_labels[j])
        result["modulus_margin"].append(modulus)
        result["gain_margin_db"].append(float(-20.0 * np.log10(1.0 - modulus)) if modulus < 1.0 else float("inf"))
        result["phase_margin_deg"].append(min(phase) if phase else float("inf"))
    return result


def _with_motor_lag(a: np.ndarray, b_u: np.ndarray, c: np.ndarray, b_disturbance: np.ndarray,
                    c_rate: np.ndarray | None, time_constant_s: float):
    """The synthesis model with a first-order lag of ``time_constant_s`` on each input (0: as it is).

    The state grows by the lagged inputs u_a, u_a' = (u - u_a) / tau, which drive the
    plant where u did; disturbances still enter the plant directly (a CG offset's
    torque does not pass through the motors) and nothing measures u_a.
    """
    if time_constant_s <= 0.0:
        return a, b_u, c, b_disturbance, c_rate
    n_x, n_u = b_u.shape
    a_lag = np.block([[a, b_u], [np.zeros((n_u, n_x)), -np.eye(n_u) / time_constant_s]])
    b_lag = np.vstack([np.zeros((n_x, n_u)), np.eye(n_u) / time_constant_s])
    pad = np.zeros((n_u, b_disturbance.shape[1]))
    widen = (lambda m: None if m is None else np.hstack([m, np.zeros((m.shape[0], n_u))]))
    return a_lag, b_lag, widen(c), np.vstack([b_disturbance, pad]), widen(c_rate)


def _outputs(model: ModeModel, weights: TwoDofHinfWeights, weighted_outputs: tuple[str, ...] | None, fail):
    """(weighted output names, their rows, the rows of RELATIVE_OUTPUTS), checked against the weights."""
    mode = model.mode
    weighted_names = tuple(weighted_outputs or synthesis.WEIGHTED_OUTPUTS.get(mode, model.output_names))
    unknown = [name for name in weighted_names if name not in model.output_names]
    if unknown:
        raise fail(f"cannot weight {', '.join(unknown)}: the outputs are {', '.join(model.output_names)}")
    weighted = [model.output_names.index(name) for name in weighted_names]
    relative = [j for j, name in enumerate(model.output_names) if name in RELATIVE_OUTPUTS]
    n_y = len(model.output_names)
    if len(weights.reference_rads) != len(weighted) or len(weights.noise_scale) != n_y:
        raise fail(f"the weights give {len(weights.reference_rads)} reference models and "
                   f"{len(weights.noise_scale)} noise levels; {mode} weights {len(weighted)} outputs of {n_y}")
    return weighted_names, weighted, relative


def _synthesis(plant: control.StateSpace, make_plant, n_meas: int, n_con: int, fail):
    """Steps T2-T3: the optimal gamma, then the central controller with the weights normalized.

    Returns (gamma_initial, the divisor, the normalized plant, the controller, its gamma).
    """
    with synthesis.single_threaded_blas():
        try:
            gamma_initial = _gamma_optimum(plant, n_meas, n_con)
        except SlycotError as exc:
            raise fail(f"two-degree-of-freedom synthesis failed: {synthesis.slycot_reason(exc)}") from exc
        divisor = gamma_initial * (1.0 + TWO_DOF_BACKOFF)
        plant_normalized, k_full, gamma_normalized = synthesis.normalized_synthesis(make_plant, divisor, n_meas, n_con,
                                                                                    fail)
    return gamma_initial, divisor, plant_normalized, k_full, gamma_normalized


def _disturbance_input(model: ModeModel, weights: TwoDofHinfWeights, b: np.ndarray, active: list[int], fail):
    """B_d: W_d at the active inputs, and in the GNSS modes the horizontal-force channel (``wind_force_n``)."""
    b_dist = b[:, active] @ np.diag([weights.disturbance_scale[j] for j in active])
    if weights.wind_force_n > 0:
        if not {"dx", "dy", "dz"} <= set(model.state_names):
            raise fail("a horizontal force channel needs the x and y states (GNSS modes)")
        inverse_mass = b[model.state_names.index("dz"), 0]
        wind = np.zeros((b.shape[0], 2))
        wind[model.state_names.index("dx"), 0] = wind[model.state_names.index("dy"), 1] = inverse_mass
        b_dist = np.hstack([b_dist, weights.wind_force_n * wind])
    return b_dist


def _rate_rows(model: ModeModel, weights: TwoDofHinfWeights, fail) -> np.ndarray | None:
    """C_r picking each output's rate from the state ("Measured rates"), or None without measured rates."""
    if weights.rate_noise_scale is None:
        return None
    missing = [name for name in model.output_names if "d" + name not in model.state_names]
    if missing:
        raise fail(f"measured rates need the rates of {', '.join(missing)} among the mode's states")
    return np.eye(model.n_states)[[model.state_names.index("d" + name) for name in model.output_names]]


def _reduced_two_dof(k_full: control.StateSpace, model: ModeModel, weights: TwoDofHinfWeights, active, weighted,
                     relative, lead_s, c_rate, fail):
    """Steps T4-T5: the slow modes kept, the HSV rule on the rest, raised one state at a time while unstable.

    Returns (design, the continuous reduced controller, the HSV rule's order, the HSVs, slow modes).
    """
    n_full = k_full.nstates
    with synthesis.single_threaded_blas():
        try:
            order_hsv, hsv, n_slow = synthesis.split_hankel(k_full, weights.hsv_tolerance, SLOW_MODE_RADS)
            for order in range(order_hsv, n_full + 1):
                k_reduced = k_full if order == n_full else _split_truncate(k_full, order, SLOW_MODE_RADS)
                design = _pack_two_dof(k_reduced, model, active, weighted, relative, weights.rate_leak_rads,
                                       lead_s, c_rate)
                if np.abs(closed_loop_poles(design, model)).max() < 1.0 - 1e-9:
                    break
        except (SlycotError, ValueError, np.linalg.LinAlgError) as exc:
            reason = synthesis.slycot_reason(exc)
            raise fail(f"order reduction of the {n_full}-state controller failed: {reason}") from exc
    return design, k_reduced, order_hsv, hsv, n_slow


def _report(model: ModeModel, weights: TwoDofHinfWeights, design: ControllerDesign, k_full: control.StateSpace,
            k_reduced: control.StateSpace, gammas: tuple, divisor: float, reduction: tuple, active, weighted_names,
            relative, lead_s, c_rate, input_weight, poles, started: float) -> dict:
    """What the design found (``ControllerDesign.report``), its input-loop margins included (step T6)."""
    mode, g = model.mode, model.continuous
    gamma_initial, gamma_normalized, gamma_reduced = gammas
    order_hsv, hsv, n_slow = reduction
    margins = input_loop_margins(design, model)
    return {
        "formulation": "two-degree-of-freedom signal-based (reference model, input disturbances, noise)",
        "gamma_initial": gamma_initial,
        "gamma_normalized": gamma_normalized,
        "gamma_reduced": gamma_reduced,
        "normalization_divisor": divisor,
        "backoff": TWO_DOF_BACKOFF,
        "gamma_rtol": synthesis.GAMMA_RTOL,
        "regularization_eps": 0.0,
        "full_order": k_full.nstates,
        "synthesis_reduced_order": k_reduced.nstates,
        "reduced_order": design.order,
        "rate_integrator_states": len(relative),
        "hsv_rule_order": order_hsv,
        "slow_modes_kept": n_slow,
        "unstable_controller_modes": int(np.sum(np.linalg.eigvals(np.asarray(k_full.A)).real >= 0.0)),
        "thesis_full_order": synthesis.THESIS_ORDERS.get(mode, (None, None))[0],
        "thesis_reduced_order": synthesis.THESIS_ORDERS.get(mode, (None, None))[1],
        "thesis_gamma_initial": synthesis.THESIS_GAMMAS.get(mode, (None, None))[0],
        "thesis_gamma_normalized": synthesis.THESIS_GAMMAS.get(mode, (None, None))[1],
        "hsv": hsv,
        "hsv_tolerance": weights.hsv_tolerance,
        "discretization": synthesis.DISCRETIZATION,
        "synthesis_inputs": [g.input_labels[j] for j in active],
        "weighted_outputs": list(weighted_names),
        "relative_outputs": [model.output_names[j] for j in relative],
        "rate_leak_rads": weights.rate_leak_rads,
        "reference_lead_s": lead_s.tolist(),
        "measured_rates": [] if c_rate is None else ["d" + name for name in model.output_names],
        "input_sensitivity_weight": input_weight,
        "input_modulus_margin": margins["modulus_margin"],
        "input_gain_margin_db": margins["gain_margin_db"],
        "input_phase_margin_deg": margins["phase_margin_deg"],
        "closed_loop_pole_max_abs": float(np.abs(poles).max()),
        "design_time_s": time.perf_counter() - started,
    }


def two_dof_from_model(model: ModeModel, weights: TwoDofHinfWeights,
                       weighted_outputs: tuple[str, ...] | None = None) -> ControllerDesign:
    """Design the tuned two-degree-of-freedom H-infinity controller (module docstring).

    Raises
    ------
    DesignError
        Weights that do not fit the mode; a problem SB10AD cannot pose
        (:func:`~fcd.control.hinf_synthesis.synthesis_conditions`); no admissible gamma below 1e8; a failed
        re-synthesis or order reduction; gamma >= 1 after normalization; an unstable loop.
    """
    started = time.perf_counter()
    mode = model.mode

    def fail(reason: str) -> DesignError:
        return DesignError(mode, "hinf", reason)

    weighted_names, weighted, relative = _outputs(model, weights, weighted_outputs, fail)
    g = model.continuous
    a, b, c = (np.asarray(m, dtype=float) for m in (g.A, g.B, g.C))
    n_y = c.shape[0]
    active = [j for j in range(b.shape[1]) if np.any(b[:, j])]  # stabilize: T has no effect
    b_dist = _disturbance_input(model, weights, b, active, fail)
    c_rate = _rate_rows(model, weights, fail)
    n_meas, n_con = len(weighted) + n_y * (1 if c_rate is None else 2), len(active)
    lead_s = _rate_lead_s(weights, model, weighted)
    if np.any(lead_s > 0) and not all("d" + model.output_names[j] in model.state_names
                                      for j in np.flatnonzero(lead_s)):
        raise fail("a rate lead needs the output's rate among the mode's states")

    input_scale = [weights.disturbance_scale[j] for j in active]
    input_weight = (None if weights.input_sensitivity_weight is None
                    else [weights.input_sensitivity_weight[j] for j in active])
    a, b_u, c, b_dist, c_synthesis = _with_motor_lag(a, b[:, active], c, b_dist, c_rate,
                                                     weights.motor_time_constant_s)

    def make_plant(scale: float = 1.0) -> control.StateSpace:
        return two_dof_plant(a, b_u, c, weights, weighted, b_dist, scale=scale, c_rate=c_synthesis,
                             input_scale=input_scale, input_weight=input_weight)

    plant = make_plant()
    unposable = synthesis.synthesis_conditions(plant, n_meas, n_con)
    if unposable:
        raise fail(f"SB10AD cannot pose the two-degree-of-freedom problem: {unposable}")
    gamma_initial, divisor, plant_normalized, k_full, gamma_normalized = _synthesis(plant, make_plant, n_meas,
                                                                                    n_con, fail)
    design, k_reduced, order_hsv, hsv, n_slow = _reduced_two_dof(k_full, model, weights, active, weighted, relative,
                                                                 lead_s, c_rate, fail)
    poles = check_design(design, model)
    gamma_reduced = (synthesis.hinf_norm(plant_normalized.lft(k_reduced)) if k_reduced is not k_full
                     else gamma_normalized)
    report = _report(model, weights, design, k_full, k_reduced, (gamma_initial, gamma_normalized, gamma_reduced),
                     divisor, (order_hsv, hsv, n_slow), active, weighted_names, relative, lead_s, c_rate,
                     input_weight, poles, started)
    return ControllerDesign(**{**design.__dict__, "report": report})
