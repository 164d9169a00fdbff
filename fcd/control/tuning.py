"""The reproducible procedure that chose our ``tuned`` weights.

For each mode a small grid of scalings of the thesis's weight structure is tried
on the ZOH-discretized linear mode model in closed loop with the designed
controller; every candidate is judged by the same reference the corresponding
thesis scenario flies, under hard limits on the control effort, and the best
feasible one wins (ties broken by grid order, so the result is deterministic).
The winners are stored in :data:`fcd.control.weights.TUNED_LQI`; a test re-runs
this procedure and checks it still picks them.

========= ============================================ =============================================
mode      objective (minimise)                         limits
========= ============================================ =============================================
stabilize worst 2 % settling of 0.15 rad steps on       overshoot <= 3 %, |tau_theta|, |tau_phi| <=
          psi, theta and phi                           0.3 N m, |tau_psi| <= 0.1 N m
althold   2 % settling of a 1 m altitude step          overshoot <= 3 %, |dT| <= 5 N
gnss      mean horizontal error on the gnss-square      |tau_theta|, |tau_phi| <= 1 N m, |dT| <= 5 N,
          reference (2 m square, 0.5 m/s, pauses)      z-step overshoot <= 5 %, and a 1 m jump of
                                                       the position estimate tilts the vehicle by
                                                       at most 0.15 rad
========= ============================================ =============================================

The last limit is what lets a design fly on a phone's GNSS: the thesis's own
GNSS-mode weights answer a 1 m jump of the position estimate with about 0.8 rad
of tilt, which the metre-scale GNSS errors of the thesis's Fig. 4.18 turn into a
flip.

Every candidate, LQI and H-infinity, must also trim the vehicle it was not told
about: the torque of a :data:`CG_OFFSET_M` centre-of-gravity offset, stepped on
tau_theta and then tau_phi in the linear loop, may tilt it by at most
:data:`MAX_TILT_UNDER_CG_TORQUE_RAD` and must be trimmed to within
:data:`CG_TILT_BAND_RAD` by :data:`CG_TRIM_S` (:func:`cg_torque_response`).  The
tuned LQI designs met it as they were (0.08-0.10 rad); the H-infinity designs of
stabilize and althold, which measured the outputs only, tilted 0.95 and 0.42 rad,
and their candidates now measure the rates as the GNSS ones do.  And every
candidate must keep the loop stable on every vehicle of the realistic campaign's
box (:func:`vehicle_box_radius`): input gains of :data:`VEHICLE_INPUT_GAINS` (mass
and inertia +-30 %) times first-order motor lags of :data:`MOTOR_TIME_CONSTANTS_S`
(0 to 50 ms).  The tuned Alt Hold LQI of before lost stability at 50 ms and at the
light corner, and now weights thrust and torques apart (r_thrust, r_torque); the
H-infinity candidates are synthesized for :data:`DESIGN_MOTOR_TIME_CONSTANT_S`.

The H-infinity designs are tuned the same way by :func:`tune_hinf`: a small grid
(:data:`HINF_CANDIDATES`, :func:`hinf_candidate_weights`) of weights of the
two-degree-of-freedom problem of :mod:`fcd.control.hinf`, judged on the linear loop
by the scenario each mode flies, with stability margins, effort and disturbance
rejection as hard limits (the table in :func:`tune_hinf`); the winners are stored in
:data:`fcd.control.weights.TUNED_HINF`.  The GNSS-mode H-infinity candidates must
meet the position-jump limit above as well, which they do by leading with the
reference's rate (:mod:`fcd.control.hinf_two_dof`, "Rate lead"), and a limit on the tilt
per 0.5 m/s jump of the velocity estimate (:data:`MAX_TILT_PER_HALF_MPS_RAD`),
which they meet by measuring the Kalman filter's rates (:mod:`fcd.control.hinf_two_dof`,
"Measured rates").
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from fcd.control.design import ControllerDesign, DesignError, closed_loop_matrix, feedback_matrix
from fcd.control.lqi import lqi_from_model
from fcd.control.references import GNSS_SQUARE, GNSS_SQUARE_DURATION_S, square_reference
from fcd.control.runtime import LinearController
from fcd.control.step_metrics import step_metrics
from fcd.control.weights import HinfWeights, LqiWeights, TwoDofHinfWeights
from fcd.models.reduced import ModeModel, reduced_model
from fcd.models.vehicle import VehicleParameters

__all__ = ["LinearLoop", "TuningResult", "tune_lqi", "CANDIDATES", "HinfTuningResult", "tune_hinf",
           "HINF_CANDIDATES", "hinf_candidate_weights", "MIN_MODULUS_MARGIN", "MAX_TILT_PER_HALF_MPS_RAD",
           "tilt_per_velocity_jump", "CG_OFFSET_M", "MAX_TILT_UNDER_CG_TORQUE_RAD", "CG_TRIM_S", "CG_TILT_BAND_RAD",
           "cg_torque_response", "VEHICLE_INPUT_GAINS", "MOTOR_TIME_CONSTANTS_S", "lagged_loop_radius",
           "vehicle_box_radius"]


class LinearLoop:
    """The mode's discrete linear model in closed loop with the runtime controller."""

    def __init__(self, design: ControllerDesign, model: ModeModel) -> None:
        self.a, self.b = np.asarray(model.discrete.A), np.asarray(model.discrete.B)
        self.design = design
        self.n_x = self.a.shape[0]

    def run(self, references: np.ndarray, estimate_errors: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """States (k, n_x) after each period and inputs du (k, 4) for references (k, n_x).

        ``estimate_errors`` (k, n_x), if given, is added to the state the
        controller sees, as a sensor error would be.
        """
        controller = LinearController(self.design)
        x = np.zeros(self.n_x)
        states = np.empty((len(references), self.n_x))
        inputs = np.empty((len(references), 4))
        for k, r in enumerate(references):
            seen = x if estimate_errors is None else x + estimate_errors[k]
            inputs[k] = controller.step(r, seen)
            x = self.a @ x + self.b @ inputs[k]
            states[k] = x
        return states, inputs


@dataclass(frozen=True)
class TuningResult:
    """The winning weights and the figure they reached on the linear model."""

    mode: str
    weights: LqiWeights
    objective: float
    candidates_tried: int
    candidates_feasible: int


def _step_figures(loop: LinearLoop, model: ModeModel, name: str, size: float, seconds: float = 20.0):
    n = int(seconds / model.sample_time_s)
    refs = np.zeros((n, model.n_states))
    refs[:, model.state_names.index(name)] = size
    states, inputs = loop.run(refs)
    t = np.arange(1, n + 1) * model.sample_time_s
    metrics = step_metrics(t, states[:, model.state_names.index(name)], 0.0, seconds, 0.0, size)
    return metrics, np.abs(inputs).max(axis=0)


#: Largest tilt [rad] a 1 m jump of the position estimate may cause (GNSS modes).
MAX_TILT_PER_METRE_RAD = 0.15
#: Largest tilt [rad] a 0.5 m/s jump of the velocity estimate may cause (GNSS-mode
#: H-infinity; the tuned LQI: 0.13 rad): the phone's GNSS fixes move the velocity
#: estimate by ~0.3 m/s at once (:func:`tilt_per_velocity_jump`).
MAX_TILT_PER_HALF_MPS_RAD = 0.2


def tilt_per_velocity_jump(loop: LinearLoop, model: ModeModel, seconds: float = 5.0, jump_mps: float = 0.5) -> float:
    """Peak |theta| while the x' estimate is off by ``jump_mps`` at rest (a GNSS fix that jumps)."""
    n = int(seconds / model.sample_time_s)
    errors = np.zeros((n, model.n_states))
    errors[:, model.state_names.index("dx")] = jump_mps
    states, _ = loop.run(np.zeros((n, model.n_states)), errors)
    return float(np.abs(states[:, model.state_names.index("theta")]).max())


def _tilt_per_position_jump(loop: LinearLoop, model: ModeModel, seconds: float = 5.0) -> float:
    """Peak |theta| after the x estimate jumps by 1 m at rest (a GNSS fix that jumps)."""
    n = int(seconds / model.sample_time_s)
    errors = np.zeros((n, model.n_states))
    errors[:, model.state_names.index("x")] = 1.0
    states, _ = loop.run(np.zeros((n, model.n_states)), errors)
    return float(np.abs(states[:, model.state_names.index("theta")]).max())


def _square_references(model: ModeModel) -> np.ndarray:
    """The GNSS scenario's square (x, y and their rates), about the hover altitude."""
    n = int(GNSS_SQUARE_DURATION_S / model.sample_time_s)
    refs = np.zeros((n, 12))
    for k in range(n):
        refs[k, [0, 2, 1, 3]] = square_reference(k * model.sample_time_s, **GNSS_SQUARE)
    return refs


#: Integral separation that goes with the feedforward structure [m, rad].
POSITION_BAND_M = 0.2
ANGLE_BAND_RAD = 0.1


def _weights(mode: str, qp: float, qv: float, qi: float, qa: float, r: tuple[float, float],
             feedforward: bool) -> LqiWeights:
    attitude = (qa, 0.1 * qa) * 3
    angle, pos = ANGLE_BAND_RAD, POSITION_BAND_M
    r_diag = (r[0],) + (r[1],) * 3
    if mode == "stabilize":
        return LqiWeights(attitude + (qi,) * 3, r_diag, feedforward=feedforward,
                          integration_band=(angle,) * 3 if feedforward else None)
    if mode == "althold":
        return LqiWeights((qp, qv) + attitude + (qi,) * 4, r_diag, feedforward=feedforward,
                          integration_band=(pos, angle, angle, angle) if feedforward else None)
    return LqiWeights((qp, qv) * 3 + attitude + (qi,) * 4, r_diag, integrate=("x", "y", "z", "psi"),
                      feedforward=feedforward, integration_band=(pos, pos, pos, angle) if feedforward else None)


_STRUCTURE = (False, True)
#: The grid per mode: (q_position, q_rate, q_integral, q_attitude, (r_thrust, r_torque), feedforward).
CANDIDATES: dict[str, list[tuple]] = {
    "stabilize": list(itertools.product((1.0,), (0.1,), (1.0, 10.0, 40.0, 100.0), (1.0, 3.0, 10.0),
                                        ((0.3, 0.3), (1.0, 1.0), (3.0, 3.0)), _STRUCTURE)),
    "althold": list(itertools.product((3.0, 10.0, 30.0), (0.1, 1.0), (10.0, 40.0), (3.0, 10.0),
                                      ((0.1, 1.0), (0.3, 1.0), (0.3, 0.3)), _STRUCTURE)),
    "gnss": list(itertools.product((0.01, 0.03, 0.1, 0.3, 1.0), (0.1, 1.0), (0.01, 0.1, 1.0), (1.0, 10.0),
                                   ((0.3, 0.3), (3.0, 3.0)), (True,))),
}


def _judge(mode: str, loop: LinearLoop, model: ModeModel, square: np.ndarray | None) -> float | None:
    """The candidate's objective, or None when it breaks a limit."""
    if mode == "stabilize":
        worst = 0.0
        for name, torque_limit, column in (("psi", 0.1, 1), ("theta", 0.3, 2), ("phi", 0.3, 3)):
            m, peak = _step_figures(loop, model, name, 0.15)
            if m.settling_s is None or m.overshoot_pct > 3.0 or peak[column] > torque_limit:
                return None
            worst = max(worst, m.settling_s)
        return worst
    if mode == "althold":
        m, peak = _step_figures(loop, model, "z", 1.0)
        if m.settling_s is None or m.overshoot_pct > 3.0 or peak[0] > 5.0:
            return None
        return m.settling_s
    m, peak = _step_figures(loop, model, "z", 1.0)
    if m.settling_s is None or m.overshoot_pct > 5.0 or peak[0] > 5.0:
        return None
    states, inputs = loop.run(square)
    if np.abs(inputs[:, 2:]).max() > 1.0:
        return None
    if _tilt_per_position_jump(loop, model) > MAX_TILT_PER_METRE_RAD:
        return None
    moving = slice(int(5.0 / model.sample_time_s), None)
    return float(np.hypot(states[moving, 0] - square[moving, 0], states[moving, 2] - square[moving, 2]).mean())


#: The largest centre-of-gravity offset a design must trim without re-tuning [m] (ArduCopter and
#: PX4 fly 2 to 3 cm): its moment, the hover thrust times the offset, is a constant pitch or roll
#: torque the loop sees as an input disturbance (0.46 N m on the thesis's vehicle).
CG_OFFSET_M = 0.03
#: The tilt that torque may cause, stepped on, at most [rad] ...
MAX_TILT_UNDER_CG_TORQUE_RAD = 0.15
#: ... and how soon the tilt must be back, and stay, within CG_TILT_BAND_RAD [s, rad].
CG_TRIM_S = 5.0
CG_TILT_BAND_RAD = 0.01


def cg_torque_response(design: ControllerDesign, model: ModeModel, vehicle: VehicleParameters) -> tuple[float, float | None]:
    """(largest tilt [rad], time back within :data:`CG_TILT_BAND_RAD` [s] or None) under a CG offset's torque.

    The torque of a :data:`CG_OFFSET_M` offset is stepped on at t = 0 on tau_theta, then
    on tau_phi, in the linear loop at rest; the worse axis counts.
    """
    torque = vehicle.hover_thrust_n * CG_OFFSET_M
    t_s = np.arange(1, int(round(10.0 / model.sample_time_s)) + 1) * model.sample_time_s
    peak, trimmed = 0.0, 0.0
    for column, angle in ((2, "theta"), (3, "phi")):
        step = np.zeros(4)
        step[column] = torque
        states, _ = _disturbed_run(design, model, 10.0, input_disturbance=lambda t: step)
        tilt = np.abs(states[:, model.state_names.index(angle)])
        peak = max(peak, float(tilt.max()))
        recovery = _recovery_time(t_s, tilt, CG_TILT_BAND_RAD)
        trimmed = None if recovery is None or trimmed is None else max(trimmed, recovery)
    return peak, trimmed


#: The vehicles every tuned design must fly without re-tuning, as the realistic campaign spans them
#: (``fcd campaign realistic``): mass and inertia within +-30 % scale the loop's input gain by
#: 1 / 1.3 .. 1 / 0.7 (all inputs at once, the worst case) ...
VEHICLE_INPUT_GAINS = (1.0 / 1.3, 1.0, 1.0 / 0.7)
#: ... and the motors lag the command by a first-order time constant of 0 to 50 ms [s].
MOTOR_TIME_CONSTANTS_S = (0.0, 0.0125, 0.025, 0.0375, 0.05)


def lagged_loop_radius(design: ControllerDesign, model: ModeModel, motor_time_constant_s: float,
                       input_gain: float = 1.0) -> float:
    """Spectral radius of the discrete loop whose plant has a first-order motor lag and a scaled input gain.

    The plant's inputs pass through u_a' = (u - u_a) / tau (tau = 0: no lag) and drive the
    model's continuous dynamics times ``input_gain``; plant and lag are discretized together
    (zero-order hold over the control period), the controller sees what it sees in flight.
    Below 1 the loop is stable.

    Examples
    --------
    >>> from fcd.control.designer import design_controller
    >>> lqi = design_controller("stabilize", "lqi", design="tuned")
    >>> lagged_loop_radius(lqi, reduced_model("stabilize"), 0.05) < 1.0
    True
    """
    a_c, b_c, c = (np.asarray(m, dtype=float) for m in (model.continuous.A, model.continuous.B, model.discrete.C))
    n_x, n_u = b_c.shape
    if motor_time_constant_s > 0.0:
        a_c = np.block([[a_c, input_gain * b_c], [np.zeros((n_u, n_x)), -np.eye(n_u) / motor_time_constant_s]])
        b_c = np.vstack([np.zeros((n_x, n_u)), np.eye(n_u) / motor_time_constant_s])
    else:
        b_c = input_gain * b_c
    n = a_c.shape[0]
    zoh = scipy.linalg.expm(np.block([[a_c, b_c], [np.zeros((n_u, n + n_u))]]) * model.sample_time_s)
    a, b = zoh[:n, :n], zoh[:n, n:]
    seen = np.zeros((c.shape[0] + n_x, n))  # v = [e; x_hat] at r = 0: the controller sees the mode's states
    seen[:, :n_x] = np.vstack([-c, np.eye(n_x)])
    return float(np.abs(np.linalg.eigvals(feedback_matrix(design, a, b, seen))).max())


def vehicle_box_radius(design: ControllerDesign, model: ModeModel) -> float:
    """The largest :func:`lagged_loop_radius` over :data:`VEHICLE_INPUT_GAINS` x :data:`MOTOR_TIME_CONSTANTS_S`."""
    return max(lagged_loop_radius(design, model, tau, gain)
               for gain in VEHICLE_INPUT_GAINS for tau in MOTOR_TIME_CONSTANTS_S)


def _flies_other_vehicles(judge, model: ModeModel, vehicle: VehicleParameters):
    """``judge`` with the CG-offset and the vehicle-box limits added to every candidate it finds feasible."""

    def judged(design):
        score, figures = judge(design)
        if score is None:
            return score, figures
        peak, trimmed = cg_torque_response(design, model, vehicle)
        radius = vehicle_box_radius(design, model)
        if figures is not None:
            figures["cg_torque_peak_tilt_rad"], figures["cg_torque_trimmed_s"] = peak, trimmed
            figures["vehicle_box_radius"] = radius
        if peak > MAX_TILT_UNDER_CG_TORQUE_RAD or trimmed is None or trimmed > CG_TRIM_S or radius >= 1.0 - 1e-9:
            return None, figures
        return score, figures

    return judged


def _grid_search(mode: str, kind: str, candidates, make_weights, design, judge, tie: float):
    """The feasible candidate with the smallest objective, ties going to the earlier grid point.

    ``judge(design) -> (score or None, figures)``; returns ((score, weights, figures), feasible count).
    """
    best = None
    feasible = 0
    for candidate in candidates:
        weights = make_weights(candidate)
        try:
            designed = design(weights)
        except DesignError:
            continue
        score, figures = judge(designed)
        if score is None:
            continue
        feasible += 1
        if best is None or score < best[0] - tie:
            best = (score, weights, figures)
    if best is None:
        raise DesignError(mode, kind, "no tuning candidate meets the limits")
    return best, feasible


def tune_lqi(mode: str, vehicle: VehicleParameters | None = None) -> TuningResult:
    """Run the procedure for one mode (a few seconds) and return the winner."""
    vehicle = vehicle or VehicleParameters()
    model = reduced_model(mode, vehicle)
    square = _square_references(model) if mode == "gnss" else None
    best, feasible = _grid_search(
        mode, "lqi", CANDIDATES[mode], lambda c: _weights(mode, *c), lambda w: lqi_from_model(model, w),
        _flies_other_vehicles(lambda d: (_judge(mode, LinearLoop(d, model), model, square), None), model, vehicle),
        tie=1e-12)
    return TuningResult(mode, best[1], best[0], len(CANDIDATES[mode]), feasible)


# --- H-infinity: the two-degree-of-freedom problem's weights -----------------------------------

#: Every tuned H-infinity loop keeps min |1 + L| >= this at each plant input in turn
#: (:func:`fcd.control.hinf.input_loop_margins`): gain margins 1 / (1 -+ 0.5), i.e.
#: -3.5 dB .. +6 dB, and a phase margin of at least 29 deg.
MIN_MODULUS_MARGIN = 0.5
#: Largest yaw torque a 0.3 rad heading step may ask for [N m]: half the 0.315 N m the
#: mixer can give at hover with the thrust held (beyond it the yaw saturates the motors).
YAW_TORQUE_LIMIT_NM = 0.16
#: Largest steady-state output error [m or rad] under a constant input disturbance of
#: 0.2 N of thrust (the eq. 3.6 fit error is about 0.2 N) or 0.01 N m of torque, from the
#: loop's DC gain: the integral action must reject it.
DISTURBANCE_STEADY_STATE_LIMIT = 1e-3

#: The grid per mode (:func:`hinf_candidate_weights` gives the meaning of each entry).
HINF_CANDIDATES: dict[str, list[tuple]] = {
    "stabilize": list(itertools.product((4.0, 8.0), (0.1, 0.3), (10.0, 12.0))),
    "althold": list(itertools.product((2.0, 4.0, 8.0), (1.0, 3.0), (0.05, 0.15))),
    "gnss": list(itertools.product((4.0, 8.0), (0.05, 0.1), (0.2, 0.3))),
}


def hinf_candidate_weights(mode: str, *params) -> TwoDofHinfWeights:
    """The two-degree-of-freedom weights of one grid point (:data:`HINF_CANDIDATES`).

    Fixed in every candidate: W_k the thesis's for the mode (eq. 4.33, 4.38, 4.42);
    W_s's pole at 1e-3 rad/s; third-order reference models of 7.5 rad/s on psi and
    3 rad/s on z; rho = 10.  In every mode the Kalman filter's rates are measured
    (``rate_noise_scale``, :mod:`fcd.control.hinf_two_dof`, "Measured rates": 0.05 rad/s on
    psi', theta' and phi') and the input sensitivity of each torque is weighted by
    0.3 (``input_sensitivity_weight``): the attitude loop is stiff enough to trim a
    centre-of-gravity offset's torque (:data:`CG_OFFSET_M`).

    stabilize (w_b, d_a, omega)
        W_s's crossover w_b = w_s / M_s [rad/s], the torque disturbance d_a on each
        axis [N m], the theta and phi reference models' omega_m [rad/s]; noise levels
        of 0.2 rad on the angles.
    althold (w_b, d_T, n_z)
        w_b; the thrust disturbance d_T [N]; the noise level on z [m]; 0.3 N m of
        torque disturbance, 0.2 rad of noise on the angles, 0.1 m/s on z'; the
        thrust's input sensitivity weighted by 0.3 as well; theta and phi reference
        models of 10 rad/s.
    gnss (w_b, d_a, n_xy)
        w_b; the torque disturbance d_a on each axis [N m]; the noise level n_xy
        on x and y [m].  Fixed: x and y reference models of 2 rad/s, third-order
        without lead: x and y lead by the reference's own rate instead
        (``rate_lead``, :mod:`fcd.control.hinf`), so the jump of a position
        estimate gets no lead; noise levels 0.05 m on z, 0.01 rad on psi, 0.05 rad
        on theta and phi; the Kalman filter's rates measured with flat noise
        levels of 1 m/s on x' and y', 0.1 m/s on z', 0.05 rad/s on psi', theta'
        and phi' (``rate_noise_scale``, :mod:`fcd.control.hinf_two_dof`, "Measured
        rates"): stiff on the attitude, gentle on position and velocity; an
        input-sensitivity weight of 0.3 on each torque; 1 N of thrust and of
        horizontal force disturbance.

    Examples
    --------
    >>> w = hinf_candidate_weights("althold", 2.0, 3.0, 0.15)
    >>> w.disturbance_scale, w.noise_scale
    ((3.0, 0.3, 0.3, 0.3), (0.15, 0.2, 0.2, 0.2))
    """
    angle_noise, angle_rate_noise, torque_weight = 0.2, 0.05, 0.3
    if mode == "stabilize":
        w_b, torque, omega = params
        return TwoDofHinfWeights(
            sensitivity=HinfWeights(ws_rads=_WS_RADS, ms=_WS_RADS / w_b, ck=1e3, mk=20.0, wk_rads=50.0),
            reference_rads=(7.5, omega, omega), reference_order=(3, 3, 3), reference_lead=(0.0, 0.0, 0.0),
            matching_weight=_RHO, disturbance_scale=(1.0, torque, torque, torque), wind_force_n=0.0,
            noise_scale=(angle_noise,) * 3, rate_noise_scale=(angle_rate_noise,) * 3,
            input_sensitivity_weight=(0.0, torque_weight, torque_weight, torque_weight),
            motor_time_constant_s=DESIGN_MOTOR_TIME_CONSTANT_S)
    if mode == "althold":
        w_b, thrust, noise_z = params
        torque = 0.3
        return TwoDofHinfWeights(
            sensitivity=HinfWeights(ws_rads=_WS_RADS, ms=_WS_RADS / w_b, ck=1e3, mk=20.0, wk_rads=20.0),
            reference_rads=(3.0, 7.5, 10.0, 10.0), reference_order=(3, 3, 3, 3), reference_lead=(0.0, 0.0, 0.0, 0.0),
            matching_weight=_RHO, disturbance_scale=(thrust, torque, torque, torque), wind_force_n=0.0,
            noise_scale=(noise_z,) + (angle_noise,) * 3, rate_noise_scale=(0.1,) + (angle_rate_noise,) * 3,
            input_sensitivity_weight=(torque_weight,) * 4, motor_time_constant_s=DESIGN_MOTOR_TIME_CONSTANT_S)
    if mode == "gnss":
        w_b, torque, noise_xy = params
        return TwoDofHinfWeights(
            sensitivity=HinfWeights(ws_rads=_WS_RADS, ms=_WS_RADS / w_b, ck=1e4, mk=20.0, wk_rads=30.0),
            reference_rads=(2.0, 2.0, 3.0, 7.5), reference_order=(3, 3, 3, 3), reference_lead=(0.0, 0.0, 0.0, 0.0),
            matching_weight=_RHO, disturbance_scale=(1.0, torque, torque, torque), wind_force_n=1.0,
            noise_scale=(noise_xy, noise_xy, 0.05, 0.01, 0.05, 0.05), rate_lead=(True, True, False, False),
            rate_noise_scale=(1.0, 1.0, 0.1) + (angle_rate_noise,) * 3,
            input_sensitivity_weight=(0.0, torque_weight, torque_weight, torque_weight),
            motor_time_constant_s=DESIGN_MOTOR_TIME_CONSTANT_S)
    raise ValueError(f"unknown mode {mode!r}")


_WS_RADS = 1e-3
_RHO = 10.0
#: The motor lag every H-infinity candidate is synthesized with [s]: the middle of
#: :data:`MOTOR_TIME_CONSTANTS_S` (:func:`fcd.control.hinf.two_dof_from_model` adds the lag
#: to the synthesis model); the figures are in :data:`fcd.control.weights.TUNED_HINF`.
DESIGN_MOTOR_TIME_CONSTANT_S = 0.025


@dataclass(frozen=True)
class HinfTuningResult:
    """The winning H-infinity weights, their objective and figures on the linear model."""

    mode: str
    weights: TwoDofHinfWeights
    objective: float
    candidates_tried: int
    candidates_feasible: int
    figures: dict


def _disturbed_run(design: ControllerDesign, model: ModeModel, seconds: float,
                   input_disturbance=None, horizontal_force=None) -> tuple[np.ndarray, np.ndarray]:
    """States and du at rest under an input disturbance du_d(t) (4,) and/or an x force F(t) [N]."""
    a, b = np.asarray(model.discrete.A), np.asarray(model.discrete.B)
    t_k = model.sample_time_s
    n = int(round(seconds / t_k))
    inverse_mass = b[model.state_names.index("dz"), 0] if "dz" in model.state_names else 0.0
    controller = LinearController(design)
    x = np.zeros(model.n_states)
    zero = np.zeros(model.n_states)
    states, inputs = np.empty((n, model.n_states)), np.empty((n, 4))
    for k in range(n):
        t = k * t_k
        inputs[k] = controller.step(zero, x)
        x = a @ x + b @ (inputs[k] + (0.0 if input_disturbance is None else input_disturbance(t)))
        if horizontal_force is not None:
            x[model.state_names.index("dx")] += t_k * inverse_mass * horizontal_force(t)
        states[k] = x
    return states, inputs


def _recovery_time(t_s: np.ndarray, deviation: np.ndarray, band: float) -> float | None:
    """Time after which the deviation stays within the band; None if it ends outside."""
    outside = np.flatnonzero(deviation > band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == deviation.size - 1:
        return None
    return float(t_s[outside[-1] + 1])


def _steady_state_error(design: ControllerDesign, model: ModeModel) -> float:
    """Largest |y| at steady state under constant input disturbances (0.2 N, 0.01 N m each)."""
    a_cl = closed_loop_matrix(design, model)
    b, c = np.asarray(model.discrete.B), np.asarray(model.discrete.C)
    worst = 0.0
    for j, size in enumerate((0.2, 0.01, 0.01, 0.01)):
        if not np.any(b[:, j]):
            continue
        b_d = np.concatenate([b[:, j] * size, np.zeros(design.order)])
        x = np.linalg.solve(np.eye(a_cl.shape[0]) - a_cl, b_d)[:model.n_states]
        worst = max(worst, float(np.abs(c @ x).max()))
    return worst


def _judge_hinf(mode: str, design: ControllerDesign, model: ModeModel,
                square: np.ndarray | None) -> tuple[float | None, dict]:
    """(objective or None when a limit is broken, the figures measured)."""
    loop = LinearLoop(design, model)
    t_k = model.sample_time_s
    figures = {"modulus_margin_min": float(min(design.report["input_modulus_margin"])),
               "steady_state_error": _steady_state_error(design, model)}
    if (figures["modulus_margin_min"] < MIN_MODULUS_MARGIN
            or figures["steady_state_error"] > DISTURBANCE_STEADY_STATE_LIMIT):
        return None, figures
    if mode == "stabilize":
        total = 0.0
        for name, size, torque_limit, column in (("psi", 0.3, YAW_TORQUE_LIMIT_NM, 1), ("theta", 0.15, 0.3, 2),
                                                 ("phi", 0.15, 0.3, 3)):
            m, peak = _step_figures(loop, model, name, size)
            figures[name] = {"settling_s": m.settling_s, "overshoot_pct": m.overshoot_pct,
                             "peak_torque_nm": float(peak[column])}
            if m.settling_s is None or m.overshoot_pct > 3.0 or peak[column] > torque_limit:
                return None, figures
            total += m.settling_s
        return total, figures
    m, peak = _step_figures(loop, model, "z", 1.0)
    figures["z"] = {"settling_s": m.settling_s, "overshoot_pct": m.overshoot_pct, "peak_thrust_n": float(peak[0])}
    if m.settling_s is None or peak[0] > 5.0 or m.overshoot_pct > (3.0 if mode == "althold" else 5.0):
        return None, figures
    if mode == "althold":
        states, _ = _disturbed_run(design, model, 20.0, input_disturbance=lambda t: _PULL_N if t < 1.0 else _NO_PULL)
        t_s = np.arange(1, states.shape[0] + 1) * t_k
        recovery = _recovery_time(t_s, np.abs(states[:, model.state_names.index("z")]), 0.05)
        figures["pull_recovery_s"] = recovery
        if recovery is None:
            return None, figures
        return m.settling_s + recovery, figures
    states, inputs = loop.run(square)
    figures["square_peak_tilt_torque_nm"] = float(np.abs(inputs[:, 2:]).max())
    if figures["square_peak_tilt_torque_nm"] > 1.0:
        return None, figures
    gust = _disturbed_run(design, model, 10.0,
                          horizontal_force=lambda t: 2.0 * np.sin(np.pi * t) if t < 1.0 else 0.0)[0]
    t_s = np.arange(1, gust.shape[0] + 1) * t_k
    recovery = _recovery_time(t_s, np.linalg.norm(gust[:, [0, 2, 4]], axis=1), 0.05)
    figures["gust_recovery_s"] = recovery
    figures["tilt_per_position_jump_rad"] = _tilt_per_position_jump(loop, model)
    figures["tilt_per_half_mps_velocity_jump_rad"] = tilt_per_velocity_jump(loop, model)
    if (recovery is None or recovery > 2.8
            or figures["tilt_per_position_jump_rad"] > MAX_TILT_PER_METRE_RAD
            or figures["tilt_per_half_mps_velocity_jump_rad"] > MAX_TILT_PER_HALF_MPS_RAD):
        return None, figures
    moving = slice(int(5.0 / t_k), None)
    error = float(np.hypot(states[moving, 0] - square[moving, 0], states[moving, 2] - square[moving, 2]).mean())
    figures["square_mean_error_m"] = error
    return error, figures


_PULL_N = np.array([-5.0, 0.0, 0.0, 0.0])
_NO_PULL = np.zeros(4)


def tune_hinf(mode: str, vehicle: VehicleParameters | None = None) -> HinfTuningResult:
    """Run the H-infinity procedure for one mode (a few seconds) and return the winner.

    Every candidate of :data:`HINF_CANDIDATES` is designed
    (:func:`fcd.control.hinf.two_dof_from_model`) and judged on the discrete linear
    loop; the feasible candidate with the smallest objective wins, ties going to
    the earlier grid point.

    ========= ================================== ===============================================
    mode      objective (minimise)               limits (besides margins >= 0.5 at every input
                                                 and a steady-state error <= 1e-3 under constant
                                                 input disturbances)
    ========= ================================== ===============================================
    stabilize sum of the 2 % settling times of    overshoot <= 3 %, |tau_theta|, |tau_phi| <=
              the scenario's steps (0.3 rad psi, 0.3 N m, |tau_psi| <= 0.16 N m
              0.15 rad theta and phi)
    althold   z settling (1 m step) + recovery   overshoot <= 3 %, |dT| <= 5 N, recovered
              from a 5 N, 1 s downward pull
              (within 5 cm)
    gnss      mean horizontal error on the       z step: overshoot <= 5 %, |dT| <= 5 N; square:
              gnss-square reference              |tau_theta|, |tau_phi| <= 1 N m; a 2 N, 1 s
                                                 half-sine gust recovered (5 cm) in <= 2.8 s;
                                                 a 1 m jump of the x estimate tilts <= 0.15 rad,
                                                 a 0.5 m/s jump of the x' estimate <= 0.2 rad
    ========= ================================== ===============================================
    """
    from fcd.control.hinf import two_dof_from_model

    vehicle = vehicle or VehicleParameters()
    model = reduced_model(mode, vehicle)
    square = _square_references(model) if mode == "gnss" else None
    best, feasible = _grid_search(
        mode, "hinf", HINF_CANDIDATES[mode], lambda c: hinf_candidate_weights(mode, *c),
        lambda w: two_dof_from_model(model, w), _flies_other_vehicles(lambda d: _judge_hinf(mode, d, model, square),
                                                                  model, vehicle), tie=1e-9)
    return HinfTuningResult(mode, best[1], best[0], len(HINF_CANDIDATES[mode]), feasible, best[2])
