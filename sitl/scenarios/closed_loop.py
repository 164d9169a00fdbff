"""Plant -> sensors -> estimator -> controller -> mixer -> plant, in lockstep, offline.

This is the same chain the daemon will run, with no networking and no clock:
each control period the simulation advances one period, hands the samples it
collected (and the inputs the mixer achieved) to the estimator, the mode's
controller (entered bumplessly from the hover input, as a mode switch would) turns
reference and estimate into du, u = u_bar + du is
thrust-compensated (eq. 2.49) and mixed, and the commands go back to the plant.  The one-period delay between sampling and
actuation is the one a real digital loop has.  In Stabilize a simulated pilot
(:class:`sitl.scenarios.pilot.ThrottlePilot`) may hold the throttle stick, which sets the
thrust as the daemon's Stabilize does (:func:`fcd.modes.stabilize.pilot_thrust_n`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from fcd.control.runtime import POSITION_LEASH_M, LinearController, leash_reference
from fcd.flight.hover_thrust import HoverThrustLearner
from fcd.messages import SensorSample
from fcd.mixing.mixer import Mixer, compensate_thrust
from fcd.modes.base import PilotInput
from fcd.modes.stabilize import pilot_thrust_n
from fcd.models.linearization import STATE_NAMES, hover_input
from fcd.models.vehicle import VehicleParameters
from sitl.scenarios.pilot import ThrottlePilot
from sitl.simulation import Simulation

__all__ = ["Estimator", "TruthEstimator", "KalmanEstimator", "kalman_config_for", "ClosedLoopLog", "ClosedLoop"]


class Estimator(Protocol):
    """What the loop needs of an estimator: the eq. 2.30 state from the applied du and fresh samples."""

    def estimate(self, du: np.ndarray, samples: list[SensorSample]) -> np.ndarray: ...


class TruthEstimator:
    """The plant's true state, for testing controllers without estimation error."""

    def __init__(self, simulation: Simulation) -> None:
        self.simulation = simulation

    def estimate(self, du: np.ndarray, samples: list[SensorSample]) -> np.ndarray:
        """The true eq. 2.30 state now."""
        return self.simulation.plant.thesis_state()


def kalman_config_for(profile, prediction: str = "thesis"):
    """Filter settings for a noise profile, as a user would set them for their sensors.

    The barometer's sigma is the root sum of the profile's white, drift and jump
    errors, the attitude's its white noise (a drift is a bias no filter can see),
    each with a floor so that ``ideal`` sensors do not make the filter rigid.
    """
    from fcd.estimation.kalman import KalmanConfig
    from sitl.sensors.noise import get_profile

    p = get_profile(profile) if isinstance(profile, str) else profile
    baro = float(np.sqrt(p.baro.white_sigma_m ** 2 + p.baro.drift_sigma_m ** 2 + p.baro.jump_sigma_m ** 2))
    attitude = tuple(max(s, 0.001) for s in p.attitude.white_sigma_rad)
    return KalmanConfig(prediction=prediction, baro_sigma_m=max(baro, 0.05), attitude_sigma_rad=attitude)


class KalmanEstimator:
    """The thesis's Kalman filter (:mod:`fcd.estimation.kalman`) fed by the simulated sensors.

    The barometer's ground reference is the pressure at home's ground, as the
    filter would read it on the ground before take-off, so a scenario that starts
    in the air still measures height above home.

    ``template``, a fresh filter for the same vehicle and config, is copied instead
    of building one (12 ms): a scenario flies twice with the same filter settings.
    """

    def __init__(self, vehicle: VehicleParameters, simulation: Simulation, config=None, template=None) -> None:
        import copy

        from fcd.estimation.kalman import KalmanFilter
        from fcd.geodesy.projection import pressure_from_altitude_hpa

        self.simulation = simulation
        if template is not None:
            self.filter = copy.deepcopy(template)
        else:
            self.filter = KalmanFilter(vehicle, config or kalman_config_for(simulation.sensors.profile))
        sensors = simulation.sensors
        self.filter.set_ground_reference(
            pressure_from_altitude_hpa(sensors.home.alt_amsl_m, sensors.sea_level_pressure_hpa))

    def estimate(self, du: np.ndarray, samples: list[SensorSample]) -> np.ndarray:
        """The filter's eq. 2.30 state after this period's samples."""
        return self.filter.step(self.simulation.time_s, du, samples).state


@dataclass
class ClosedLoopLog:
    """Histories of one run, one row per control period."""

    t_s: np.ndarray
    state: np.ndarray        # (n, 12) truth
    estimate: np.ndarray     # (n, 12)
    reference: np.ndarray    # (n, 12)
    u: np.ndarray            # (n, 4) requested inputs, before mixing
    motor_command: np.ndarray  # (n, 4)
    saturated: np.ndarray    # (n,) bool

    @property
    def saturation_s(self) -> float:
        """Time the mixer spent saturated [s]."""
        if len(self.t_s) < 2:
            return 0.0
        return float(self.saturated.sum() * (self.t_s[1] - self.t_s[0]))


