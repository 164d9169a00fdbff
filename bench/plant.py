"""Benchmark ``plant``: the SITL plant's speed, open loop at hover with 1 kHz RK4."""

from __future__ import annotations

import time

import numpy as np

from bench.registry import benchmark, percentile_us
from fcd.models.vehicle import VehicleParameters
from sitl.plant.dynamics import Plant, PlantConfig

#: The plant must run this many times faster than real time on one core (issue target).
TARGET_RTF = 100.0


def _hovering_plant(model: str) -> Plant:
    vehicle = VehicleParameters()
    x0 = np.zeros(12)
    x0[4] = 10.0
    plant = Plant(vehicle, PlantConfig(model=model, rate_hz=1000.0), x0)
    plant.set_motor_commands([vehicle.thrust.command_exact(vehicle.hover_thrust_n / 4.0)] * 4)
    plant.step(1)  # compile (or load the cache) outside the timing
    return plant


@benchmark("plant", "SITL plant real-time factor and per-step cost, open loop at hover, 1 kHz RK4")
def run(seconds: float | None = None) -> dict:
    sim_s = 60.0 if seconds is None else seconds
    figures: dict = {}
    for model, prefix in (("newton-euler", ""), ("euler-lagrange", "el_")):
        plant = _hovering_plant(model)
        # As the closed loop uses it: one call per 100 Hz control period (10 steps).
        periods = int(sim_s * 100)
        t0 = time.perf_counter()
        for _ in range(periods):
            plant.step(10)
        wall = time.perf_counter() - t0
        figures[f"{prefix}rtf"] = sim_s / wall
        # One call per integration step: the per-step cost including the Python call.
        steps = min(int(sim_s * 1000), 20000)
        costs = np.empty(steps)
        clock = time.perf_counter
        for i in range(steps):
            t = clock()
            plant.step(1)
            costs[i] = clock() - t
        figures[f"{prefix}step_p50_us"] = percentile_us(costs, 50)
        figures[f"{prefix}step_p99_us"] = percentile_us(costs, 99)
        figures[f"{prefix}rtf_single_step_calls"] = 1.0 / (1000.0 * float(np.median(costs)))
    figures["sim_s"] = sim_s
    figures["target_rtf"] = TARGET_RTF
    figures["met"] = bool(figures["rtf"] >= TARGET_RTF and figures["el_rtf"] >= TARGET_RTF)
    return figures
