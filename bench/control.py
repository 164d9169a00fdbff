"""Benchmarks of the control core: ``control-step``, ``closed-loop`` and ``design``."""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from bench.registry import benchmark, percentile_us

#: Targets from the control-core issue.
TARGET_STEP_P99_US = 100.0
TARGET_CLOSED_LOOP_RTF = 50.0
TARGET_COLD_DESIGN_S = 5.0
TARGET_CACHED_DESIGN_MS = 50.0

MODES = ("stabilize", "althold", "gnss")
CONTROLLERS = ("lqi", "hinf")


@benchmark("control-step", "per-period cost of Kalman filter + controller + mixer, per mode and controller")
def control_step(seconds: float | None = None) -> dict:
    from fcd.control.designer import design_controller
    from fcd.control.runtime import LinearController
    from fcd.mixing.mixer import Mixer, compensate_thrust
    from fcd.models.linearization import STATE_NAMES, hover_input
    from fcd.models.vehicle import VehicleParameters
    from sitl.scenarios.closed_loop import KalmanEstimator
    from sitl.plant.dynamics import Plant
    from sitl.sensors.suite import SensorSuite
    from sitl.simulation import Simulation

    periods = int((10.0 if seconds is None else seconds) * 100)
    vehicle = VehicleParameters()
    mixer = Mixer(vehicle)
    u_bar = hover_input(vehicle)
    figures: dict = {}
    worst = 0.0
    for mode in MODES:
        for kind in CONTROLLERS:
            design = design_controller(mode, kind, vehicle)
            controller = LinearController(design)
            index = np.array([STATE_NAMES.index(n) for n in design.state_names])
            x0 = np.zeros(12)
            x0[4] = 5.0
            simulation = Simulation(Plant(vehicle, initial_state=x0), SensorSuite("thesis-phone"))
            estimator = KalmanEstimator(vehicle, simulation)
            reference = np.zeros(12)
            reference[4] = 5.0
            costs = np.empty(periods)
            du = np.zeros(4)
            clock = time.perf_counter
            for k in range(periods):
                samples = simulation.advance(0.01)
                t0 = clock()
                x_hat = estimator.estimate(du, samples)
                du = controller.step(reference[index], x_hat[index])
                u = u_bar + du
                u[0] = compensate_thrust(u[0], x_hat[8], x_hat[10])
                mix = mixer.mix(u)
                costs[k] = clock() - t0
                simulation.plant.set_motor_commands(mix.motor_command)
            p99 = percentile_us(costs, 99)
            figures[f"{mode}_{kind}_p50_us"] = percentile_us(costs, 50)
            figures[f"{mode}_{kind}_p99_us"] = p99
            worst = max(worst, p99)
    figures["worst_p99_us"] = worst
    figures["target_p99_us"] = TARGET_STEP_P99_US
    figures["met"] = bool(worst <= TARGET_STEP_P99_US)
    return figures


@benchmark("closed-loop", "real-time factor of the gnss-square scenario (plant, sensors, Kalman, controller, mixer)")
def closed_loop(seconds: float | None = None) -> dict:
    from sitl.scenarios.library import SCENARIO_SPECS
    from sitl.scenarios.flights import run_scenario

    figures: dict = {}
    sim_s = SCENARIO_SPECS["gnss-square"].duration_s * 2  # the run and its calm twin
    for kind in CONTROLLERS:
        run_scenario("gnss-square", kind, noise="thesis-phone")  # designs into the cache
        t0 = time.perf_counter()
        run_scenario("gnss-square", kind, noise="thesis-phone")
        figures[f"{kind}_rtf"] = sim_s / (time.perf_counter() - t0)
    figures["target_rtf"] = TARGET_CLOSED_LOOP_RTF
    figures["met"] = bool(min(figures[f"{k}_rtf"] for k in CONTROLLERS) >= TARGET_CLOSED_LOOP_RTF)
    return figures


@benchmark("design", "cold and cached design time of all six controllers")
def design(seconds: float | None = None) -> dict:
    from fcd.control.designer import design_controller
    from fcd.models.reduced import reduced_model

    reduced_model("stabilize")  # load the compiled model outside the timing
    figures: dict = {}
    previous = os.environ.get("FCD_CACHE_DIR")
    with tempfile.TemporaryDirectory() as folder:
        os.environ["FCD_CACHE_DIR"] = folder
        try:
            t0 = time.perf_counter()
            for mode in MODES:
                for kind in CONTROLLERS:
                    t = time.perf_counter()
                    design_controller(mode, kind)
                    figures[f"{mode}_{kind}_cold_s"] = time.perf_counter() - t
            figures["cold_total_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            for mode in MODES:
                for kind in CONTROLLERS:
                    design_controller(mode, kind)
            figures["cached_total_ms"] = (time.perf_counter() - t0) * 1e3
        finally:
            if previous is None:
                os.environ.pop("FCD_CACHE_DIR", None)
            else:
                os.environ["FCD_CACHE_DIR"] = previous
    figures["target_cold_s"] = TARGET_COLD_DESIGN_S
    figures["target_cached_ms"] = TARGET_CACHED_DESIGN_MS
    figures["met"] = bool(figures["cold_total_s"] <= TARGET_COLD_DESIGN_S
                          and figures["cached_total_ms"] <= TARGET_CACHED_DESIGN_MS)
    return figures
