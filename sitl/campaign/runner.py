"""One campaign run: fly a job's scenario with its sampled plant and return a flat row.

The row holds the run's id and identity, its sampled inputs (``in_`` columns), its
metrics, and ``status`` (``ok`` or ``failed``) with ``reason``.  A run that raises,
diverges, loses control or yields a NaN figure is a failed row, never an exception:
the campaign carries on.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

from sitl.campaign.sampling import PER_PART_INPUTS, Job

__all__ = ["METRIC_COLUMNS", "row_columns", "run_job"]

#: The figures of one run; empty where a figure does not apply to the scenario.
#: ``settling_s`` and ``overshoot_pct`` are the worst over the scenario's steps
#: (``settling_s`` empty, and ``settled`` false, if any step never settles).
METRIC_COLUMNS = ("settled", "settling_s", "overshoot_pct", "position_error_mean_m", "position_error_max_m",
                  "recovery_s", "saturation_s", "wall_s")
IDENTITY_COLUMNS = ("run_id", "sample", "scenario", "controller", "design", "status", "reason")


def row_columns(input_names) -> list[str]:
    """The CSV header: identity, status, sampled inputs, metrics.

    Examples
    --------
    >>> row_columns(["mass_kg", "noise"])[:8]
    ['run_id', 'sample', 'scenario', 'controller', 'design', 'status', 'reason', 'in_mass_kg']
    """
    return list(IDENTITY_COLUMNS) + [f"in_{n}" for n in sorted(input_names)] + list(METRIC_COLUMNS)


def _plant_of(inputs: dict, scenario: str):
    """The sampled plant vehicle (with its motors and IMU mount) and disturbances."""
    from fcd.models.vehicle import VehicleParameters
    from sitl.plant.disturbances import Push
    from sitl.scenarios.library import SCENARIO_SPECS

    nominal = VehicleParameters()
    overrides = {k: inputs[k] for k in ("mass_kg", "jxx_kgm2", "jyy_kgm2", "jzz_kgm2", "arm_length_m",
                                        "yaw_torque_constant_m", "cg_offset_x_m", "cg_offset_y_m",
                                        "cg_offset_z_m") if k in inputs}
    if "thrust_scale" in inputs:
        k = float(inputs["thrust_scale"])
        t = nominal.thrust
        overrides["thrust"] = {"a_n": t.a_n * k, "b_n": t.b_n * k, "c_n": t.c_n * k}
    if "motor_time_constant_s" in inputs:
        overrides["motor_time_constant_s"] = float(inputs["motor_time_constant_s"])
    for name, keys in PER_PART_INPUTS.items():
        if all(k in inputs for k in keys):
            overrides[name] = tuple(float(inputs[k]) for k in keys)
    plant = nominal.with_overrides(overrides)
    disturbances = SCENARIO_SPECS[scenario].disturbances
    scale = float(inputs.get("gust_scale", 1.0))
    gusts = disturbances.gusts
    if gusts is not None:
        period = float(inputs.get("gust_period_s", gusts.period_s))
        gusts = replace(gusts, peak_force_enu_n=tuple(scale * f for f in gusts.peak_force_enu_n),
                        period_s=period, duration_s=min(gusts.duration_s, period))
    pushes = tuple(Push(p.start_s, p.duration_s, tuple(scale * f for f in p.force_enu_n),
                        tuple(scale * m for m in p.torque_thesis_nm)) for p in disturbances.pushes)
    disturbances = replace(disturbances, gusts=gusts, pushes=pushes,
                           steady_wind_force_enu_n=tuple(scale * f for f in disturbances.steady_wind_force_enu_n))
    return plant, disturbances


def _metrics(result) -> dict:
    steps = list(result.steps.values())
    settled = all(m.settling_s is not None for m in steps)
    return {
        "settled": settled if steps else None,
        "settling_s": max(m.settling_s for m in steps) if steps and settled else None,
        "overshoot_pct": max(m.overshoot_pct for m in steps) if steps else None,
        "position_error_mean_m": result.position_error_mean_m,
        "position_error_max_m": result.position_error_max_m,
        "recovery_s": result.recovery_s,
        "saturation_s": result.saturation_s,
    }


def run_job(job: Job, simulate=None) -> dict:
    """Fly ``job`` and return its row (see :func:`row_columns`); never raises for a bad run.

    Parameters
    ----------
    job : Job
    simulate : callable, optional
        Stand-in for :func:`sitl.scenarios.flights.run_scenario` (tests).
    """
    if simulate is None:
        from sitl.scenarios.flights import run_scenario as simulate
    inputs = dict(job.inputs)
    row: dict = {"run_id": job.run_id, "sample": job.sample, "scenario": job.scenario,
                 "controller": job.controller, "design": job.design, "status": "ok", "reason": ""}
    row.update({f"in_{k}": v for k, v in inputs.items()})
    row.update({k: None for k in METRIC_COLUMNS})
    start = time.perf_counter()
    try:
        plant, disturbances = _plant_of(inputs, job.scenario)
        result = simulate(job.scenario, controller=job.controller, design=job.design, noise=inputs["noise"],
                          seed=job.noise_seed, estimator=job.estimator, plant_vehicle=plant,
                          disturbances=disturbances, duration_s=job.duration_s,
                          sensor_biases=bool(inputs.get("sensor_biases", True)))
        row.update(_metrics(result))
        if not result.passed:
            row["status"], row["reason"] = "failed", result.failure or "failed its checks"
        else:
            nan = [k for k in METRIC_COLUMNS if isinstance(row[k], float) and not math.isfinite(row[k])]
            if nan:
                row["status"], row["reason"] = "failed", "NaN in " + ", ".join(nan)
    except Exception as exc:  # a run's failure is data, not the campaign's end
        row["status"], row["reason"] = "failed", f"raised {type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - start
    return row
