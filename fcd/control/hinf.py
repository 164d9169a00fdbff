"""H-infinity mixed-sensitivity design per mode (thesis 4.2.2, 4.3), in the common form.

The procedure is the thesis's, step by step, with the numerical fixes it needs
stated where they are made:

1. **Mixed sensitivity** (eq. 4.26-4.28).  The generalized plant of Fig. 4.3
   (:func:`mixed_sensitivity_plant`) has inputs [r; u] and outputs [z_s; z_k; v]
   with z_s = W_s (r - y), z_k = W_k u and the measurement v = r - y = e.  SLICOT's
   ``SB10AD`` (through slycot; the routine behind ``control.hinfsyn``) returns K
   closing u = K v, the lower fractional transformation, so with this plant
   u = K e is negative feedback of y, the thesis's K_H: du = K_H e with no sign
   change.  (``control.mixsyn``'s docstring says "u = -k*y", but its plant,
   ``control.augw``, measures v = r - y too.)  The plant is built here rather than
   with ``augw``, whose ``connect`` is deprecated, so that W_s can weight a subset
   of the outputs (GNSS, below).
2. **Regularization.**  Posed on the mode model as it is, every mode fails: the
   double integrators put every plant pole at s = 0, where the reference input
   cannot reach them, and ``SB10AD`` raises ``SlycotArithmeticError`` (info 2)
   "The matrix | A-j*omega*I B1 ; C2 D21 | had not full row rank in respect to the
   tolerance eps".  SLICOT tests that matrix at omega = 0 only, by the ratio of its
   extreme singular values against the LAPACK epsilon 1.1e-16.  For the synthesis
   only, the plant's A becomes A - eps I (poles at s = -eps).  The ratio grows as
   eps**2 for a double integrator and as eps**4 for the GNSS model's x-theta and
   y-phi chains, against the 5e4..3e5 rad/s of W_k's pole, so the smallest eps that
   passes is about 3e-6 rad/s in stabilize and althold and 5e-3 rad/s in the GNSS
   modes.  :data:`REGULARIZATION_EPS_RADS` takes 1e-4 and 1e-2: ratios 1.4e-13,
   3.5e-13 and 2.4e-15 (at 1e-5 and 3e-5 the althold controller the HSV rule
   reduces destabilizes the loop, and only the full order is stable).  From eps to
   10 eps, gamma_initial changes by 0 and 3e-8 (relative) in stabilize and althold,
   by 3e-4 in the GNSS modes.
   SB10AD's rank conditions (these two at omega = 0, D12 of full column rank and D21
   of full row rank) are tested by :func:`synthesis_conditions` before any synthesis,
   by the same ratios and tolerances, so that a problem they rule out is refused with
   the same reason on every machine, whatever path SLICOT's arithmetic takes.
   The controller keeps an internal model of the shifted plant, so the loop closed
   on the real plant has one slow pole near s = -eps per plant pole (|z| = 0.999998
   at 1e-4, 0.99991 at 1e-2); they are insensitive to mass and inertia (+-20 %,
   +-30 %) and carry a tail of about eps * 1 s in a step response (GNSS: 1.4 %
   after 10 s).  The delivered controller is always checked on the **unshifted**
   discrete model, and ``report`` gives gamma on the unshifted plant as well.
3. **Normalization and re-synthesis** (eq. 4.34).  The first synthesis bisects to
   the optimal gamma (``gamma_initial``, SB10AD's job 1).  The stable shifted plant
   bounds the optimum from above by what K = 0 achieves, ||W_s||_inf = |W_s(0)| =
   1 / M_s (S = I, K S = 0); a first gamma at that bound means no controller makes
   the weighted sensitivity smaller than doing nothing, in some direction, so the
   weighting is meaningless, and one above it is a bisection that did not find the
   optimum (job 1 returned 164080 with M_k = 1e-6 in althold): both are refused
   (:func:`check_weighting_bound`).  Dividing both weights by gamma only
   rescales the problem, so the normalized optimum is exactly 1, and the controller
   that attains an optimum is degenerate: one pole runs off to infinity as gamma
   approaches it (stabilize: 9e5 rad/s at 1e-6 above the optimum, 1e3 rad/s at 1e-3,
   99 rad/s at 1e-2).  The weights are therefore divided by
   gamma_initial * (1 + ``backoff``) and the second synthesis computes the central
   suboptimal controller at gamma = 1 (``SB10AD`` job 4); ``gamma_normalized`` is
   the norm that controller achieves with the normalized weights, evaluated
   independently of the solver (:func:`hinf_norm`).  The thesis's pairs
   (0.0150 -> 0.8542, 0.5976 -> 0.9939, 0.5976 -> 0.999) fit this: their products,
   0.01281, 0.5940 and 0.5970, are the optima its first syntheses overshot by 17 %,
   0.6 % and 0.1 %; ours are 0.01277, 0.6022 and 0.5930.
4. **Order reduction** by balanced truncation (4.2.2): Hankel singular values from
   SLICOT ``AB09MD`` (which splits off unstable modes, as ``control.balred`` does;
   ``control.hsvd``'s Gramian product loses the small ones here), then the trailing
   states go while the truncation error bound 2 * sum(dropped HSVs) stays within
   ``hsv_tolerance`` of the largest HSV (``control.balred``, 'truncate').  Should
   the truncated controller destabilize the discrete loop, states are put back one
   at a time (``report``: ``hsv_rule_order`` and ``reduced_order``).
5. **Discretization** of the reduced controller for the control period by Tustin
   (bilinear, :data:`DISCRETIZATION`): a stable controller stays stable and keeps
   its gain at DC.
6. **Check**: the loop with the mode's unshifted discrete model must have every pole
   strictly inside the unit circle (:func:`fcd.control.design.check_design`).

Two structural choices differ from a literal reading of the thesis:

* Stabilize: the thrust column of B is zero, so T cannot act; the synthesis uses the
  three torque inputs and the controller's T row is zero (the pilot commands
  thrust).  Synthesizing with the dead input also works but carries a W_k state for
  T whose HSV is zero, most likely the thesis's 13 -> 12; our full order is 12.
* GNSS modes: eq. 4.42 weights the sensitivity of all six outputs with four inputs.
  G is 6 x 4, so at every frequency some w has w^T G = 0, hence w^T S = w^T and
  ||W_s S||_inf >= |W_s(0)| = 1 / M_s = 1e4: no controller meets those weights.
  Any weighting whose outputs the inputs cannot move independently at DC (the row
  rank of W_s's rows of the shifted G(0) below their number: more weighted outputs
  than inputs, or x with theta, which x'' = g theta ties together) has that floor,
  and is refused before any synthesis; left to SLICOT, the first synthesis returned
  9998 on one machine and 9999.9997 on another, and the normalized one failed on the
  first and was accepted (gamma 0.9915) on the second.  W_s weights x, y, z and psi
  (:data:`WEIGHTED_OUTPUTS`), the outputs
  four inputs can hold at independent references; the full order is then
  12 + 4 + 4 = 20, the thesis's, and gamma_initial 0.5930 is near its 0.5976.  The
  LQI drops the same two integrals for the same reason (:mod:`fcd.control.weights`).

Known limits of the thesis's formulation (w = r only, weights on S and K S): the
optimal controller inverts the (shifted) plant, so constant input disturbances are
hardly rejected (linear loop, 0.01 N m on tau_theta: theta 4 rad off after 10 s in
stabilize, x 500 m off in the GNSS modes), and in the GNSS modes the controller
ignores the theta and phi errors (their columns of b_c and d_c are zero), since no
input of the generalized plant drives the plant's states; nothing bounds the
attitude there either (a 1 m x step tilts theta to 1.15 rad in the linear loop).
On the non-linear plant the thrust-curve fit of eq. 3.6 (about 1.3 % of the hover
thrust) is such a constant input disturbance: althold-step ends 2.8 m off.  These
designs stay as the thesis's reproduction (``design='thesis'``).

Our tuned design (``design='tuned'``, :class:`~fcd.control.weights.TwoDofHinfWeights`)
------------------------------------------------------------------------------------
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
    job 4 to :data:`GAMMA_RTOL` (``gamma_initial``); deterministic and about 15
    Riccati pairs; the rank conditions are tested first (:func:`synthesis_conditions`),
    so a failure the bisection sees is a gamma SB10AD does not admit.  (SLICOT's BLAS
    runs single-threaded meanwhile, in both problems' syntheses, see
    :func:`_single_threaded_blas`: on a loaded two-core machine its threads made one
    30-state synthesis take 1.5 s instead of 10 ms.)
T3. **Normalization** as the thesis's step 3, backed off by :data:`TWO_DOF_BACKOFF`;
    ``gamma_normalized`` is evaluated independently (:func:`hinf_norm`).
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

import contextlib
import ctypes
import functools
import time
import warnings
from pathlib import Path

import control
import numpy as np
import slycot
from scipy.optimize import minimize_scalar
from slycot.exceptions import SlycotError, SlycotResultWarning

from fcd.control.design import ControllerDesign, DesignError, check_design, closed_loop_poles
from fcd.control.weights import THESIS_HINF, HinfWeights, TwoDofHinfWeights
from fcd.models.reduced import SAMPLE_TIME_S, ModeModel, reduced_model
from fcd.models.vehicle import VehicleParameters

__all__ = [
    "REGULARIZATION_EPS_RADS", "BACKOFF", "HSV_TOLERANCE", "WEIGHTED_OUTPUTS", "THESIS_ORDERS",
    "THESIS_GAMMAS", "DISCRETIZATION", "RELATIVE_OUTPUTS", "SLOW_MODE_RADS", "GAMMA_RTOL", "TWO_DOF_BACKOFF",
    "mixed_sensitivity_plant", "two_dof_plant", "hinf_norm", "synthesis_conditions", "check_weighting_bound",
    "hinf_from_model", "two_dof_from_model", "input_loop_margins", "design_hinf",
]

#: Shift of the plant's poles for the synthesis, s = 0 -> s = -eps [rad/s], per mode (step 2).
REGULARIZATION_EPS_RADS: dict[str, float] = {"stabilize": 1e-4, "althold": 1e-4, "gnss": 1e-2}
#: The second synthesis's gamma above the optimum, relative (step 3).
BACKOFF = 1e-2
#: Balanced truncation keeps 2 * sum(dropped HSVs) <= HSV_TOLERANCE * max HSV (step 4).
HSV_TOLERANCE = 1e-2
#: How the reduced controller is discretized (``control.c2d`` method).
DISCRETIZATION = "tustin"
#: Outputs whose sensitivity W_s weights; GNSS: see the module docstring.
WEIGHTED_OUTPUTS: dict[str, tuple[str, ...]] = {
    "stabilize": ("psi", "theta", "phi"),
    "althold": ("z", "psi", "theta", "phi"),
    "gnss": ("x", "y", "z", "psi"),
}
#: Thesis 4.3: H-infinity controller order, full -> reduced.
THESIS_ORDERS: dict[str, tuple[int, int]] = {"stabilize": (13, 12), "althold": (16, 13), "gnss": (20, 16)}
#: Thesis 4.3: gamma of the first synthesis -> after normalization (eq. 4.33-4.34, 4.38, 4.42).
THESIS_GAMMAS: dict[str, tuple[float, float]] = {
    "stabilize": (0.0150, 0.8542), "althold": (0.5976, 0.9939), "gnss": (0.5976, 0.999)}

#: Outputs whose value at a mode's entry is arbitrary (where the vehicle is, where it
#: points): the two-degree-of-freedom controller sees them through e and the leaky
#: integral of their rates, never as absolute values (module docstring, "tuned").
RELATIVE_OUTPUTS = ("x", "y", "z", "psi")
#: Controller modes slower than this [rad/s] (the integral action) are kept as they
#: are by the reduction of a two-degree-of-freedom design; the HSV rule reduces the rest.
SLOW_MODE_RADS = 1e-2
# First gammas tried by the bisection; SB10AD halves from there to sqrt(machine eps)
# (absolute), so starting at 1e100, as control.hinfsyn does, costs ~360 Riccati pairs.
_GAMMA_STARTS = (1e2, 1e4, 1e6, 1e8)

#: Relative accuracy of the bisection for the optimal gamma of the two-degree-of-freedom problem;
#: also how close to the do-nothing bound 1 / M_s a first gamma may come (thesis's problem).
GAMMA_RTOL = 1e-3
#: SB10AD's tolerances for its rank conditions, on the ratio of a matrix's extreme singular
#: values: LAPACK's relative machine precision for [A B2; C1 D12] and [A B1; C2 D21] at omega = 0,
#: its square root for D12 and D21 (the routine's documentation, errors 1-4).
RANK_RTOL = float(np.finfo(float).eps) / 2.0
D_RANK_RTOL = float(np.sqrt(RANK_RTOL))
#: The two-degree-of-freedom re-synthesis's gamma above the optimum, relative: at 1e-2 the
#: central controller's norm sits on the bound within the solver's accuracy (1.00003).
TWO_DOF_BACKOFF = 5e-2


def mixed_sensitivity_plant(a: np.ndarray, b: np.ndarray, c: np.ndarray, weights: HinfWeights,
                            weighted_rows: list[int] | tuple[int, ...], scale: float = 1.0) -> control.StateSpace:
    """The generalized plant of Fig. 4.3 for G = (a, b, c, 0), weights divided by ``scale``.

    Inputs [r (n_y); u (n_u)], outputs [z_s (n_w); z_k (n_u); v (n_y)] with
    z_s = W_s (r - y) on the ``weighted_rows`` of y, z_k = W_k u, v = r - y.
    State [x_G; x_Ws; x_Wk], one first-order filter per channel (eq. 4.28):
    W_s = (w_s / M_s) / (s + w_s) and
    W_k = (c_k / M_k) (1 + (w_k - c_k w_k) / (s + c_k w_k)).

    Examples
    --------
    >>> m = reduced_model("stabilize")
    >>> p = mixed_sensitivity_plant(m.continuous.A, m.continuous.B[:, 1:], m.continuous.C,
    ...                             THESIS_HINF["stabilize"], [0, 1, 2])
    >>> p.nstates, p.ninputs, p.noutputs
    (12, 6, 9)
    """
    a, b, c = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (a, b, c))
    n_x, n_u, n_y = a.shape[0], b.shape[1], c.shape[0]
    pick = np.eye(n_y)[list(weighted_rows)]
    n_w = pick.shape[0]
    w = weights
    ws_c = w.ws_rads / w.ms / scale
    wk_a = -w.ck * w.wk_rads
    wk_d = w.ck / w.mk / scale
    wk_c = wk_d * (w.wk_rads - w.ck * w.wk_rads)
    n = n_x + n_w + n_u
    a_p = np.zeros((n, n))
    a_p[:n_x, :n_x] = a
    a_p[n_x:n_x + n_w, :n_x] = -pick @ c
    a_p[n_x:n_x + n_w, n_x:n_x + n_w] = -w.ws_rads * np.eye(n_w)
    a_p[n_x + n_w:, n_x + n_w:] = wk_a * np.eye(n_u)
    b_r = np.vstack([np.zeros((n_x, n_y)), pick, np.zeros((n_u, n_y))])
    b_u = np.vstack([b, np.zeros((n_w, n_u)), np.eye(n_u)])
    c_z = np.zeros((n_w + n_u, n))
    c_z[:n_w, n_x:n_x + n_w] = ws_c * np.eye(n_w)
    c_z[n_w:, n_x + n_w:] = wk_c * np.eye(n_u)
    d_zu = np.vstack([np.zeros((n_w, n_u)), wk_d * np.eye(n_u)])
    c_v = np.hstack([-c, np.zeros((n_y, n_w + n_u))])
    return control.ss(a_p, np.hstack([b_r, b_u]), np.vstack([c_z, c_v]),
                      np.block([[np.zeros((n_w + n_u, n_y)), d_zu], [np.eye(n_y), np.zeros((n_y, n_u))]]))


def hinf_norm(system: control.StateSpace, points_per_decade: int = 40) -> float:
    """H-infinity norm of a stable continuous system by a refined frequency sweep.

    The largest singular value is evaluated at DC, on a log grid spanning the system's
    pole magnitudes (plus the poles' own frequencies), and refined around the three
    highest grid peaks; ``inf`` if the system is not stable.  A sweep is a lower bound,
    made tight by the refinement.  SLICOT's ``AB13DD`` (``control.norm(.., 'inf')``)
    is not used: on these loops, whose poles span 1e-4 to 1e7 rad/s, it returned 0.715
    for a closed loop whose gain is 0.5930 at every frequency.
    """
    a, b, c, d = (np.asarray(m, dtype=float) for m in (system.A, system.B, system.C, system.D))
    if a.shape[0] == 0:
        return float(np.linalg.svd(d, compute_uv=False)[0])
    poles = np.linalg.eigvals(a)
    if np.any(poles.real >= 0):
        return float("inf")
    eye = np.eye(a.shape[0])

    def gain(omega: float) -> float:
        return float(np.linalg.svd(c @ np.linalg.solve(1j * omega * eye - a, b) + d, compute_uv=False)[0])

    mags = np.abs(poles)
    lo, hi = np.log10(mags.min()) - 2, np.log10(mags.max()) + 2
    grid = np.unique(np.concatenate([np.logspace(lo, hi, int((hi - lo) * points_per_decade) + 1),
                                     np.abs(poles.imag[poles.imag > 0]), mags]))
    values = np.array([gain(w) for w in grid])
    best = max(gain(0.0), float(values.max()))
    for i in np.argsort(values)[-3:]:
        left, right = np.log10(grid[max(i - 1, 0)]), np.log10(grid[min(i + 1, len(grid) - 1)])
        if right > left:
            found = minimize_scalar(lambda x: -gain(10.0 ** x), bounds=(left, right), method="bounded",
                                    options={"xatol": 1e-6})
            best = max(best, -float(found.fun))
    return best


def _sb10ad(plant: control.StateSpace, n_meas: int, n_con: int, gamma: float, job: int):
    """SB10AD on ``plant``: (gamma, K); job 1 bisects down from ``gamma``, job 4 designs at it."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
    out = slycot.sb10ad(a.shape[0], b.shape[1], c.shape[0], n_con, n_meas, gamma, a, b, c, d, job=job)
    return float(out[0]), control.ss(out[1], out[2], out[3], out[4])


def _reason(exc: Exception) -> str:
    return " ".join(str(exc).replace("::", " ").split())


def synthesis_conditions(plant: control.StateSpace, n_meas: int, n_con: int) -> str | None:
    """Why SB10AD cannot pose ``plant``, or ``None``: its rank conditions, tested as it tests them.

    With inputs [w; u] (the last ``n_con`` are u) and outputs [z; v] (the last
    ``n_meas`` are v), SB10AD requires D12 (z from u) of full column rank and D21
    (v from w) of full row rank, to :data:`D_RANK_RTOL`, and the matrices
    [A B2; C1 D12] of full column rank and [A B1; C2 D21] of full row rank at
    omega = 0, to :data:`RANK_RTOL`, each judged by the ratio of the matrix's
    smallest relevant singular value to its largest (SLICOT ``SB10PD``, errors 1-4).

    Examples
    --------
    >>> m = reduced_model("stabilize")
    >>> a, b, c = m.continuous.A, m.continuous.B[:, 1:], m.continuous.C
    >>> unshifted = mixed_sensitivity_plant(a, b, c, THESIS_HINF["stabilize"], [0, 1, 2])
    >>> synthesis_conditions(unshifted, 3, 3).split(":")[0]
    '[A B1; C2 D21] at omega = 0 has not full row rank'
    >>> shifted = mixed_sensitivity_plant(a - 1e-4 * np.eye(6), b, c, THESIS_HINF["stabilize"], [0, 1, 2])
    >>> synthesis_conditions(shifted, 3, 3) is None
    True
    """
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (plant.A, plant.B, plant.C, plant.D))
    n_w, n_z = b.shape[1] - n_con, c.shape[0] - n_meas
    b_w, b_u, c_z, c_v = b[:, :n_w], b[:, n_w:], c[:n_z], c[n_z:]
    d_zu, d_vw = d[:n_z, n_w:], d[n_z:, :n_w]
    tests = (("D12", d_zu, "column", D_RANK_RTOL), ("D21", d_vw, "row", D_RANK_RTOL),
             ("[A B2; C1 D12] at omega = 0", np.block([[a, b_u], [c_z, d_zu]]), "column", RANK_RTOL),
             ("[A B1; C2 D21] at omega = 0", np.block([[a, b_w], [c_v, d_vw]]), "row", RANK_RTOL))
    for name, matrix, kind, tolerance in tests:
        needed = matrix.shape[1] if kind == "column" else matrix.shape[0]
        values = np.linalg.svd(matrix, compute_uv=False) if matrix.size else np.zeros(0)
        ratio = (float(values[needed - 1] / values[0]) if len(values) >= needed and values[0] > 0.0 else 0.0)
        if ratio <= tolerance:
            return f"{name} has not full {kind} rank: singular value ratio {ratio:.2g} <= {tolerance:.2g}"
    return None


