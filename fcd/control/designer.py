"""One entry point for every controller design: weights by name, checks, and the cache.

``design_controller(mode, controller, design=...)`` picks the weights (the
thesis's unchanged, or our tuned ones), designs through :mod:`fcd.control.lqi` or
:mod:`fcd.control.hinf`, and keeps the result in the on-disk cache keyed by every
input (:mod:`fcd.control.cache`).
"""

from __future__ import annotations

import time

from fcd.control.cache import cached_design, design_key
from fcd.control.design import CONTROLLERS, ControllerDesign
from fcd.control.weights import THESIS_HINF, THESIS_LQI, TUNED_HINF, TUNED_LQI
from fcd.errors import ParameterError
from fcd.models.reduced import MODES, SAMPLE_TIME_S
from fcd.models.vehicle import VehicleParameters

__all__ = ["DESIGNS", "weights_for", "design_controller"]

#: Named weight sets.
DESIGNS = ("thesis", "tuned")


def weights_for(mode: str, controller: str, design: str):
    """The weights of a named design; unknown names raise :class:`ParameterError`."""
    if mode not in MODES:
        raise ParameterError("mode", mode, "one of " + ", ".join(MODES))
    if controller not in CONTROLLERS:
        raise ParameterError("controller", controller, "one of " + ", ".join(CONTROLLERS))
    if design not in DESIGNS:
        raise ParameterError("design", design, "one of " + ", ".join(DESIGNS))
    table = {("lqi", "thesis"): THESIS_LQI, ("lqi", "tuned"): TUNED_LQI,
             ("hinf", "thesis"): THESIS_HINF, ("hinf", "tuned"): TUNED_HINF}[(controller, design)]
    return table[mode]


def design_controller(mode: str, controller: str, vehicle: VehicleParameters | None = None,
                      design: str = "tuned", sample_time_s: float = SAMPLE_TIME_S,
                      use_cache: bool = True, weights=None) -> ControllerDesign:
    """Design (or fetch from the cache) one controller.

    Parameters
    ----------
    mode : {'stabilize', 'althold', 'gnss'}
    controller : {'lqi', 'hinf'}
    vehicle : VehicleParameters, optional
        Default: the thesis's prototype.
    design : {'thesis', 'tuned'}
        Which weights.
    sample_time_s : float
        The control period the design is discretized for [s].
    use_cache : bool
        Read and write the on-disk cache.
    weights : LqiWeights, HinfWeights or TwoDofHinfWeights, optional
        Weights that replace the named design's (a vehicle's parameters); the
        formulation is still the one ``design`` names.

    Returns
    -------
    ControllerDesign
        With ``report["cached"]`` telling whether it came from the cache and
        ``report["fetch_time_s"]`` the time this call took.

    Raises
    ------
    fcd.errors.ParameterError
        An unknown ``mode``, ``controller`` or ``design``, or ``weights`` of
        another type than the named design's (before anything is designed).
    fcd.control.design.DesignError
        If the design itself fails.
    """
    started = time.perf_counter()
    vehicle = vehicle or VehicleParameters()
    named = weights_for(mode, controller, design)
    if weights is not None and type(weights) is not type(named):
        raise ParameterError("weights", type(weights).__name__, f"{type(named).__name__} for the {design} design")
    weights = weights if weights is not None else named
    key = design_key(mode=mode, controller=controller, vehicle=vehicle, weights=weights,
                     sample_time_s=sample_time_s)

    def compute() -> ControllerDesign:
        if controller == "lqi":
            from fcd.control.lqi import design_lqi

            return design_lqi(mode, vehicle, weights, sample_time_s)
        from fcd.control.hinf import design_hinf

        return design_hinf(mode, vehicle, weights, sample_time_s)

    result, hit = cached_design(key, compute, use_cache)
    report = {**result.report, "design": design, "cached": hit, "fetch_time_s": time.perf_counter() - started}
    return ControllerDesign(**{**result.__dict__, "report": report})
