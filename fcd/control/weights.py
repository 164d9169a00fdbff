"""Design weights: the thesis's (chapter 4) and ours, per mode.

LQI (eq. 4.8, 4.20-4.24): diagonal Q over [mode states, integrals of the mode's
output errors] and diagonal R over the four inputs.

H-infinity mixed sensitivity (eq. 4.26-4.28):
W_s = (w_s / M_s) / (s + w_s) on every output, and
W_k = (c_k / M_k) (s + w_k) / (s + c_k w_k) on every input.

Our tuned H-infinity designs pose a larger problem, the two-degree-of-freedom
signal-based one of :mod:`fcd.control.hinf_two_dof` (reference model, input disturbances,
measurement noise); :class:`TwoDofHinfWeights` holds its weights, with the
thesis's W_s and W_k forms inside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fcd.errors import ParameterError

__all__ = ["LqiWeights", "HinfWeights", "TwoDofHinfWeights", "THESIS_LQI", "THESIS_LQI_AS_PRINTED", "THESIS_HINF",
           "TUNED_LQI", "TUNED_HINF"]


def _positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ParameterError(name, value, "a finite number > 0")


@dataclass(frozen=True)
class LqiWeights:
    """Diagonals of Q (states, then the integrals) and R (inputs).

    ``integrate`` names the outputs whose error integral augments the state
    (eq. 4.20); ``None`` means all of the mode's outputs, as the thesis writes it.
    ``feedforward`` feeds the reference state through K_lqr as well (the state
    error of eq. 4.19); the thesis's designs enter the reference through the
    integrator alone (Fig. 4.1).  ``integration_band`` gives, per integrated
    output, the error size [m or rad] below which it is integrated (integral
    separation; ``None``: always).

    ``r_diag`` must hold four finite numbers > 0 and ``q_diag`` finite numbers
    >= 0, else :class:`fcd.errors.ParameterError` names the entry.  Whether the
    lengths fit the mode is checked by the design (:mod:`fcd.control.lqi`).
    """

    q_diag: tuple[float, ...]
    r_diag: tuple[float, ...]
    integrate: tuple[str, ...] | None = None
    feedforward: bool = False
    integration_band: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if len(self.r_diag) != 4:
            raise ParameterError("lqi.r_diag", self.r_diag, "four positive numbers (one per input)")
        for i, q in enumerate(self.q_diag):
            if isinstance(q, bool) or not isinstance(q, (int, float)) or not math.isfinite(q) or q < 0:
                raise ParameterError(f"lqi.q_diag[{i}]", q, "a finite number >= 0")
        for i, r in enumerate(self.r_diag):
            _positive(f"lqi.r_diag[{i}]", r)


@dataclass(frozen=True)
class HinfWeights:
    """Parameters of W_s and W_k (eq. 4.28).

    Each must be a finite number > 0 (not a bool), else
    :class:`fcd.errors.ParameterError` names it as ``hinf.<field>``.
    """

    ws_rads: float   # w_s: keeps W_s's pole off the origin [rad/s]
    ms: float        # M_s: low-frequency bound on the sensitivity
    ck: float        # c_k: places W_k's pole above the bandwidth
    mk: float        # M_k: low-frequency bound on the control sensitivity
    wk_rads: float   # w_k: W_k's zero [rad/s]

    def __post_init__(self) -> None:
        for name in ("ws_rads", "ms", "ck", "mk", "wk_rads"):
            _positive(f"hinf.{name}", getattr(self, name))


@dataclass(frozen=True)
class TwoDofHinfWeights:
    """Weights of the two-degree-of-freedom signal-based problem (:mod:`fcd.control.hinf_two_dof`).

    Per-output tuples follow the mode's weighted outputs
    (:data:`fcd.control.hinf_synthesis.WEIGHTED_OUTPUTS`) or all its outputs, per-input
    tuples the four inputs [T, tau_psi, tau_theta, tau_phi] (an input the mode's
    model cannot move, stabilize's T, is left out of the synthesis).

    Attributes
    ----------
    sensitivity : HinfWeights
        W_s (``ws_rads``, ``ms``) on the model-following error and W_k (``ck``,
        ``mk``, ``wk_rads``) on each input, the thesis's forms (eq. 4.28).
    reference_rads : tuple of float
        Per weighted output, the pole omega_m of its reference model [rad/s].
    reference_order : tuple of int
        Per weighted output, the model's order q (relative degree q, or q - 1 with lead).
    reference_lead : tuple of float
        Per weighted output, kappa in M = (1 + kappa q s / omega_m) / (1 + s / omega_m)^q:
        0 for a model without overshoot, 1 for one without lag on a ramp.
    matching_weight : float
        rho, the static weight on the model-following error (besides W_s's).
    disturbance_scale : tuple of float
        W_d per input: the size of a disturbance at the plant's input [N, N m, N m, N m].
    wind_force_n : float
        W_d of horizontal forces on the vehicle [N] (GNSS modes; 0 elsewhere).
    noise_scale : tuple of float
        Per output, the high-frequency level of W_n = n s / (s + noise_corner_rads) [m or rad].
    noise_corner_rads : float
        W_n's corner [rad/s]: below it, an error in y is a bias the loop must follow, not noise.
    rate_leak_rads : float
        The controller sees positions and heading through e and through the leaky
        integral of their rates, with this leak [rad/s] (:mod:`fcd.control.hinf_two_dof`).
    hsv_tolerance : float
        Balanced truncation of the controller's modes faster than
        :data:`fcd.control.hinf_two_dof.SLOW_MODE_RADS` keeps 2 * sum(dropped HSVs) <= this * the largest.
    rate_lead : tuple of bool, optional
        Per weighted output: whether the controller follows r + tau r', r' the
        reference's own rate and tau = (1 - kappa) q / omega_m the lag of its
        reference model on a ramp (:mod:`fcd.control.hinf_two_dof`, "rate lead"); the model
        then needs no lead of its own, so a step of r or of the estimate gets none.
        ``None``: no output leads.
    rate_noise_scale : tuple of float, optional
        Per output, the level of a flat W_n on its rate [m/s or rad/s]: the
        controller then also measures the Kalman filter's rate estimates (the
        output's rate among the mode's states, as the LQI does) with this noise, so
        that the attitude loop can be stiff on an angle and its rate while the
        position and velocity feedback stays gentle (:mod:`fcd.control.hinf_two_dof`,
        "Measured rates").  ``None``: the controller measures the outputs only.
    input_sensitivity_weight : tuple of float, optional
        Per input [T, tau_psi, tau_theta, tau_phi], w_i >= 0 on the plant's whole
        input u + W_d d scaled by 1 / W_d, which bounds the input sensitivity
        |(S_i)_jj| <= gamma / w_i, hence each input's loop-at-a-time modulus margin
        (:mod:`fcd.control.hinf_two_dof`, "Measured rates"); 0 leaves an input out.
        ``None``: no such weight.
    """

    sensitivity: HinfWeights
    reference_rads: tuple[float, ...]
    reference_order: tuple[int, ...]
    reference_lead: tuple[float, ...]
    matching_weight: float
    disturbance_scale: tuple[float, ...]
    wind_force_n: float
    noise_scale: tuple[float, ...]
    noise_corner_rads: float = 1.0
    rate_leak_rads: float = 1e-2
    hsv_tolerance: float = 1e-3
    rate_lead: tuple[bool, ...] | None = None
    rate_noise_scale: tuple[float, ...] | None = None
    input_sensitivity_weight: tuple[float, ...] | None = None
    motor_time_constant_s: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.reference_rads)
        if (isinstance(self.motor_time_constant_s, bool) or not isinstance(self.motor_time_constant_s, (int, float))
                or not 0.0 <= self.motor_time_constant_s <= 0.2):
            raise ParameterError("hinf.motor_time_constant_s", self.motor_time_constant_s, "a number in 0..0.2 s")
        if self.rate_noise_scale is not None:
            if len(self.rate_noise_scale) != len(self.noise_scale):
                raise ParameterError("hinf.rate_noise_scale", self.rate_noise_scale,
                                     "one number > 0 per output, as noise_scale")
            for i, v in enumerate(self.rate_noise_scale):
                _positive(f"hinf.rate_noise_scale[{i}]", v)
        if self.input_sensitivity_weight is not None and (
                len(self.input_sensitivity_weight) != 4
                or not all(not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and v >= 0
                           for v in self.input_sensitivity_weight)):
            raise ParameterError("hinf.input_sensitivity_weight", self.input_sensitivity_weight,
                                 "four finite numbers >= 0 (one per input)")
        if self.rate_lead is not None and (len(self.rate_lead) != n
                                           or not all(isinstance(v, bool) for v in self.rate_lead)):
            raise ParameterError("hinf.rate_lead", self.rate_lead, "one bool per weighted output")
        if not (len(self.reference_order) == len(self.reference_lead) == n) or n == 0:
            raise ParameterError("hinf.reference", (self.reference_rads, self.reference_order, self.reference_lead),
                                 "three tuples of the same length, one entry per weighted output")
        for i, (w, q, k) in enumerate(zip(self.reference_rads, self.reference_order, self.reference_lead)):
            _positive(f"hinf.reference_rads[{i}]", w)
            if isinstance(q, bool) or not isinstance(q, int) or q < 1:
                raise ParameterError(f"hinf.reference_order[{i}]", q, "an integer >= 1")
            if isinstance(k, bool) or not isinstance(k, (int, float)) or not 0.0 <= k <= 1.0:
                raise ParameterError(f"hinf.reference_lead[{i}]", k, "a number in 0..1")
        if len(self.disturbance_scale) != 4:
            raise ParameterError("hinf.disturbance_scale", self.disturbance_scale, "four numbers > 0 (one per input)")
        for i, v in enumerate(self.disturbance_scale):
            _positive(f"hinf.disturbance_scale[{i}]", v)
        for i, v in enumerate(self.noise_scale):
            _positive(f"hinf.noise_scale[{i}]", v)
        for name in ("matching_weight", "wind_force_n"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ParameterError(f"hinf.{name}", value, "a finite number >= 0")
        for name in ("noise_corner_rads", "rate_leak_rads", "hsv_tolerance"):
            _positive(f"hinf.{name}", getattr(self, name))


#: Eq. 4.32, 4.37, 4.41.  One deviation, in the GNSS modes: eq. 4.41 integrates all six
#: outputs (x y z psi theta phi) with four inputs, and that augmented system is not
#: stabilizable (PBH rank 16 < 18 at z = 1: four inputs cannot hold six integrals),
#: so no LQI with those weights exists.  We integrate x, y, z and psi with the
#: thesis's weights for them (10 10 10 10) and drop the theta and phi integrals (40 40);
#: theta and phi keep their proportional weights.
#: ``THESIS_LQI_AS_PRINTED["gnss"]`` keeps the printed form, which the design refuses.
THESIS_LQI: dict[str, LqiWeights] = {
    "stabilize": LqiWeights((1, .1, 1, .1, 1, .1, 10, 40, 40), (3, 3, 3, 3)),
    "althold": LqiWeights((1, .1, 1, .1, 1, .1, 1, .1, 10, 10, 40, 40), (3, 3, 3, 3)),
    "gnss": LqiWeights((1, .1) * 6 + (10, 10, 10, 10), (3, 3, 3, 3), integrate=("x", "y", "z", "psi")),
}
THESIS_LQI_AS_PRINTED: dict[str, LqiWeights] = {
    **THESIS_LQI,
    "gnss": LqiWeights((1, .1) * 6 + (10, 10, 10, 10, 40, 40), (3, 3, 3, 3)),
}

#: Eq. 4.33, 4.38, 4.42.
THESIS_HINF: dict[str, HinfWeights] = {
    "stabilize": HinfWeights(ws_rads=22e-7, ms=1e-4, ck=1e3, mk=20.0, wk_rads=50.0),
    "althold": HinfWeights(ws_rads=1e-4, ms=1e-4, ck=1e3, mk=20.0, wk_rads=20.0),
    "gnss": HinfWeights(ws_rads=1e-4, ms=1e-4, ck=1e4, mk=20.0, wk_rads=30.0),
}

#: Ours, chosen by :func:`fcd.control.tuning.tune_lqi` (a grid over scalings of the
#: thesis's weight structure, judged on the linear loop by the scenario each mode
#: flies; tests/test_tuning.py re-runs it and checks it still picks these).
TUNED_LQI: dict[str, LqiWeights] = {
    "stabilize": LqiWeights((1.0, 0.1, 1.0, 0.1, 1.0, 0.1, 40.0, 40.0, 40.0), (0.3, 0.3, 0.3, 0.3)),
    "althold": LqiWeights((10.0, 0.1) + (3.0, 0.1 * 3.0) * 3 + (40.0,) * 4, (0.1, 1.0, 1.0, 1.0)),
    "gnss": LqiWeights((0.1, 1.0) * 3 + (1.0, 0.1) * 3 + (0.01,) * 4, (0.3, 0.3, 0.3, 0.3),
                       integrate=("x", "y", "z", "psi"), feedforward=True, integration_band=(0.2, 0.2, 0.2, 0.1)),
}
#: Ours: the two-degree-of-freedom problem of :mod:`fcd.control.hinf_two_dof` with the weights
#: :func:`fcd.control.tuning.tune_hinf` picks (a grid of 8, 12 and 8 candidates judged on
#: the linear loop; tests/test_hinf_tuned.py re-runs it and checks it still picks these).
#: W_k is the thesis's per mode; W_s keeps the thesis's form with its pole at 1e-3 rad/s.
#: Every design measures the Kalman filter's rates (``rate_noise_scale``) and weights the
#: input sensitivity of the torques (``input_sensitivity_weight``), Alt Hold's thrust's too:
#: they trim the torque of a 3 cm centre-of-gravity offset (fcd.control.tuning.CG_OFFSET_M)
#: with at most 0.08 rad of tilt in stabilize and althold, where the designs that measured
#: the outputs only tilted 0.95 and 0.42 rad.  Every design is synthesized for motors that
#: lag by 25 ms (``motor_time_constant_s``): designed for none, the loops lost stability
#: at 28 ms (stabilize), 25 ms (althold) and 38 ms (gnss); designed for 25 ms they hold to
#: 70, 68 and 72 ms, and every vehicle of fcd.control.tuning.VEHICLE_INPUT_GAINS x
#: MOTOR_TIME_CONSTANTS_S (0 to 50 ms) is stable.
TUNED_HINF: dict[str, TwoDofHinfWeights] = {
    "stabilize": TwoDofHinfWeights(
        sensitivity=HinfWeights(ws_rads=1e-3, ms=1e-3 / 8.0, ck=1e3, mk=20.0, wk_rads=50.0),
        reference_rads=(7.5, 12.0, 12.0), reference_order=(3, 3, 3), reference_lead=(0.0, 0.0, 0.0),
        matching_weight=10.0, disturbance_scale=(1.0, 0.3, 0.3, 0.3), wind_force_n=0.0,
        noise_scale=(0.2, 0.2, 0.2), rate_noise_scale=(0.05, 0.05, 0.05), input_sensitivity_weight=(0.0, 0.3, 0.3, 0.3),
        motor_time_constant_s=0.025),
    "althold": TwoDofHinfWeights(
        sensitivity=HinfWeights(ws_rads=1e-3, ms=1e-3 / 4.0, ck=1e3, mk=20.0, wk_rads=20.0),
        reference_rads=(3.0, 7.5, 10.0, 10.0), reference_order=(3, 3, 3, 3), reference_lead=(0.0, 0.0, 0.0, 0.0),
        matching_weight=10.0, disturbance_scale=(3.0, 0.3, 0.3, 0.3), wind_force_n=0.0,
        noise_scale=(0.15, 0.2, 0.2, 0.2), rate_noise_scale=(0.1, 0.05, 0.05, 0.05),
        input_sensitivity_weight=(0.3, 0.3, 0.3, 0.3), motor_time_constant_s=0.025),
    "gnss": TwoDofHinfWeights(
        sensitivity=HinfWeights(ws_rads=1e-3, ms=1e-3 / 4.0, ck=1e4, mk=20.0, wk_rads=30.0),
        reference_rads=(2.0, 2.0, 3.0, 7.5), reference_order=(3, 3, 3, 3), reference_lead=(0.0, 0.0, 0.0, 0.0),
        matching_weight=10.0, disturbance_scale=(1.0, 0.1, 0.1, 0.1), wind_force_n=1.0,
        noise_scale=(0.3, 0.3, 0.05, 0.01, 0.05, 0.05), rate_lead=(True, True, False, False),
        rate_noise_scale=(1.0, 1.0, 0.1, 0.05, 0.05, 0.05), input_sensitivity_weight=(0.0, 0.3, 0.3, 0.3),
        motor_time_constant_s=0.025),
}