def check_weighting_bound(mode: str, gamma_initial: float, weights: HinfWeights) -> None:
    """Refuse a first gamma that no controller improves on: at the bound 1 / M_s (step 3).

    On the shifted (stable) plant K = 0 achieves ||[W_s S; W_k K S]||_inf = 1 / M_s,
    so the optimum is at most that; within :data:`GAMMA_RTOL` of it, or above it (a
    synthesis that did not find the optimum), the weighting is meaningless.

    Raises
    ------
    DesignError
        Naming ``mode``, 'hinf', the gamma and the bound.

    Examples
    --------
    >>> check_weighting_bound("gnss", 0.5930, THESIS_HINF["gnss"])
    >>> check_weighting_bound("gnss", 9999.9997, THESIS_HINF["gnss"])
    Traceback (most recent call last):
    ...
    fcd.control.design.DesignError: hinf design for gnss failed: gamma_initial = 9999.9997 is at the bound 1 / M_s = 10000 that K = 0 attains: no controller reduces the weighted sensitivity, the weighting is meaningless
    """
    bound = 1.0 / weights.ms
    if gamma_initial >= (1.0 - GAMMA_RTOL) * bound:
        where = "at" if gamma_initial <= (1.0 + GAMMA_RTOL) * bound else "above"
        raise DesignError(mode, "hinf", f"gamma_initial = {gamma_initial:.8g} is {where} the bound 1 / M_s = "
                                        f"{bound:.6g} that K = 0 attains: no controller reduces the weighted "
                                        "sensitivity, the weighting is meaningless")


