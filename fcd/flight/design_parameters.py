"""Parameters of the controller designs: the physical vehicle, the weights and the controller choice.

A change to any parameter of group ``design`` makes the runtime re-design the
controllers off the control path (:mod:`fcd.daemon.parameter_service`); the new ones are
swapped in only when every design passes its checks.

The weight parameters hold our tuned design's weights (``CTL_DESIGN`` = 1, the
default): the LQI's Q and R diagonals per reduced model, and the H-infinity
W_s / W_k parameters (eq. 4.28) per model.  With ``CTL_DESIGN`` = 0 the thesis's
weights are used unchanged and these parameters are ignored.
"""

from __future__ import annotations

from dataclasses import replace

from fcd.control.weights import TUNED_HINF, TUNED_LQI
from fcd.models.motors import MOTOR_ORDERS
from fcd.models.thrust import ThrustCurve
from fcd.models.vehicle import VehicleParameters
from fcd.params.registry import ParameterSet, declare

__all__ = ["CONTROLLER_KINDS", "DESIGN_NAMES", "MODEL_PREFIX", "vehicle_from_params", "weights_from_params",
           "controller_kind", "design_name", "loop_period_s"]

CONTROLLER_KINDS = ("lqi", "hinf")
DESIGN_NAMES = ("thesis", "tuned")
#: Reduced model -> the letter its weight parameters carry.
MODEL_PREFIX = {"stabilize": "S", "althold": "A", "gnss": "G"}

declare("LOOP_RATE_HZ", int, 100, "Hz", 50, 400, "Control loop rate; the designs are discretized for it.",
        group="restart", user="Advanced")
declare("FRAME", int, 0, "", 0, 1, "Motor geometry: 0 'X' (eq. 2.12), 1 '+' (eq. 2.7).", group="design",
        values={0: "X", 1: "Plus"})
declare("MOT_ORDER", int, 0, "", 0, len(MOTOR_ORDERS) - 1,
        "Motor numbering and spins: 0 ArduCopter's (X: M1 front-right, M2 rear-left, M3 front-left, "
        "M4 rear-right), 1 the thesis's (X: M1 front-left, M2 front-right, M3 rear-right, M4 rear-left); "
        "docs/frames.md.", group="restart", values={0: "ArduCopter", 1: "Thesis"}, user="Advanced")
declare("CTL_TYPE", int, 0, "", 0, 1, "Controller: 0 LQI, 1 H-infinity (bumpless switch in flight).",
        values={0: "LQI", 1: "H-infinity"})
declare("CTL_DESIGN", int, 1, "", 0, 1, "Weights: 0 the thesis's unchanged, 1 ours (the WLQ_/WHI_ parameters).",
        group="design", display_name="Design weights", values={0: "Thesis", 1: "Tuned"})

_DEFAULT = VehicleParameters()
_PHYSICAL = (
    ("VEH_MASS", "mass_kg", "kg", 0.05, 100.0, "Total mass m (thesis Table 3.3)."),
    ("VEH_JXX", "jxx_kgm2", "kg m^2", 1e-5, 10.0, "Moment of inertia about x (thesis Table 3.4)."),
    ("VEH_JYY", "jyy_kgm2", "kg m^2", 1e-5, 10.0, "Moment of inertia about y (thesis Table 3.4)."),
    ("VEH_JZZ", "jzz_kgm2", "kg m^2", 1e-5, 10.0, "Moment of inertia about z (thesis Table 3.4)."),
    ("VEH_ARM", "arm_length_m", "m", 0.02, 5.0, "Arm length L from the centre of gravity to a motor."),
    ("VEH_KM", "yaw_torque_constant_m", "m", 1e-4, 1.0, "K_m in tau_Mi = K_m F_Mi (eq. 2.3, 3.8)."),
)
for _name, _field, _unit, _lo, _hi, _text in _PHYSICAL:
    declare(_name, float, getattr(_DEFAULT, _field), _unit, _lo, _hi, _text, group="design")
