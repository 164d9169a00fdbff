"""One entry point for every controller design: weights by name, checks, and the cache.

``design_controller(mode, controller, design=...)`` picks the weights (the
thesis's unchanged, or our tuned ones), designs through :mod:`fcd.control.lqi` or
:mod:`fcd.control.hinf`, and keeps the result in the on-disk cache keyed by every
input (:mod:`fcd.control.cache`).  :func:`cached_designs` reads what the cache
holds with numpy alone: the daemon designs the rest in a short-lived process
(:mod:`fcd.control.design_process`), so that it never loads python-control,
scipy.signal or matplotlib.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Sequence

from fcd.control.cache import cached_design, cached_entry, design_key
from fcd.control.design import CONTROLLERS, ControllerDesign
from fcd.control.weights import THESIS_HINF, THESIS_LQI, TUNED_HINF, TUNED_LQI
from fcd.errors import ParameterError
from fcd.models.reduced import MODES, SAMPLE_TIME_S
from fcd.models.vehicle import VehicleParameters

__all__ = ["DESIGNS", "DesignRequest", "weights_for", "design_controller", "design_controllers", "cached_designs"]

#: Named weight sets.
DESIGNS = ("thesis", "tuned")


@dataclasses.dataclass(frozen=True)
class DesignRequest:
    """The inputs of one design: :func:`design_controller`'s arguments but ``use_cache``."""

    mode: str
    controller: str
    vehicle: VehicleParameters | None = None
    design: str = "tuned"
    sample_time_s: float = SAMPLE_TIME_S
    weights: object = None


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
    request, key = _resolved(DesignRequest(mode, controller, vehicle, design, sample_time_s, weights))
    result, hit = cached_design(key, lambda: _compute(request), use_cache)
    return _reported(result, request, hit, started)


def design_controllers(requests: Sequence[DesignRequest], use_cache: bool = True) -> list[ControllerDesign]:
    """Every request's design, in order, as :func:`design_controller` gives it."""
    return [design_controller(**_arguments(request), use_cache=use_cache) for request in requests]


def cached_designs(requests: Sequence[DesignRequest], use_cache: bool = True) -> list[ControllerDesign | None]:
    """What the cache holds for each request (None: nothing; every one without ``use_cache``), read with numpy alone.

    Raises
    ------
    fcd.errors.ParameterError
        As :func:`design_controller`, for the first request with an unknown name.
    """
    started = time.perf_counter()
    resolved = [_resolved(request) for request in requests]
    found = [cached_entry(key) if use_cache else None for _, key in resolved]
    return [None if d is None else _reported(d, r, True, started) for (r, _), d in zip(resolved, found)]


def _arguments(request: DesignRequest) -> dict:
    return {f.name: getattr(request, f.name) for f in dataclasses.fields(request)}


def _resolved(request: DesignRequest) -> tuple[DesignRequest, str]:
    """The request with its vehicle and weights filled in, and its cache key; refuses unknown names."""
    vehicle = request.vehicle or VehicleParameters()
    named = weights_for(request.mode, request.controller, request.design)
    weights = request.weights
    if weights is not None and type(weights) is not type(named):
        raise ParameterError("weights", type(weights).__name__,
                             f"{type(named).__name__} for the {request.design} design")
    request = dataclasses.replace(request, vehicle=vehicle, weights=weights if weights is not None else named)
    key = design_key(mode=request.mode, controller=request.controller, vehicle=vehicle, weights=request.weights,
                     sample_time_s=request.sample_time_s)
    return request, key


def _compute(request: DesignRequest) -> ControllerDesign:
    if request.controller == "lqi":
        from fcd.control.lqi import design_lqi

        return design_lqi(request.mode, request.vehicle, request.weights, request.sample_time_s)
    from fcd.control.hinf import design_hinf

    return design_hinf(request.mode, request.vehicle, request.weights, request.sample_time_s)


def _reported(result: ControllerDesign, request: DesignRequest, hit: bool, started: float) -> ControllerDesign:
    report = {**result.report, "design": request.design, "cached": hit,
              "fetch_time_s": time.perf_counter() - started}
    return ControllerDesign(**{**result.__dict__, "report": report})