def _dc_rank(a: np.ndarray, b: np.ndarray, c: np.ndarray, rows: list[int]) -> int | None:
    """Row rank of G(0)'s ``rows`` (each scaled to unit length; numpy's default tolerance).

    ``None`` when A is singular (G(0) does not exist; the rank conditions refuse those).
    """
    try:
        dc = c[rows] @ np.linalg.solve(-a, b)
    except np.linalg.LinAlgError:
        return None
    norms = np.linalg.norm(dc, axis=1, keepdims=True)
    return int(np.linalg.matrix_rank(dc / np.where(norms > 0.0, norms, 1.0)))


def _normalized_synthesis(make_plant, divisor: float, n_meas: int, n_con: int, fail):
    """Eq. 4.34: the weights divided by ``divisor``, the central controller at gamma = 1, checked.

    Returns the normalized plant, the controller and the norm the controller achieves on it.
    """
    plant = make_plant(divisor)
    try:
        _, controller = _sb10ad(plant, n_meas, n_con, 1.0, job=4)
    except SlycotError as exc:
        raise fail(f"re-synthesis with the weights normalized by {divisor:.6g} failed: {_reason(exc)}") from exc
    gamma = hinf_norm(plant.lft(controller))
    if not gamma < 1.0:
        raise fail(f"gamma = {gamma:.6g} >= 1 after normalizing the weights by {divisor:.6g}")
    return plant, controller, gamma


