"""H-infinity design per mode (thesis 4.2.2, 4.3): the thesis's mixed-sensitivity problem or our tuned one.

:func:`design_hinf` (and :func:`hinf_from_model`, for a built mode model) designs
with the weights it is given: :class:`~fcd.control.weights.HinfWeights` pose the
thesis's mixed-sensitivity problem (:mod:`fcd.control.hinf_mixed_sensitivity`,
``design='thesis'``: its procedure, steps 1-6, and its known limits),
:class:`~fcd.control.weights.TwoDofHinfWeights` our tuned two-degree-of-freedom
signal-based one (:mod:`fcd.control.hinf_two_dof`, ``design='tuned'``: steps
T1-T6, "Rate lead", "Measured rates").  The tools both use (SLICOT's SB10AD and
its rank conditions, the norm, the reduction's HSV rule, SLICOT's BLAS on one
thread) are :mod:`fcd.control.hinf_synthesis`.  This module re-exports the
public names of all three.
"""

from __future__ import annotations

from fcd.control.design import ControllerDesign
from fcd.control.hinf_mixed_sensitivity import (
    BACKOFF,
    HSV_TOLERANCE,
    REGULARIZATION_EPS_RADS,
    check_weighting_bound,
    mixed_sensitivity_from_model,
    mixed_sensitivity_plant,
)
from fcd.control.hinf_synthesis import (
    DISCRETIZATION,
    GAMMA_RTOL,
    THESIS_GAMMAS,
    THESIS_ORDERS,
    WEIGHTED_OUTPUTS,
    hinf_norm,
    synthesis_conditions,
)
from fcd.control.hinf_two_dof import (
    RELATIVE_OUTPUTS,
    SLOW_MODE_RADS,
    TWO_DOF_BACKOFF,
    input_loop_margins,
    two_dof_from_model,
    two_dof_plant,
)
from fcd.control.weights import THESIS_HINF, HinfWeights, TwoDofHinfWeights
from fcd.models.reduced import SAMPLE_TIME_S, ModeModel, reduced_model
from fcd.models.vehicle import VehicleParameters

__all__ = [
    "REGULARIZATION_EPS_RADS", "BACKOFF", "HSV_TOLERANCE", "WEIGHTED_OUTPUTS", "THESIS_ORDERS",
    "THESIS_GAMMAS", "DISCRETIZATION", "RELATIVE_OUTPUTS", "SLOW_MODE_RADS", "GAMMA_RTOL", "TWO_DOF_BACKOFF",
    "mixed_sensitivity_plant", "two_dof_plant", "hinf_norm", "synthesis_conditions", "check_weighting_bound",
    "hinf_from_model", "two_dof_from_model", "input_loop_margins", "design_hinf",
]


def hinf_from_model(model: ModeModel, weights: HinfWeights | TwoDofHinfWeights,
                    regularization: float | None = None, reduce: bool = True,
                    backoff: float = BACKOFF, hsv_tolerance: float = HSV_TOLERANCE,
                    weighted_outputs: tuple[str, ...] | None = None) -> ControllerDesign:
    """Design the H-infinity controller for an already built mode model (module docstring).

    :class:`~fcd.control.weights.HinfWeights` go to
    :func:`~fcd.control.hinf_mixed_sensitivity.mixed_sensitivity_from_model`,
    :class:`~fcd.control.weights.TwoDofHinfWeights` to :func:`two_dof_from_model`
    (``regularization``, ``reduce``, ``backoff`` and ``hsv_tolerance`` belong to the
    thesis's problem and are then ignored).

    Raises
    ------
    DesignError
        As the design it goes to raises (those functions' docstrings).
    """
    if isinstance(weights, TwoDofHinfWeights):
        return two_dof_from_model(model, weights, weighted_outputs)
    return mixed_sensitivity_from_model(model, weights, regularization=regularization, reduce=reduce,
                                        backoff=backoff, hsv_tolerance=hsv_tolerance,
                                        weighted_outputs=weighted_outputs)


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
    >>> import numpy as np
    >>> d = design_hinf("stabilize")
    >>> d.report["gamma_normalized"] < 1, d.report["closed_loop_pole_max_abs"] < 1
    (True, True)
    >>> bool(np.all(d.c_c[0] == 0) and np.all(d.b_c[:, 3:] == 0))
    True
    """
    model = reduced_model(mode, vehicle or VehicleParameters(), sample_time_s=sample_time_s)
    return hinf_from_model(model, weights or THESIS_HINF[mode], regularization=regularization, reduce=reduce,
                           backoff=backoff, hsv_tolerance=hsv_tolerance, weighted_outputs=weighted_outputs)
