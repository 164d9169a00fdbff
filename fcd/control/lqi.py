"""LQI design per mode (thesis 4.2.1, eq. 4.20-4.24) on the ZOH-discretized mode model.

The integral of the tracking error is discretized as x_i[k+1] = x_i[k] + t_k e[k]
(e = r - y, eq. 4.20), the augmented system (eq. 4.22-4.23) is solved as a
discrete LQR with the diagonal Q and R (python-control ``dlqr``), and the gain
K = [K_lqr K_i] (eq. 4.24) is packed into the common controller form of
:mod:`fcd.control.design`: du = -K_lqr x_hat - K_i x_i, so the reference enters
through the integrator alone (Fig. 4.1).  With ``weights.feedforward`` the
reference state also passes through K_lqr (F_c = K_lqr, the state error of eq.
4.19), so a moving reference is followed without waiting for the integrator; the
thesis's weights with feedforward raise the stabilize overshoot from 2 % to about
27 %, so the thesis's designs keep its structure and only tuned ones use it.
"""

from __future__ import annotations

import time

import control
import numpy as np

from fcd.control.design import ControllerDesign, DesignError, check_design
from fcd.control.weights import THESIS_LQI, LqiWeights
from fcd.models.reduced import SAMPLE_TIME_S, ModeModel, reduced_model
from fcd.models.vehicle import VehicleParameters

__all__ = ["design_lqi", "lqi_from_model"]


def lqi_from_model(model: ModeModel, weights: LqiWeights) -> ControllerDesign:
    """Design the LQI for an already built mode model.

    Raises
    ------
    DesignError
        Unknown integrated outputs or a wrong number of weights; an augmented system
        that is not stabilizable, or weights that leave one of its modes unweighted
        (then the Riccati equation has no stabilizing solution: both tested by PBH);
        the Riccati solver failing; an unstable closed loop.
    """
    started = time.perf_counter()
    a, b, c = (np.asarray(m) for m in (model.discrete.A, model.discrete.B, model.discrete.C))
    n_x, n_y = a.shape[0], c.shape[0]
    t_k = model.sample_time_s
    integrated = weights.integrate or model.output_names
    unknown = [name for name in integrated if name not in model.output_names]
    if unknown:
        raise DesignError(model.mode, "lqi", f"cannot integrate {', '.join(unknown)}: "
                                             f"the outputs are {', '.join(model.output_names)}")
    rows = [model.output_names.index(name) for name in integrated]
    n_i = len(rows)
    if len(weights.q_diag) != n_x + n_i:
        raise DesignError(model.mode, "lqi", f"Q needs {n_x + n_i} diagonal entries ({n_x} states, then "
                                             f"{n_i} integrals), got {len(weights.q_diag)}")
    pick = np.eye(n_y)[rows]  # integrated outputs out of e
    c_i = pick @ c
    a_aug = np.block([[a, np.zeros((n_x, n_i))], [-t_k * c_i, np.eye(n_i)]])
    b_aug = np.vstack([b, np.zeros((n_i, b.shape[1]))])
    # The Riccati equation has a stabilizing solution exactly when (A, B) is stabilizable and
    # (Q^1/2, A) detectable.  Every eigenvalue of the augmented system is at z = 1 (the hover
    # model's chains of integrators, ZOH, and the integrals), so the PBH tests there decide both.
    n = n_x + n_i
    stabilizable = int(np.linalg.matrix_rank(np.hstack([a_aug - np.eye(n), b_aug])))
    if stabilizable < n:
        raise DesignError(model.mode, "lqi", f"the augmented system is not stabilizable (PBH rank "
                                             f"{stabilizable} < {n} at z = 1): {n_i} integrals with "
                                             f"{b.shape[1]} inputs")
    detectable = int(np.linalg.matrix_rank(np.vstack([a_aug - np.eye(n), np.diag(np.sqrt(weights.q_diag))])))
    if detectable < n:
        raise DesignError(model.mode, "lqi", f"Q leaves a mode of the augmented system unweighted (PBH rank "
                                             f"{detectable} < {n} at z = 1): the Riccati equation has no "
                                             "stabilizing solution; weight every integral and every position "
                                             "or angle the mode holds")
    try:
        gain, _, _ = control.dlqr(a_aug, b_aug, np.diag(weights.q_diag), np.diag(weights.r_diag), method="scipy")
    except (ValueError, ArithmeticError) as exc:  # scipy's solver failing in its arithmetic (LinAlgError too)
        raise DesignError(model.mode, "lqi", f"discrete Riccati equation: {exc}") from exc
    gain = np.asarray(gain)
    k_x, k_i = gain[:, :n_x], gain[:, n_x:]
    design = ControllerDesign(
        mode=model.mode, controller="lqi",
        a_c=np.eye(n_i),
        b_c=np.hstack([t_k * pick, np.zeros((n_i, n_x))]),
        c_c=-k_i,
        d_c=np.hstack([np.zeros((b.shape[1], n_y)), -k_x]),
        sample_time_s=t_k, state_names=model.state_names, output_names=model.output_names,
        f_c=k_x.copy() if weights.feedforward else None,
        integration_band=_band(weights, model.output_names, integrated, model.mode),
    )
    poles = check_design(design, model)
    report = {
        "q_diag": list(map(float, weights.q_diag)),
        "r_diag": list(map(float, weights.r_diag)),
        "order": n_i,
        "integrated_outputs": list(integrated),
        "feedforward": weights.feedforward,
        "integration_band": None if weights.integration_band is None else list(weights.integration_band),
        "gain_lqr": k_x.tolist(),
        "gain_integral": k_i.tolist(),
        "closed_loop_pole_max_abs": float(np.abs(poles).max()),
        "closed_loop_poles": [[float(p.real), float(p.imag)] for p in poles],
        "design_time_s": time.perf_counter() - started,
    }
    return ControllerDesign(**{**design.__dict__, "report": report})


def _band(weights: LqiWeights, outputs: tuple[str, ...], integrated, mode: str) -> np.ndarray | None:
    if weights.integration_band is None:
        return None
    if len(weights.integration_band) != len(integrated):
        raise DesignError(mode, "lqi", f"integration_band needs {len(integrated)} entries, "
                                       f"got {len(weights.integration_band)}")
    band = np.full(len(outputs), np.inf)
    for name, width in zip(integrated, weights.integration_band):
        band[outputs.index(name)] = width
    return band


def design_lqi(mode: str, vehicle: VehicleParameters | None = None, weights: LqiWeights | None = None,
               sample_time_s: float = SAMPLE_TIME_S) -> ControllerDesign:
    """LQI for ``mode`` with the thesis's weights unless others are given.

    Examples
    --------
    >>> d = design_lqi("stabilize")
    >>> d.order, d.report["closed_loop_pole_max_abs"] < 1
    (3, True)
    """
    model = reduced_model(mode, vehicle or VehicleParameters(), sample_time_s=sample_time_s)
    return lqi_from_model(model, weights or THESIS_LQI[mode])
