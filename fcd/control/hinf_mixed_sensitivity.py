"""The thesis's H-infinity mixed-sensitivity design per mode (thesis 4.2.2, 4.3), in the common form.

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
   of full row rank) are tested by :func:`~fcd.control.hinf_synthesis.synthesis_conditions` before any synthesis,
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
   independently of the solver (:func:`~fcd.control.hinf_synthesis.hinf_norm`).  The thesis's pairs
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
   (bilinear, :data:`~fcd.control.hinf_synthesis.DISCRETIZATION`): a stable controller stays stable and keeps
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
  (:data:`~fcd.control.hinf_synthesis.WEIGHTED_OUTPUTS`), the outputs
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
The tools both H-infinity designs use (SB10AD and its rank conditions, the norm, the
HSV rule) are :mod:`fcd.control.hinf_synthesis`; our tuned design is
:mod:`fcd.control.hinf_two_dof`; :func:`fcd.control.hinf.design_hinf` designs either.
"""

from __future__ import annotations

import time
import warnings

import control
import numpy as np
from slycot.exceptions import SlycotError, SlycotResultWarning

from fcd.control import hinf_synthesis as synthesis
from fcd.control.design import ControllerDesign, DesignError, check_design, closed_loop_poles
from fcd.control.weights import HinfWeights
from fcd.models.reduced import ModeModel

__all__ = ["REGULARIZATION_EPS_RADS", "BACKOFF", "HSV_TOLERANCE", "mixed_sensitivity_plant", "check_weighting_bound",
           "mixed_sensitivity_from_model"]

#: Shift of the plant's poles for the synthesis, s = 0 -> s = -eps [rad/s], per mode (step 2).
REGULARIZATION_EPS_RADS: dict[str, float] = {"stabilize": 1e-4, "althold": 1e-4, "gnss": 1e-2}
#: The second synthesis's gamma above the optimum, relative (step 3).
BACKOFF = 1e-2
#: Balanced truncation keeps 2 * sum(dropped HSVs) <= HSV_TOLERANCE * max HSV (step 4).
HSV_TOLERANCE = 1e-2
# First gammas tried by the bisection; SB10AD halves from there to sqrt(machine eps)
# (absolute), so starting at 1e100, as control.hinfsyn does, costs ~360 Riccati pairs.
_GAMMA_STARTS = (1e2, 1e4, 1e6, 1e8)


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
    >>> from fcd.control.weights import THESIS_HINF
    >>> from fcd.models.reduced import reduced_model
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


def check_weighting_bound(mode: str, gamma_initial: float, weights: HinfWeights) -> None:
    """Refuse a first gamma that no controller improves on: at the bound 1 / M_s (step 3).

    On the shifted (stable) plant K = 0 achieves ||[W_s S; W_k K S]||_inf = 1 / M_s,
    so the optimum is at most that; within :data:`~fcd.control.hinf_synthesis.GAMMA_RTOL` of it, or above it (a
    synthesis that did not find the optimum), the weighting is meaningless.

    Raises
    ------
    DesignError
        Naming ``mode``, 'hinf', the gamma and the bound.

    Examples
    --------
    >>> from fcd.control.weights import THESIS_HINF
    >>> check_weighting_bound("gnss", 0.5930, THESIS_HINF["gnss"])
    >>> check_weighting_bound("gnss", 9999.9997, THESIS_HINF["gnss"])
    Traceback (most recent call last):
    ...
    fcd.control.design.DesignError: hinf design for gnss failed: gamma_initial = 9999.9997 is at the bound 1 / M_s = 10000 that K = 0 attains: no controller reduces the weighted sensitivity, the weighting is meaningless
    """
    bound = 1.0 / weights.ms
    if gamma_initial >= (1.0 - synthesis.GAMMA_RTOL) * bound:
        where = "at" if gamma_initial <= (1.0 + synthesis.GAMMA_RTOL) * bound else "above"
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


def _hankel_order(k: control.StateSpace, tolerance: float) -> tuple[int, list[float], int]:
    """The HSV rule's order for K: (order, HSVs of the stable part, unstable modes)."""
    return synthesis.split_hankel(k, tolerance, 0.0)