def _hankel_order(k: control.StateSpace, tolerance: float) -> tuple[int, list[float], int]:
    """The HSV rule's order for K: (order, HSVs of the stable part, unstable modes)."""
    return _split_hankel(k, tolerance, 0.0)


def _truncate(k: control.StateSpace, order: int) -> control.StateSpace:
    """Balanced truncation to ``order`` (fewer if K has fewer minimal states; SLICOT then warns)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SlycotResultWarning)
        return control.balred(k, order, method="truncate")


def _pack(k: control.StateSpace, model: ModeModel, active: list[int]) -> ControllerDesign:
    """Discretize K (inputs e over the active inputs) into the common form, zeros elsewhere."""
    n_x, n_y, n_u = model.n_states, len(model.output_names), model.continuous.ninputs
    k_d = control.c2d(k, model.sample_time_s, method=DISCRETIZATION)
    n_c = k_d.nstates
    c_c = np.zeros((n_u, n_c))
    d_c = np.zeros((n_u, n_y + n_x))
    c_c[active] = np.asarray(k_d.C, dtype=float)
    d_c[active, :n_y] = np.asarray(k_d.D, dtype=float)
    return ControllerDesign(
        mode=model.mode, controller="hinf",
        a_c=np.asarray(k_d.A, dtype=float).reshape(n_c, n_c),
        b_c=np.hstack([np.asarray(k_d.B, dtype=float).reshape(n_c, n_y), np.zeros((n_c, n_x))]),
        c_c=c_c, d_c=d_c, sample_time_s=model.sample_time_s,
        state_names=model.state_names, output_names=model.output_names,
    )


def hinf_from_model(model: ModeModel, weights: HinfWeights | TwoDofHinfWeights,
                    regularization: float | None = None, reduce: bool = True,
                    backoff: float = BACKOFF, hsv_tolerance: float = HSV_TOLERANCE,
                    weighted_outputs: tuple[str, ...] | None = None) -> ControllerDesign:
    """Design the H-infinity controller for an already built mode model (module docstring).

    :class:`TwoDofHinfWeights` go to :func:`two_dof_from_model` (the other arguments
    belong to the thesis's problem and are ignored).

    Raises
    ------
    DesignError
        Unknown weighted outputs or arguments out of range; a problem SB10AD cannot
        pose (:func:`synthesis_conditions`); weighted outputs the inputs cannot move
        independently at DC, or a first gamma at the bound 1 / M_s
        (:func:`check_weighting_bound`); no admissible gamma below 1e8; a failed
        re-synthesis or order reduction; gamma >= 1 after normalization; an unstable loop.
    """
    if isinstance(weights, TwoDofHinfWeights):
        return two_dof_from_model(model, weights, weighted_outputs)
    started = time.perf_counter()
    mode = model.mode

    def fail(reason: str) -> DesignError:
        return DesignError(mode, "hinf", reason)

    weighted = tuple(weighted_outputs or WEIGHTED_OUTPUTS.get(mode, model.output_names))
    if regularization is None:
        regularization = REGULARIZATION_EPS_RADS.get(mode, max(REGULARIZATION_EPS_RADS.values()))
    unknown = [name for name in weighted if name not in model.output_names]
    if unknown:
        raise fail(f"cannot weight {', '.join(unknown)}: the outputs are {', '.join(model.output_names)}")
    if not (regularization >= 0 and backoff > 0 and hsv_tolerance >= 0):
        raise fail(f"need regularization >= 0, backoff > 0, hsv_tolerance >= 0; got "
                   f"{regularization}, {backoff}, {hsv_tolerance}")
    rows = [model.output_names.index(name) for name in weighted]
    g = model.continuous
    a, b, c = (np.asarray(m, dtype=float) for m in (g.A, g.B, g.C))
    n_x, n_y, n_u = a.shape[0], c.shape[0], b.shape[1]
    active = [j for j in range(n_u) if np.any(b[:, j])]  # stabilize: T has no effect
    a_shifted = a - regularization * np.eye(n_x)

    plant = mixed_sensitivity_plant(a_shifted, b[:, active], c, weights, rows)
    unposable = synthesis_conditions(plant, n_y, len(active))
    if unposable:
        raise fail(f"SB10AD cannot pose the problem with eps = {regularization:g} rad/s: {unposable}")
    reachable = _dc_rank(a_shifted, b[:, active], c, rows)
    if reachable is not None and reachable < len(rows):
        raise fail(f"W_s weights {len(rows)} outputs ({', '.join(weighted)}) and at DC the inputs move only "
                   f"{reachable} independent combinations of them, so ||W_s S||_inf >= |W_s(0)| = 1 / M_s = "
                   f"{1.0 / weights.ms:.6g} for every controller, which K = 0 attains: the weighting is meaningless")
    with _single_threaded_blas():
        for start in _GAMMA_STARTS:
            try:
                gamma_initial, _ = _sb10ad(plant, n_y, len(active), start, job=1)
                break
            except SlycotError as exc:
                if getattr(exc, "info", None) != 12 or start == _GAMMA_STARTS[-1]:  # 12: none admissible
                    raise fail(f"synthesis with eps = {regularization:g} rad/s failed: {_reason(exc)}") from exc
        check_weighting_bound(mode, gamma_initial, weights)
        divisor = gamma_initial * (1.0 + backoff)
        _, k_full, gamma_normalized = _normalized_synthesis(
            lambda scale: mixed_sensitivity_plant(a_shifted, b[:, active], c, weights, rows, scale=scale),
            divisor, n_y, len(active), fail)

        n_full = k_full.nstates
        try:
            order_hsv, hsv, n_unstable = _hankel_order(k_full, hsv_tolerance) if reduce else (n_full, [], 0)
            # The HSV rule's order, raised one state at a time if truncation destabilized the loop.
            for order in range(order_hsv, n_full + 1):
                k_reduced = k_full if order == n_full else _truncate(k_full, order)
                design = _pack(k_reduced, model, active)
                if np.abs(closed_loop_poles(design, model)).max() < 1.0 - 1e-9:
                    break
        except (SlycotError, ValueError, np.linalg.LinAlgError) as exc:
            raise fail(f"order reduction of the {n_full}-state controller failed: {_reason(exc)}") from exc
    poles = check_design(design, model)
    plant_unshifted = mixed_sensitivity_plant(a, b[:, active], c, weights, rows, scale=divisor)
    gamma_unshifted_full = hinf_norm(plant_unshifted.lft(k_full))
    gamma_unshifted_reduced = (hinf_norm(plant_unshifted.lft(k_reduced)) if k_reduced is not k_full
                               else gamma_unshifted_full)
    thesis_full, thesis_reduced = THESIS_ORDERS.get(mode, (None, None))
    thesis_g1, thesis_g2 = THESIS_GAMMAS.get(mode, (None, None))
    report = {
        "gamma_initial": gamma_initial,
        "gamma_normalized": gamma_normalized,
        "gamma_unshifted_full": gamma_unshifted_full,
        "gamma_unshifted_reduced": gamma_unshifted_reduced,
        "normalization_divisor": divisor,
        "backoff": backoff,
        "regularization_eps": regularization,
        "full_order": n_full,
        "reduced_order": design.order,
        "hsv_rule_order": order_hsv,
        "unstable_controller_modes": n_unstable,
        "thesis_full_order": thesis_full,
        "thesis_reduced_order": thesis_reduced,
        "thesis_gamma_initial": thesis_g1,
        "thesis_gamma_normalized": thesis_g2,
        "hsv": hsv,
        "hsv_tolerance": hsv_tolerance if reduce else None,
        "discretization": DISCRETIZATION,
        "synthesis_inputs": [model.continuous.input_labels[j] for j in active],
        "weighted_outputs": list(weighted),
        "closed_loop_pole_max_abs": float(np.abs(poles).max()),
        "design_time_s": time.perf_counter() - started,
    }
    return ControllerDesign(**{**design.__dict__, "report": report})



# --- the tuned, two-degree-of-freedom problem (module docstring, "Our tuned design") -----------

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
    n_m = sum(m[0].shape[0] for m in models)
    i_m, i_s, i_k, i_n = n_x, n_x + n_m, n_x + n_m + n_w, n_x + n_m + n_w + n_u
    n = i_n + n_y
    i_r, i_d, i_e, i_v = 0, n_w, n_w + n_d, n_w + n_d + n_y
    n_in = i_v + n_v
    a_p = np.zeros((n, n))
    b_w = np.zeros((n, n_in))
    b_u = np.zeros((n, n_u))
    a_p[:n_x, :n_x] = a
    b_u[:n_x] = b
    b_w[:n_x, i_d:i_e] = b_d
    # y_M - y_w as a row block over [state; w]
    err_x = np.zeros((n_w, n))
    err_w = np.zeros((n_w, n_in))
    err_x[:, :n_x] = -c[rows]
    k = i_m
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
    wk_a = -sens.ck * sens.wk_rads
    wk_d = sens.ck / sens.mk
    wk_c = wk_d * (sens.wk_rads - sens.ck * sens.wk_rads)
    a_p[i_k:i_n, i_k:i_n] = wk_a * np.eye(n_u)
    b_u[i_k:i_n] = np.eye(n_u)
    corner = w.noise_corner_rads
    a_p[i_n:, i_n:] = -corner * np.eye(n_y)
    b_w[i_n:, i_e:i_v] = np.eye(n_y)
    noise = np.diag(np.asarray(w.noise_scale, dtype=float))
    # performance outputs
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
    c_z, d_zw, d_zu = (np.vstack(bl) / scale for bl in (blocks_x, blocks_w, blocks_u))
    # measurements [r; y + W_n n]
    c_r = np.zeros((n_w, n))
    d_rw = np.zeros((n_w, n_in))
    d_rw[:, i_r:i_d] = np.eye(n_w)
    c_y = np.zeros((n_y, n))
    c_y[:, :n_x] = c
    c_y[:, i_n:] = -corner * noise
    d_yw = np.zeros((n_y, n_in))
    d_yw[:, i_e:i_v] = noise
    c_m, d_mw = [c_r, c_y], [d_rw, d_yw]
    if n_v:
        c_v = np.zeros((n_v, n))
        c_v[:, :n_x] = c_rate
        d_vw = np.zeros((n_v, n_in))
        d_vw[:, i_v:] = np.diag(np.asarray(w.rate_noise_scale, dtype=float))
        c_m.append(c_v)
        d_mw.append(d_vw)
    d_m = np.vstack(d_mw)
    return control.ss(a_p, np.hstack([b_w, b_u]), np.vstack([c_z, *c_m]),
                      np.block([[d_zw, d_zu], [d_m, np.zeros((d_m.shape[0], n_u))]]))


@functools.lru_cache(maxsize=1)
def _slycot_blas():
    """The OpenBLAS that slycot's wheel bundles (``None`` where there is none to find)."""
    folder = Path(slycot.__file__).resolve().parent.parent / "slycot.libs"
    for path in sorted(folder.glob("libscipy_openblas*")):
        try:
            library = ctypes.CDLL(str(path))
        except OSError:
            continue
        if hasattr(library, "scipy_openblas_set_num_threads") and hasattr(library, "scipy_openblas_get_num_threads"):
            return library
    return None


@contextlib.contextmanager
def _single_threaded_blas():
    """Run SLICOT's BLAS on one thread for the duration, then restore its thread count.

    The matrices here have at most about 60 rows; BLAS threads gain nothing on them,
    and on a machine whose cores are busy they spin: one 30-state ``SB10AD`` call
    took 1.5 s instead of 10 ms.  One thread also makes the sums' order, hence the
    designs, independent of the machine's core count.
    """
    library = _slycot_blas()
    if library is None:
        yield
        return
    before = library.scipy_openblas_get_num_threads()
    library.scipy_openblas_set_num_threads(1)
    try:
        yield
    finally:
        library.scipy_openblas_set_num_threads(before)


#: SB10AD's errors that mean "no admissible controller at this gamma": too small a gamma (6),
#: a Riccati equation without the stabilizing solution (7, 8), no stabilizing controller (12).
_NOT_ADMISSIBLE = (6, 7, 8, 12)


def _admissible(plant: control.StateSpace, n_meas: int, n_con: int, gamma: float) -> bool:
    """Whether SB10AD designs a controller at ``gamma``; its other errors propagate."""
    try:
        _sb10ad(plant, n_meas, n_con, gamma, job=4)
        return True
    except SlycotError as exc:
        if getattr(exc, "info", None) in _NOT_ADMISSIBLE:
            return False
        raise


def _gamma_optimum(plant: control.StateSpace, n_meas: int, n_con: int, rtol: float = GAMMA_RTOL) -> float:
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


def _split_hankel(k: control.StateSpace, tolerance: float, slow_rads: float) -> tuple[int, list[float], int]:
    """The HSV rule on K's modes faster than ``slow_rads``: (order, their HSVs, slow modes kept)."""
    a, b, c = (np.asarray(m, dtype=float) for m in (k.A, k.B, k.C))
    n = a.shape[0]
    # nr=None: SLICOT picks the minimal order itself, so a non-minimal K does not warn.
    *_, n_fast, hsv = slycot.ab09md("C", "B", "N", n, b.shape[1], c.shape[0], a, b, c, alpha=-slow_rads)
    hsv = np.asarray(hsv[:n_fast], dtype=float)
    keep = n_fast
    while keep > 0 and 2.0 * hsv[keep - 1:].sum() <= tolerance * hsv[0]:
        keep -= 1
    return keep + n - n_fast, hsv.tolist(), n - n_fast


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
    k_d = control.c2d(control.ss(a_c, b_c, c_c, d_c), model.sample_time_s, method=DISCRETIZATION)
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


def two_dof_from_model(model: ModeModel, weights: TwoDofHinfWeights,
                       weighted_outputs: tuple[str, ...] | None = None) -> ControllerDesign:
    """Design the tuned two-degree-of-freedom H-infinity controller (module docstring, "tuned").

    Raises
    ------
    DesignError
        Weights that do not fit the mode; a problem SB10AD cannot pose
        (:func:`synthesis_conditions`); no admissible gamma below 1e8; a failed
        re-synthesis or order reduction; gamma >= 1 after normalization; an unstable loop.
    """
    started = time.perf_counter()
    mode = model.mode

    def fail(reason: str) -> DesignError:
        return DesignError(mode, "hinf", reason)

    weighted_names = tuple(weighted_outputs or WEIGHTED_OUTPUTS.get(mode, model.output_names))
    unknown = [name for name in weighted_names if name not in model.output_names]
    if unknown:
        raise fail(f"cannot weight {', '.join(unknown)}: the outputs are {', '.join(model.output_names)}")
    weighted = [model.output_names.index(name) for name in weighted_names]
    relative = [j for j, name in enumerate(model.output_names) if name in RELATIVE_OUTPUTS]
    g = model.continuous
    a, b, c = (np.asarray(m, dtype=float) for m in (g.A, g.B, g.C))
    n_x, n_y = a.shape[0], c.shape[0]
    if len(weights.reference_rads) != len(weighted) or len(weights.noise_scale) != n_y:
        raise fail(f"the weights give {len(weights.reference_rads)} reference models and "
                   f"{len(weights.noise_scale)} noise levels; {mode} weights {len(weighted)} outputs of {n_y}")
    active = [j for j in range(b.shape[1]) if np.any(b[:, j])]  # stabilize: T has no effect
    b_dist = b[:, active] @ np.diag([weights.disturbance_scale[j] for j in active])
    if weights.wind_force_n > 0:
        if not {"dx", "dy", "dz"} <= set(model.state_names):
            raise fail("a horizontal force channel needs the x and y states (GNSS modes)")
        inverse_mass = b[model.state_names.index("dz"), 0]
        wind = np.zeros((n_x, 2))
        wind[model.state_names.index("dx"), 0] = wind[model.state_names.index("dy"), 1] = inverse_mass
        b_dist = np.hstack([b_dist, weights.wind_force_n * wind])
    c_rate = None
    if weights.rate_noise_scale is not None:
        missing = [name for name in model.output_names if "d" + name not in model.state_names]
        if missing:
            raise fail(f"measured rates need the rates of {', '.join(missing)} among the mode's states")
        c_rate = np.eye(n_x)[[model.state_names.index("d" + name) for name in model.output_names]]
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
    plant = two_dof_plant(a, b_u, c, weights, weighted, b_dist, c_rate=c_synthesis, input_scale=input_scale,
                          input_weight=input_weight)
    unposable = synthesis_conditions(plant, n_meas, n_con)
    if unposable:
        raise fail(f"SB10AD cannot pose the two-degree-of-freedom problem: {unposable}")
    with _single_threaded_blas():
        try:
            gamma_initial = _gamma_optimum(plant, n_meas, n_con)
        except SlycotError as exc:
            raise fail(f"two-degree-of-freedom synthesis failed: {_reason(exc)}") from exc
        divisor = gamma_initial * (1.0 + TWO_DOF_BACKOFF)
        plant_normalized, k_full, gamma_normalized = _normalized_synthesis(
            lambda scale: two_dof_plant(a, b_u, c, weights, weighted, b_dist, scale=scale, c_rate=c_synthesis,
                                        input_scale=input_scale, input_weight=input_weight),
            divisor, n_meas, n_con, fail)

    n_full = k_full.nstates
    with _single_threaded_blas():
        try:
            order_hsv, hsv, n_slow = _split_hankel(k_full, weights.hsv_tolerance, SLOW_MODE_RADS)
            for order in range(order_hsv, n_full + 1):
                k_reduced = k_full if order == n_full else _split_truncate(k_full, order, SLOW_MODE_RADS)
                design = _pack_two_dof(k_reduced, model, active, weighted, relative, weights.rate_leak_rads,
                                       lead_s, c_rate)
                if np.abs(closed_loop_poles(design, model)).max() < 1.0 - 1e-9:
                    break
        except (SlycotError, ValueError, np.linalg.LinAlgError) as exc:
            raise fail(f"order reduction of the {n_full}-state controller failed: {_reason(exc)}") from exc
    poles = check_design(design, model)
    gamma_reduced = hinf_norm(plant_normalized.lft(k_reduced)) if k_reduced is not k_full else gamma_normalized
    margins = input_loop_margins(design, model)
    report = {
        "formulation": "two-degree-of-freedom signal-based (reference model, input disturbances, noise)",
        "gamma_initial": gamma_initial,
        "gamma_normalized": gamma_normalized,
        "gamma_reduced": gamma_reduced,
        "normalization_divisor": divisor,
        "backoff": TWO_DOF_BACKOFF,
        "gamma_rtol": GAMMA_RTOL,
        "regularization_eps": 0.0,
        "full_order": n_full,
        "synthesis_reduced_order": k_reduced.nstates,
        "reduced_order": design.order,
        "rate_integrator_states": len(relative),
        "hsv_rule_order": order_hsv,
        "slow_modes_kept": n_slow,
        "unstable_controller_modes": int(np.sum(np.linalg.eigvals(np.asarray(k_full.A)).real >= 0.0)),
        "thesis_full_order": THESIS_ORDERS.get(mode, (None, None))[0],
        "thesis_reduced_order": THESIS_ORDERS.get(mode, (None, None))[1],
        "thesis_gamma_initial": THESIS_GAMMAS.get(mode, (None, None))[0],
        "thesis_gamma_normalized": THESIS_GAMMAS.get(mode, (None, None))[1],
        "hsv": hsv,
        "hsv_tolerance": weights.hsv_tolerance,
        "discretization": DISCRETIZATION,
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
    return ControllerDesign(**{**design.__dict__, "report": report})


def design_hinf(mode: str, vehicle: VehicleParameters | None = None,
                weights: HinfWeights | TwoDofHinfWeights | None = None,
                sample_time_s: float = SAMPLE_TIME_S, regularization: float | None = None,
                reduce: bool = True, backoff: float = BACKOFF, hsv_tolerance: float = HSV_TOLERANCE,
                weighted_outputs: tuple[str, ...] | None = None) -> ControllerDesign:
    """H-infinity mixed-sensitivity controller for ``mode`` (thesis 4.2.2; module docstring).

    Parameters
    ----------
    mode : {'stabilize', 'althold', 'gnss'}
    vehicle : VehicleParameters, optional
        Default: the thesis's prototype.
    weights : HinfWeights or TwoDofHinfWeights, optional
        Default: the thesis's (eq. 4.33, 4.38, 4.42).  :class:`TwoDofHinfWeights`
        pose our tuned two-degree-of-freedom problem instead (then ``regularization``,
        ``reduce``, ``backoff`` and ``hsv_tolerance`` do not apply).
    sample_time_s : float
        Control period the reduced controller is discretized for [s].
    regularization : float, optional
        eps [rad/s]: the synthesis sees the plant's A - eps I; default
        :data:`REGULARIZATION_EPS_RADS`; 0 poses the problem as it is, which SLICOT
        refuses.
    reduce : bool
        Balanced truncation by the HSV rule (else the full-order controller).
    backoff : float
        The second synthesis's gamma above the optimum, relative (> 0).
    hsv_tolerance : float
        Truncation keeps 2 * sum(dropped HSVs) <= hsv_tolerance * max HSV.
    weighted_outputs : tuple of str, optional
        Outputs whose sensitivity is weighted; default :data:`WEIGHTED_OUTPUTS`.

    Returns
    -------
    ControllerDesign
        du = K_H e; the x_hat columns of ``b_c`` and ``d_c`` are zero.  ``report``
        holds gamma_initial, gamma_normalized, gamma_unshifted_full and
        gamma_unshifted_reduced (the continuous controllers on the unshifted plant,
        normalized weights), the orders beside the thesis's, the HSVs, eps, the
        discretization and the design time.

    Raises
    ------
    DesignError
        Naming the mode, 'hinf' and the reason (see :func:`hinf_from_model`).

    Examples
    --------
    >>> d = design_hinf("stabilize")
    >>> d.report["gamma_normalized"] < 1, d.report["closed_loop_pole_max_abs"] < 1
    (True, True)
    >>> bool(np.all(d.c_c[0] == 0) and np.all(d.b_c[:, 3:] == 0))
    True
    """
    model = reduced_model(mode, vehicle or VehicleParameters(), sample_time_s=sample_time_s)
    return hinf_from_model(model, weights or THESIS_HINF[mode], regularization=regularization, reduce=reduce,
                           backoff=backoff, hsv_tolerance=hsv_tolerance, weighted_outputs=weighted_outputs)
