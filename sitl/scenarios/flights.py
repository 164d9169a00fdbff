"""Built-in closed-loop scenarios for ``fcd sim``.

The thesis's scenarios (``stabilize-steps``, ``althold-step``, ``gnss-square``,
described in :mod:`sitl.scenarios.library`) run the full chain: plant, sensors,
Kalman filter, the mode's LQI or H-infinity controller, mixer
(:func:`run_scenario`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from fcd.control.runtime import LinearController
from fcd.control.step_metrics import StepMetrics, step_metrics
from fcd.errors import ParameterError
from fcd.models.linearization import STATE_NAMES
from fcd.models.vehicle import VehicleParameters
from sitl.scenarios.closed_loop import ClosedLoop, ClosedLoopLog, KalmanEstimator, TruthEstimator, kalman_config_for
from sitl.plant.disturbances import Disturbances
from sitl.scenarios.pilot import ThrottlePilot
from sitl.plant.dynamics import Plant, PlantConfig
from sitl.scenarios.library import SCENARIO_SPECS, ScenarioSpec
from sitl.sensors.suite import SensorSuite
from sitl.simulation import Simulation

__all__ = ["ScenarioResult", "SCENARIOS", "run_scenario", "judge", "shortened", "format_table", "plot_result"]


@dataclass
class ScenarioResult:
    """Time histories and figures of one scenario run."""

    name: str
    t_s: np.ndarray
    state: np.ndarray          # (n, 12) thesis state
    reference: np.ndarray      # (n, 12) reference state
    motor_command: np.ndarray  # (n, 4)
    steps: dict[str, StepMetrics]
    saturation_s: float
    settings: dict = field(default_factory=dict)
    passed: bool = True
    failure: str | None = None
    estimate: np.ndarray | None = None  # (n, 12) the estimator's state, where one ran
    recovery_s: float | None = None
    position_error_mean_m: float | None = None
    position_error_max_m: float | None = None
    estimate_error_mean_m: float | None = None     # reference against the estimate (what a flight log shows)
    estimation_error_mean_m: float | None = None   # estimate against the truth
    horizontal_drift_m: float | None = None  # furthest from the start, where the mode holds no horizontal position

    def summary(self) -> dict:
        """The figures as one JSON-ready dict (None where a figure does not apply)."""
        return {
            "scenario": self.name,
            **self.settings,
            "variables": {k: {"settling_s": m.settling_s, "overshoot_pct": m.overshoot_pct,
                              "final_error": m.final_error} for k, m in self.steps.items()},
            "position_error_mean_m": self.position_error_mean_m,
            "position_error_max_m": self.position_error_max_m,
            "estimate_error_mean_m": self.estimate_error_mean_m,
            "estimation_error_mean_m": self.estimation_error_mean_m,
            "horizontal_drift_m": self.horizontal_drift_m,
            "recovery_s": self.recovery_s,
            "saturation_s": self.saturation_s,
            "passed": self.passed,
            "failure": self.failure,
        }


# --- the thesis's scenarios ---------------------------------------------------------------

#: ``kalman``: the thesis's filter (model-driven prediction); ``kalman-imu``: the same
#: filter with the accelerometer in the prediction and the gyroscope as a measurement;
#: ``kalman-ins``: the accelerometer and the gyroscope in the prediction, both biases
#: estimated; ``truth``: none.
ESTIMATORS = ("kalman", "kalman-imu", "kalman-ins", "truth")
_PREDICTION = {"kalman": "thesis", "kalman-imu": "imu", "kalman-ins": "ins"}
#: A scenario whose vehicle tilts further than this has lost control [rad] (57 degrees).
MAX_STABLE_TILT_RAD = 1.0
#: A held position axis further than this from home has diverged [m] (:func:`judge`).
MAX_POSITION_M = 1e3
#: The modes whose scenarios fly with a simulated pilot on the throttle (:mod:`sitl.scenarios.pilot`):
#: Stabilize leaves the thrust to the pilot.
PILOTED_MODES = ("stabilize",)
#: The estimator a design flies with unless told otherwise.
DEFAULT_ESTIMATOR = {"thesis": "kalman", "tuned": "kalman-ins"}


def _flight(spec: ScenarioSpec, design, vehicle: VehicleParameters, noise: str, seed: int, filter_template,
            disturbances: Disturbances, model: str, plant_vehicle: VehicleParameters,
            sensor_biases: bool, learn_hover: bool) -> ClosedLoop:
    """One flight, not yet flown; ``filter_template`` is the Kalman filter to start a copy of, None to fly on the truth."""
    x0 = np.zeros(12)
    x0[0], x0[2], x0[4] = spec.hover_m
    plant = Plant(plant_vehicle, PlantConfig(model=model, disturbances=disturbances), x0)
    plant.set_motor_commands([vehicle.thrust.command_fit(vehicle.hover_thrust_n / 4.0)] * 4)
    simulation = Simulation(plant, SensorSuite(noise, seed=seed, biases=sensor_biases))
    if filter_template is None:
        est = TruthEstimator(simulation)
    else:
        est = KalmanEstimator(vehicle, simulation, template=filter_template)
    pilot = ThrottlePilot(target_alt_m=spec.hover_m[2]) if spec.mode in PILOTED_MODES else None
    return ClosedLoop(simulation, LinearController(design), est, vehicle, spec.reference, spec.duration_s,
                      learn_hover=learn_hover, pilot=pilot)


def fly_with_calm_twin(flight: Callable[[Disturbances], ClosedLoop],
                       disturbances: Disturbances) -> tuple[ClosedLoopLog, ClosedLoopLog]:
    """Fly ``flight(disturbances)`` and its twin ``flight(Disturbances())``; return both logs.

    The two are the same flight until the disturbances first push
    (:attr:`sitl.plant.disturbances.Disturbances.quiet_until_s`), so the twin is the disturbed
    flight copied a control period before that and flown on undisturbed: bit for bit the
    calm flight flown from the start (``tests/test_closed_loop_twin.py``), at a fraction of
    its cost (althold-step's pull comes at 40 of its 60 s).
    """
    import copy

    disturbed = flight(disturbances)
    shared = (disturbances.quiet_until_s - disturbed.simulation.time_s) / disturbed.period_s
    if shared < 1.0:  # pushed from the first sample on (a steady wind): nothing to share
        return disturbed.fly(), flight(Disturbances()).fly()
    disturbed.fly(math.floor(shared) - 1 if math.isfinite(shared) else None)
    calm = copy.deepcopy(disturbed)
    calm.simulation.plant.set_disturbances(Disturbances())
    return disturbed.fly(), calm.fly()


def _recovery_s(spec: ScenarioSpec, disturbed: ClosedLoopLog, calm: ClosedLoopLog) -> float | None:
    if not spec.disturbance_starts_s:
        return None
    idx = [STATE_NAMES.index(v) for v in spec.recovery_variables]
    deviation = np.linalg.norm(disturbed.state[:, idx] - calm.state[:, idx], axis=1)
    t = disturbed.t_s
    worst = 0.0
    starts = list(spec.disturbance_starts_s) + [t[-1] + 1.0]
    for start, following in zip(starts[:-1], starts[1:]):
        window = (t >= start) & (t < following)
        outside = np.flatnonzero(window & (deviation > spec.recovery_band))
        if outside.size == 0:
            continue
        last = outside[-1]
        if last == np.flatnonzero(window)[-1]:
            return None  # never recovered before the next disturbance
        worst = max(worst, float(t[last + 1] - start))
    return worst


def shortened(spec: ScenarioSpec, duration_s: float) -> ScenarioSpec:
    """The scenario cut to its first ``duration_s``: steps and disturbance starts after the cut dropped.

    Examples
    --------
    >>> short = shortened(SCENARIO_SPECS["stabilize-steps"], 12.0)
    >>> short.duration_s, [s.variable for s in short.steps], short.disturbance_starts_s
    (12.0, ['psi'], ())
    """
    if not (np.isfinite(duration_s) and duration_s > 0.0):
        raise ParameterError("duration_s", duration_s, "> 0 s")
    duration_s = min(duration_s, spec.duration_s)
    return replace(spec, duration_s=duration_s,
                   steps=tuple(s for s in spec.steps if s.start_s < duration_s),
                   disturbance_starts_s=tuple(t for t in spec.disturbance_starts_s if t < duration_s))


def run_scenario(name: str, controller: str = "lqi", design: str = "tuned", noise: str = "ideal",
                 seed: int = 0, estimator: str | None = None, vehicle: VehicleParameters | None = None,
                 model: str = "newton-euler", plant_vehicle: VehicleParameters | None = None,
                 disturbances: Disturbances | None = None, duration_s: float | None = None,
                 sensor_biases: bool = True) -> ScenarioResult:
    """Fly one of :data:`sitl.scenarios.library.SCENARIO_SPECS` and measure it.

    Parameters
    ----------
    name : str
        Scenario name.
    controller : {'lqi', 'hinf'}
    design : {'thesis', 'tuned'}
    noise : {'ideal', 'thesis-phone', 'gnss-module'}
    seed : int
        Seeds the sensor noise.
    estimator : {'kalman', 'kalman-imu', 'kalman-ins', 'truth'}, optional
        The thesis's Kalman filter (4.4), the same with the accelerometer in its
        prediction, with the accelerometer and the gyroscope (:data:`ESTIMATORS`), or
        the plant's true state; default per design
        (:data:`DEFAULT_ESTIMATOR`).
    vehicle : VehicleParameters, optional
        The vehicle the controller is designed for and believes in (default:
        the thesis's prototype); also the plant's unless ``plant_vehicle`` is given.
    model : str
        The plant's non-linear model.
    plant_vehicle : VehicleParameters, optional
        The true vehicle the plant flies, when it differs from the controller's
        (robustness campaigns): its motors (thrust scales, lags) and IMU mount too.
    disturbances : Disturbances, optional
        Replace the scenario's own disturbances.
    duration_s : float, optional
        Fly only the scenario's first ``duration_s`` (:func:`shortened`).
    sensor_biases : bool
        Whether the sensors have the noise profile's turn-on biases, drawn from
        ``seed`` (:class:`sitl.sensors.suite.SensorSuite`); False leaves them out.
    """
    from fcd.control.designer import design_controller
    from sitl.sensors.noise import get_profile

    if name not in SCENARIO_SPECS:
        raise ParameterError("scenario", name, "one of " + ", ".join(SCENARIO_SPECS))
    estimator = estimator or DEFAULT_ESTIMATOR.get(design, "kalman")
    if estimator not in ESTIMATORS:
        raise ParameterError("estimator", estimator, "one of " + ", ".join(ESTIMATORS))
    get_profile(noise)
    spec = SCENARIO_SPECS[name]
    if duration_s is not None:
        spec = shortened(spec, duration_s)
    vehicle = vehicle or VehicleParameters()
    plant_vehicle = plant_vehicle or vehicle
    disturbances = spec.disturbances if disturbances is None else disturbances
    ctl_design = design_controller(spec.mode, controller, vehicle, design)
    template = None
    if estimator != "truth":
        # Both flights start the same filter: build it once (12 ms), copy it for each.
        from fcd.estimation.kalman import KalmanFilter

        template = KalmanFilter(vehicle, kalman_config_for(noise, _PREDICTION[estimator]))
    learn_hover = design == "tuned"  # as the daemon does; the thesis flew the configured m g
    log, calm = fly_with_calm_twin(lambda d: _flight(spec, ctl_design, vehicle, noise, seed, template, d, model,
                                                     plant_vehicle, sensor_biases, learn_hover), disturbances)
    result = ScenarioResult(name, log.t_s, log.state, log.reference, log.motor_command, {}, log.saturation_s,
                            settings={"controller": controller, "design": design, "noise": noise, "seed": seed,
                                      "estimator": estimator, "model": model, "frame": vehicle.frame})
    result.estimate = log.estimate
    for step in spec.steps:
        i = STATE_NAMES.index(step.variable)
        result.steps[step.variable] = step_metrics(log.t_s, log.state[:, i], step.start_s,
                                                   step.judge_until_s or step.end_s, step.initial, step.final)
    result.recovery_s = _recovery_s(spec, log, calm)
    window = log.t_s >= (math.inf if spec.track_from_s is None else spec.track_from_s)
    if window.any():  # a flight cut before its tracking starts has no tracking figures
        pos = [0, 2, 4]
        err_truth = np.linalg.norm(log.state[window][:, pos] - log.reference[window][:, pos], axis=1)
        err_est = np.linalg.norm(log.estimate[window][:, pos] - log.reference[window][:, pos], axis=1)
        err_filter = np.linalg.norm(log.estimate[window][:, pos] - log.state[window][:, pos], axis=1)
        result.position_error_mean_m = float(err_truth.mean())
        result.position_error_max_m = float(err_truth.max())
        result.estimate_error_mean_m = float(err_est.mean())
        result.estimation_error_mean_m = float(err_filter.mean())
    held = _held_position_axes(spec, ctl_design.state_names)
    if not {"x", "y"} & set(held):
        result.horizontal_drift_m = float(np.hypot(log.state[:, 0] - spec.hover_m[0],
                                                   log.state[:, 2] - spec.hover_m[1]).max())
    result.passed, result.failure = judge(log.state, held)
    return result


def _held_position_axes(spec: ScenarioSpec, controlled_states) -> tuple[str, ...]:
    """The position axes the scenario's flight holds: its controller's, and the pilot's where one flies."""
    pilot = ThrottlePilot.HOLDS if spec.mode in PILOTED_MODES else ()
    return tuple(a for a in ("x", "y", "z") if a in controlled_states or a in pilot)


def judge(state: np.ndarray, held_axes=("x", "y", "z")) -> tuple[bool, str | None]:
    """Whether a flight kept control, and if not why: on what its mode holds, not on what it leaves free.

    A flight fails if its state leaves the finite numbers or a position axis it
    holds goes further than :data:`MAX_POSITION_M` from home ("diverged"), or if it
    tilts beyond :data:`MAX_STABLE_TILT_RAD` ("lost control").  An axis the mode does
    not hold is not judged: Stabilize and Alt Hold have no horizontal position
    control and the plant no drag, so the speed a tilt transient leaves (a centre of
    gravity off the middle, a weak motor, the attitude steps themselves) carries the
    vehicle away at that speed for ever, as it would a real vehicle whose pilot did
    not correct it; that is the mode doing what it says, and the scenarios report it
    as ``horizontal_drift_m`` instead.

    Parameters
    ----------
    state : ndarray, shape (n, 12)
        The flight's true eq. 2.30 states.
    held_axes : iterable of {'x', 'y', 'z'}
        The position axes the mode (or its pilot) holds.

    Examples
    --------
    >>> drifting = np.zeros((3, 12)); drifting[:, 0] = [0.0, 600.0, 1200.0]  # x, at constant speed
    >>> judge(drifting, held_axes=("z",))
    (True, None)
    >>> judge(drifting)
    (False, 'diverged')
    """
    axes = [STATE_NAMES.index(a) for a in held_axes]
    if not np.all(np.isfinite(state)) or (axes and np.abs(state[:, axes]).max() > MAX_POSITION_M):
        return False, "diverged"
    if np.abs(state[:, [8, 10]]).max() > MAX_STABLE_TILT_RAD:
        return False, f"tilted beyond {MAX_STABLE_TILT_RAD} rad (lost control)"
    return True, None


SCENARIOS: dict[str, Callable[..., ScenarioResult]] = {
    name: (lambda name: lambda **kw: run_scenario(name, **kw))(name) for name in SCENARIO_SPECS}


def format_table(result: ScenarioResult) -> str:
    """The scenario's figures as a table for people."""
    s = result.settings
    settings = ", ".join(f"{k} {v}" for k, v in s.items())
    lines = [f"scenario {result.name}: {settings}"]
    if result.steps:
        lines.append(f"{'variable':<9}{'step':>12}{'settling_s':>12}{'overshoot_%':>13}{'final_error':>13}")
    for name, m in result.steps.items():
        settle = "never" if m.settling_s is None else f"{m.settling_s:.2f}"
        lines.append(f"{name:<9}{f'{m.initial:g} -> {m.final:g}':>12}{settle:>12}"
                     f"{m.overshoot_pct:>13.2f}{m.final_error:>13.4f}")
    for key in ("position_error_mean_m", "position_error_max_m", "estimate_error_mean_m",
                "estimation_error_mean_m", "horizontal_drift_m", "recovery_s"):
        value = getattr(result, key)
        if value is not None:
            lines.append(f"{key:<24}{value:>10.3f}")
    lines.append(f"saturation_s {result.saturation_s:.2f}   result: "
                 + ("PASS" if result.passed else f"FAIL ({result.failure})"))
    return "\n".join(lines)


def plot_result(result: ScenarioResult, path: str) -> None:
    """One panel per variable, references dashed and responses solid (the thesis's style)."""
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = ["x", "y", "z", "psi", "theta", "phi"]
    units = {"x": "m", "y": "m", "z": "m", "psi": "rad", "theta": "rad", "phi": "rad"}
    fig, axes = plt.subplots(len(shown) + 1, 1, figsize=(8, 12), sharex=True)
    for ax, name in zip(axes, shown):
        i = STATE_NAMES.index(name)
        ax.plot(result.t_s, result.reference[:, i], "--", color="tab:red", label="reference")
        ax.plot(result.t_s, result.state[:, i], "-", color="tab:blue", label="response")
        if result.estimate is not None:
            ax.plot(result.t_s, result.estimate[:, i], ":", color="tab:green", label="estimate")
        ax.set_ylabel(f"{name} [{units[name]}]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right")
    for j in range(4):
        axes[-1].plot(result.t_s, result.motor_command[:, j], label=f"M{j + 1}")
    axes[-1].set_ylabel("command [0..255]")
    axes[-1].set_xlabel("t [s]")
    axes[-1].legend(loc="upper right", ncol=4)
    settings = ", ".join(f"{k} {v}" for k, v in result.settings.items() if k in ("controller", "design", "noise"))
    fig.suptitle(f"fcd sim {result.name}" + (f" ({settings})" if settings else ""))
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