def _truncate(k: control.StateSpace, order: int) -> control.StateSpace:
    """Balanced truncation to ``order`` (fewer if K has fewer minimal states; SLICOT then warns)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SlycotResultWarning)
        return control.balred(k, order, method="truncate")


def _pack(k: control.StateSpace, model: ModeModel, active: list[int]) -> ControllerDesign:
    """Discretize K (inputs e over the active inputs) into the common form, zeros elsewhere."""
    n_x, n_y, n_u = model.n_states, len(model.output_names), model.continuous.ninputs
    k_d = control.c2d(k, model.sample_time_s, method=synthesis.DISCRETIZATION)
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


def _posed_problem(model: ModeModel, weights: HinfWeights, weighted: tuple[str, ...], regularization: float, fail):
    """The shifted problem of steps 1-2, refused before any synthesis if SB10AD cannot pose it or W_s is moot.

    Returns (rows, a, b of the active inputs, c, the active inputs, the shifted a, the plant).
    """
    rows = [model.output_names.index(name) for name in weighted]
    g = model.continuous
    a, b, c = (np.asarray(m, dtype=float) for m in (g.A, g.B, g.C))
    n_x, n_y, n_u = a.shape[0], c.shape[0], b.shape[1]
    active = [j for j in range(n_u) if np.any(b[:, j])]  # stabilize: T has no effect
    b_active = b[:, active]
    a_shifted = a - regularization * np.eye(n_x)

    plant = mixed_sensitivity_plant(a_shifted, b_active, c, weights, rows)
    unposable = synthesis.synthesis_conditions(plant, n_y, len(active))
    if unposable:
        raise fail(f"SB10AD cannot pose the problem with eps = {regularization:g} rad/s: {unposable}")
    reachable = _dc_rank(a_shifted, b_active, c, rows)
    if reachable is not None and reachable < len(rows):
        raise fail(f"W_s weights {len(rows)} outputs ({', '.join(weighted)}) and at DC the inputs move only "
                   f"{reachable} independent combinations of them, so ||W_s S||_inf >= |W_s(0)| = 1 / M_s = "
                   f"{1.0 / weights.ms:.6g} for every controller, which K = 0 attains: the weighting is meaningless")
    return rows, a, b_active, c, active, a_shifted, plant


def _first_gamma(plant: control.StateSpace, n_meas: int, n_con: int, regularization: float, fail) -> float:
    """Step 3's first synthesis: SB10AD's own bisection (job 1) to the optimal gamma."""
    for start in _GAMMA_STARTS:
        try:
            gamma_initial, _ = synthesis.sb10ad(plant, n_meas, n_con, start, job=1)
            return gamma_initial
        except SlycotError as exc:
            if getattr(exc, "info", None) != 12 or start == _GAMMA_STARTS[-1]:  # 12: none admissible
                reason = synthesis.slycot_reason(exc)
                raise fail(f"synthesis with eps = {regularization:g} rad/s failed: {reason}") from exc


def _reduced(k_full: control.StateSpace, model: ModeModel, active: list[int], reduce: bool, hsv_tolerance: float,
             fail):
    """Step 4-5: the HSV rule's order, raised one state at a time if truncation destabilized the loop.

    Returns (design, the continuous reduced controller, the HSV rule's order, the HSVs, unstable modes).
    """
    n_full = k_full.nstates
    try:
        order_hsv, hsv, n_unstable = _hankel_order(k_full, hsv_tolerance) if reduce else (n_full, [], 0)
        for order in range(order_hsv, n_full + 1):
            k_reduced = k_full if order == n_full else _truncate(k_full, order)
            design = _pack(k_reduced, model, active)
            if np.abs(closed_loop_poles(design, model)).max() < 1.0 - 1e-9:
                break
    except (SlycotError, ValueError, np.linalg.LinAlgError) as exc:
        raise fail(f"order reduction of the {n_full}-state controller failed: {synthesis.slycot_reason(exc)}") from exc
    return design, k_reduced, order_hsv, hsv, n_unstable


def mixed_sensitivity_from_model(model: ModeModel, weights: HinfWeights, regularization: float | None = None,
                                 reduce: bool = True, backoff: float = BACKOFF, hsv_tolerance: float = HSV_TOLERANCE,
                                 weighted_outputs: tuple[str, ...] | None = None) -> ControllerDesign:
    """Design the thesis's H-infinity controller for an already built mode model (module docstring).

    The arguments are :func:`fcd.control.hinf.design_hinf`'s.

    Raises
    ------
    DesignError
        Unknown weighted outputs or arguments out of range; a problem SB10AD cannot
        pose (:func:`~fcd.control.hinf_synthesis.synthesis_conditions`); weighted outputs
        the inputs cannot move independently at DC, or a first gamma at the bound 1 / M_s
        (:func:`check_weighting_bound`); no admissible gamma below 1e8; a failed
        re-synthesis or order reduction; gamma >= 1 after normalization; an unstable loop.
    """
    started = time.perf_counter()
    mode = model.mode

    def fail(reason: str) -> DesignError:
        return DesignError(mode, "hinf", reason)

    weighted = tuple(weighted_outputs or synthesis.WEIGHTED_OUTPUTS.get(mode, model.output_names))
    if regularization is None:
        regularization = REGULARIZATION_EPS_RADS.get(mode, max(REGULARIZATION_EPS_RADS.values()))
    unknown = [name for name in weighted if name not in model.output_names]
    if unknown:
        raise fail(f"cannot weight {', '.join(unknown)}: the outputs are {', '.join(model.output_names)}")
    if not (regularization >= 0 and backoff > 0 and hsv_tolerance >= 0):
        raise fail(f"need regularization >= 0, backoff > 0, hsv_tolerance >= 0; got "
                   f"{regularization}, {backoff}, {hsv_tolerance}")
    rows, a, b_active, c, active, a_shifted, plant = _posed_problem(model, weights, weighted, regularization, fail)
    n_y = c.shape[0]
    with synthesis.single_threaded_blas():
        gamma_initial = _first_gamma(plant, n_y, len(active), regularization, fail)
        check_weighting_bound(mode, gamma_initial, weights)
        divisor = gamma_initial * (1.0 + backoff)
        _, k_full, gamma_normalized = synthesis.normalized_synthesis(
            lambda scale: mixed_sensitivity_plant(a_shifted, b_active, c, weights, rows, scale=scale),
            divisor, n_y, len(active), fail)
        design, k_reduced, order_hsv, hsv, n_unstable = _reduced(k_full, model, active, reduce, hsv_tolerance, fail)
    poles = check_design(design, model)
    plant_unshifted = mixed_sensitivity_plant(a, b_active, c, weights, rows, scale=divisor)
    gamma_unshifted_full = synthesis.hinf_norm(plant_unshifted.lft(k_full))
    gamma_unshifted_reduced = (synthesis.hinf_norm(plant_unshifted.lft(k_reduced)) if k_reduced is not k_full
                               else gamma_unshifted_full)
    thesis_full, thesis_reduced = synthesis.THESIS_ORDERS.get(mode, (None, None))
    thesis_g1, thesis_g2 = synthesis.THESIS_GAMMAS.get(mode, (None, None))
    report = {
        "gamma_initial": gamma_initial,
        "gamma_normalized": gamma_normalized,
        "gamma_unshifted_full": gamma_unshifted_full,
        "gamma_unshifted_reduced": gamma_unshifted_reduced,
        "normalization_divisor": divisor,
        "backoff": backoff,
        "regularization_eps": regularization,
        "full_order": k_full.nstates,
        "reduced_order": design.order,
        "hsv_rule_order": order_hsv,
        "unstable_controller_modes": n_unstable,
        "thesis_full_order": thesis_full,
        "thesis_reduced_order": thesis_reduced,
        "thesis_gamma_initial": thesis_g1,
        "thesis_gamma_normalized": thesis_g2,
        "hsv": hsv,
        "hsv_tolerance": hsv_tolerance if reduce else None,
        "discretization": synthesis.DISCRETIZATION,
        "synthesis_inputs": [model.continuous.input_labels[j] for j in active],
        "weighted_outputs": list(weighted),
        "closed_loop_pole_max_abs": float(np.abs(poles).max()),
        "design_time_s": time.perf_counter() - started,
    }
    return ControllerDesign(**{**design.__dict__, "report": report})