_CURVE = (("THR_A", "a_n", "N", "a of eq. 3.5, F = a c^2 + b c + d", "Thrust curve a"),
          ("THR_B", "b_n", "N", "b of eq. 3.5", "Thrust curve b"),
          ("THR_C", "c_n", "N", "the constant of eq. 3.5", "Thrust curve constant"))
for _name, _field, _unit, _text, _title in _CURVE:
    declare(_name, float, getattr(_DEFAULT.thrust, _field), _unit, -10.0, 10.0, _text + " (per motor, c in 0..255).",
            group="design", display_name=_title)


def _weight_name(kind: str, model: str, part: str, i: int) -> str:
    return f"W{'LQ' if kind == 'lqi' else 'HI'}_{MODEL_PREFIX[model]}_{part}{i}"


for _model, _w in TUNED_LQI.items():
    for _i, _q in enumerate(_w.q_diag, 1):
        declare(_weight_name("lqi", _model, "Q", _i), float, _q, "", 0.0, 1e6,
                f"LQI Q diagonal entry {_i} for the {_model} model (eq. 4.32 / 4.37 / 4.41).", group="design")
    for _i, _r in enumerate(_w.r_diag, 1):
        declare(_weight_name("lqi", _model, "R", _i), float, _r, "", 1e-6, 1e6,
                f"LQI R diagonal entry {_i} for the {_model} model.", group="design")
_HINF_FIELDS = (("WS", "ws_rads", "rad/s", "w_s, the pole of W_s"), ("MS", "ms", "", "M_s, W_s's low-frequency bound"),
                ("CK", "ck", "", "c_k, W_k's pole factor"), ("MK", "mk", "", "M_k, W_k's low-frequency bound"),
                ("WK", "wk_rads", "rad/s", "w_k, W_k's zero"))
for _model, _w in TUNED_HINF.items():
    for _part, _field, _unit, _text in _HINF_FIELDS:
        declare(f"WHI_{MODEL_PREFIX[_model]}_{_part}", float, getattr(_w.sensitivity, _field), _unit, 1e-9, 1e9,
                f"H-infinity {_text} (eq. 4.28) for the {_model} model.", group="design")


def vehicle_from_params(params: ParameterSet) -> VehicleParameters:
    """The physical vehicle the parameters describe (raises ParameterError if impossible)."""
    curve = replace(ThrustCurve(), **{field: params[name] for name, field, *_ in _CURVE})
    return replace(_DEFAULT, frame="+" if params["FRAME"] == 1 else "X", motor_order=MOTOR_ORDERS[params["MOT_ORDER"]],
                   thrust=curve,
                   **{field: params[name] for name, field, *_ in _PHYSICAL})


def weights_from_params(params: ParameterSet, model: str, kind: str):
    """The tuned weights of ``model`` and ``kind`` with the parameters' values (None: the thesis's design)."""
    if design_name(params) == "thesis":
        return None
    if kind == "lqi":
        base = TUNED_LQI[model]
        q = tuple(params[_weight_name("lqi", model, "Q", i)] for i in range(1, len(base.q_diag) + 1))
        r = tuple(params[_weight_name("lqi", model, "R", i)] for i in range(1, 5))
        return replace(base, q_diag=q, r_diag=r)
    base = TUNED_HINF[model]
    sensitivity = replace(base.sensitivity, **{field: params[f"WHI_{MODEL_PREFIX[model]}_{part}"]
                                               for part, field, *_ in _HINF_FIELDS})
    return replace(base, sensitivity=sensitivity)


def controller_kind(params: ParameterSet) -> str:
    """The controller kind ``CTL_TYPE`` selects (one of :data:`CONTROLLER_KINDS`)."""
    return CONTROLLER_KINDS[params["CTL_TYPE"]]


def design_name(params: ParameterSet) -> str:
    """The design ``CTL_DESIGN`` selects (one of :data:`DESIGN_NAMES`)."""
    return DESIGN_NAMES[params["CTL_DESIGN"]]


def loop_period_s(params: ParameterSet) -> float:
    """The control period [s] of ``LOOP_RATE_HZ``."""
    return 1.0 / params["LOOP_RATE_HZ"]