class ClosedLoop:
    """One flight in progress: fly it a stretch at a time, copy it to fly on differently.

    Parameters
    ----------
    simulation : Simulation
        Plant and sensors (the truth).
    controller : LinearController
        The mode's controller; its design's sample time is the control period.
    estimator : Estimator
    vehicle : VehicleParameters
        The vehicle the controller believes in (u_bar, mixer); may differ from the plant's.
    reference : callable
        t [s] -> the eq. 2.30 reference state (the mode's states are used).
    duration_s : float
        The whole flight [s]; :attr:`log` has a row per control period of it.
    mixer : Mixer, optional
        Default: ``Mixer(vehicle)`` with the thesis's fitted inverse (eq. 3.6).
    position_leash_m : float
        The controller sees at most this position error per axis
        (:func:`fcd.control.runtime.leash_reference`); the log keeps the
        scenario's own reference.
    learn_hover : bool
        Learn the hover thrust in flight and fly about it, as the daemon does
        (:mod:`fcd.flight.hover_thrust`), where the controller sets the thrust (not
        Stabilize's); off, u_bar is the believed vehicle's m g throughout.
    pilot : ThrottlePilot, optional
        Holds the throttle stick, watching the true altitude and climb rate; the
        stick's thrust replaces the controller's (Stabilize, whose controller has
        no thrust channel), its centre the hover thrust.  None: the controller's thrust.

    Notes
    -----
    The whole loop (plant, sensors and their random streams, estimator, controller,
    learner, pilot and the log so far) is one object graph, so ``copy.deepcopy`` of a
    flight part-way is a second flight that goes on exactly as the first would: a
    scenario's calm twin is the disturbed flight copied where its first disturbance
    starts (:func:`sitl.scenarios.flights.run_scenario`), not flown again from the start.
    """

    def __init__(self, simulation: Simulation, controller: LinearController, estimator: Estimator,
                 vehicle: VehicleParameters, reference: Callable[[float], np.ndarray],
                 duration_s: float, mixer: Mixer | None = None,
                 position_leash_m: float = POSITION_LEASH_M, learn_hover: bool = False,
                 pilot: ThrottlePilot | None = None) -> None:
        self.simulation, self.controller, self.estimator = simulation, controller, estimator
        self.reference, self.position_leash_m, self.pilot = reference, position_leash_m, pilot
        self.period_s = controller.design.sample_time_s
        self.mixer = mixer or Mixer(vehicle)
        self.u_bar = hover_input(vehicle)
        self.hover = HoverThrustLearner(vehicle.hover_thrust_n, 4.0 * vehicle.thrust.max_force_n,
                                        vehicle.gravity_mps2)
        self.hover.start(stored_fraction=0.0,
                         learn=1 if learn_hover and "z" in controller.design.state_names else 0)
        self.index = np.array([STATE_NAMES.index(name) for name in controller.design.state_names])
        n = int(round(duration_s / self.period_s))
        self.log = ClosedLoopLog(np.empty(n), np.empty((n, 12)), np.empty((n, 12)), np.empty((n, 12)),
                                 np.empty((n, 4)), np.empty((n, 4)), np.zeros(n, dtype=bool))
        #: Control periods flown so far.
        self.periods = 0
        self._du_applied = np.zeros(4)
        self._saturated = False
        self._samples = simulation.advance(0.0)

    @property
    def total_periods(self) -> int:
        """Control periods of the whole flight."""
        return len(self.log.t_s)

    def fly(self, periods: int | None = None) -> ClosedLoopLog:
        """Fly ``periods`` more control periods (default: to the flight's end); return the log.

        Rows of periods not yet flown are unset.
        """
        end = self.total_periods if periods is None else min(self.total_periods, self.periods + periods)
        simulation, controller, estimator, reference = self.simulation, self.controller, self.estimator, self.reference
        plant, mixer, hover, pilot, log = simulation.plant, self.mixer, self.hover, self.pilot, self.log
        u_bar, index, period, leash_m = self.u_bar, self.index, self.period_s, self.position_leash_m
        du_applied, saturated, samples = self._du_applied, self._saturated, self._samples
        for k in range(self.periods, end):
            t = simulation.time_s
            x_hat = estimator.estimate(du_applied, samples)
            r = reference(t)
            x_mode = x_hat[index]
            seen = leash_reference(r, x_hat, leash_m)[index]
            if k == 0:
                # Entering the mode in a hover where the estimate says it is: start from the input
                # that holds it there, not from a kick.
                controller.transfer(du_applied, x_mode, x_mode)
            du = controller.step(seen, x_mode, saturated)
            u = u_bar + du
            u[0] += hover.thrust_n - u_bar[0]
            if pilot is not None:
                truth = plant.thesis_state()
                stick = pilot.update(t, alt_m=float(truth[4]), climb_mps=float(truth[5]))
                u[0] = pilot_thrust_n(PilotInput(t, throttle=stick), hover.thrust_n)
            u[0] = compensate_thrust(u[0], x_hat[8], x_hat[10])
            mix = mixer.mix(u)
            saturated = mix.saturated
            hover.update(period, mix.achieved_u[0], x_hat[8], x_hat[10], x_hat[5], r[5], learning=True)
            # The estimator predicts with what the motors will deliver, not with what was asked:
            # the mixer's achieved inputs, the thrust taken back to its vertical part (eq. 2.48).
            du_applied = mix.achieved_u - u_bar
            du_applied[0] = mix.achieved_u[0] * np.cos(x_hat[8]) * np.cos(x_hat[10]) - u_bar[0]
            plant.set_motor_commands(mix.motor_command)
            log.t_s[k] = t
            plant.thesis_state(out=log.state[k])
            log.estimate[k] = x_hat
            log.reference[k] = r
            log.u[k] = u
            log.motor_command[k] = mix.motor_command
            log.saturated[k] = saturated
            samples = simulation.advance(period)
        self.periods = max(self.periods, end)
        self._du_applied, self._saturated, self._samples = du_applied, saturated, samples
        return log

