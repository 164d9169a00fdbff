"""The flight core: one call per control period, from sensor samples to motor commands.

:meth:`FlightCore.step` is the whole data flow of docs/architecture.md, pure
and synchronous: samples -> Kalman filter -> failsafes -> mode manager -> the
mode's setpoint -> controller (LQI or H-infinity for the setpoint's reduced
model) -> thrust compensation and mixer -> four 0..255 motor commands.  The
runtime (:mod:`fcd.daemon.runtime`) calls it at the loop rate and calls the
command methods (:meth:`arm`, :meth:`set_mode`, ...) between periods, on the
same thread; tests call both directly in simulated time.

Safety rules kept here:

* disarmed, every motor command is 0 (stopped), whatever else happens;
* armed on the ground and not asked to take off, the motors idle at
  ``MOT_SPIN_ARM`` and the controllers hold no state;
* a mode change refused by the manager leaves the vehicle in its mode;
* every failsafe's action goes through the mode manager, RTL and Brake falling
  back to Land when they cannot be entered;
* the geofence (:mod:`fcd.flight.fence`) is checked on each period's estimate
  before the failsafes, so that a breach acts in the period it is seen.

The GNSS controllers were designed at psi = 0 (eq. 4.40: x'' = g theta,
y'' = g phi); the core hands them position and velocity rotated into the
heading's frame, so they hold at any heading.
"""

from __future__ import annotations

import copy
import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fcd.control.design_process import design_isolated
from fcd.control.designer import DesignRequest
from fcd.control.runtime import LinearController, leash_reference
from fcd.flight.arming import prearm_failures
from fcd.flight.commands import CommandResult, Outcome, Severity
from fcd.flight.design_parameters import (CONTROLLER_KINDS, controller_kind, design_name, loop_period_s,
                                      vehicle_from_params, weights_from_params)
from fcd.flight.failsafe import FailsafeMonitor
from fcd.flight.fence import FenceGeometry, FenceMonitor, FenceStatus
from fcd.flight.health import Health
from fcd.flight.hover_thrust import HoverThrustLearner
from fcd.flight.land_detector import LandDetector
from fcd.flight.response import Response
from fcd.flight.sensor_front_end import CompassCalState, SensorFrontEnd
from fcd.estimation.kalman import EstimateFlag, KalmanConfig, KalmanFilter
from fcd.geodesy.projection import HomeLocation
from fcd.messages import BatterySample, GnssSample, SensorSample
from fcd.mission.fence import validate_fence, validate_rally
from fcd.mission.items import MissionError, MissionItem, validate_mission
from fcd.mixing.mixer import Mixer, compensate_thrust
from fcd.models.linearization import STATE_NAMES, hover_input
from fcd.models.motors import motor_for_test
from fcd.models.reduced import MODES
from fcd.modes import AltHold, Auto, Brake, Circle, Guided, Land, Loiter, ReturnToLaunch, Stabilize
from fcd.modes.circle import YAW_BEHAVIOURS, Orbit
from fcd.modes.base import DX, DY, DZ, PHI, PSI, THETA, X, Y, Z, ModeInputs, PilotInput
from fcd.modes.manager import ModeManager
from fcd.params.registry import ParameterSet, declare

__all__ = ["FlightCore", "CoreOutput", "ControllerBank", "VehicleStatus", "design_bank"]

log = logging.getLogger(__name__)

declare("MOT_SPIN_ARM", float, 20.0, "", 0.0, 80.0, "Motor command (0..255) while armed on the ground.")
declare("MOT_TEST_MAX_S", float, 5.0, "s", 0.5, 30.0, "Longest motor test.")

#: Periods of clamped dt: a late period counts as at most this many periods.
DT_CLAMP_PERIODS = 2.0
#: The filter's input on the ground, motors stopped or idling: no deviation from hover, as the ground and not
#: the thrust balances the weight (KalmanFilter.step).  Thrust zero would make the model predict a free fall,
#: which only the accelerometer corrects: without one the estimate would fall away at g.
_ON_THE_GROUND = np.zeros(4)
_ON_THE_GROUND.flags.writeable = False


@dataclass
class CoreOutput:
    """One period's result, for the actuators, telemetry and the flight log."""

    t_s: float
    armed: bool
    mode: str
    motor_commands: np.ndarray
    estimate: np.ndarray
    reference: np.ndarray
    u: np.ndarray
    saturated: bool
    landed: bool
    health: Health
    #: The mission item Auto flies or will fly next (MISSION_CURRENT).
    mission_seq: int = 0
    #: How many items Auto has reached since the daemon started, and the last few of them (MISSION_ITEM_REACHED).
    mission_reached_total: int = 0
    mission_reached_last: tuple[int, ...] = ()
    #: The receiver's last fix as it came (GPS_RAW_INT), None before the first.
    gnss: GnssSample | None = None
    #: In SITL, the plant's truth at the end of the period (the flight log's SIM_STATE); None on a vehicle.
    sim_truth: object = None
    #: The filter's innovation test ratios of GNSS, barometer and attitude (ESTIMATOR_STATUS; below 1: accepted).
    estimator_test_ratios: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The geofence in this period (FENCE_STATUS, SYS_STATUS's geofence bits).
    fence: FenceStatus = FenceStatus()


@dataclass(frozen=True)
class VehicleStatus:
    """What the links report that the period output does not carry, taken on the control thread.

    Attributes
    ----------
    home_lat_deg, home_lon_deg, home_alt_amsl_m : float
        The vehicle's home (WGS84, altitude above mean sea level [m]).
    home_enu_m : tuple of float
        Home in the estimate's frame [m].
    ground_alt_amsl_m : float
        Altitude of the estimate's zero above mean sea level [m].
    prearm_failures : tuple of str
        Why arming would be refused now (empty: armable).
    position_ok : bool
        The horizontal position is trustworthy.
    arming_checks : bool
        The pre-arm checks run before arming (``ARMING_CHECK`` is not 0).
    accel_position : int
        The position the six-position accelerometer calibration waits for (1..6), 0 for none.
    accel_six_ended : int
        Six-position calibrations ended since the start (a new one: report its result).
    accel_six_result : str
        How the last one ended: 'success', 'failed', or '' before the first.
    compass_cal : CompassCalState
        The compass calibration (MAG_CAL_PROGRESS, MAG_CAL_REPORT).
    """

    home_lat_deg: float
    home_lon_deg: float
    home_alt_amsl_m: float
    home_enu_m: tuple[float, float, float]
    ground_alt_amsl_m: float
    prearm_failures: tuple[str, ...]
    position_ok: bool
    arming_checks: bool = True
    accel_position: int = 0
    accel_six_ended: int = 0
    accel_six_result: str = ""
    compass_cal: CompassCalState = CompassCalState()


ControllerBank = dict[tuple[str, str], LinearController]


def design_bank(params: ParameterSet, use_cache: bool = True) -> ControllerBank:
    """Every (reduced model, controller kind) controller for the parameters; raises DesignError.

    What the design cache lacks is designed in a short-lived process
    (:mod:`fcd.control.design_process`): the flight controller never loads the design libraries.
    """
    vehicle = vehicle_from_params(params)
    requests = [DesignRequest(model, kind, vehicle, design_name(params), loop_period_s(params),
                              weights_from_params(params, model, kind))
                for model in MODES for kind in CONTROLLER_KINDS]
    designs = design_isolated(requests, use_cache)
    return {(r.mode, r.controller): LinearController(d) for r, d in zip(requests, designs)}


@dataclass
class _MotorTest:
    motors: tuple[int, ...]  # motor numbers, in test order
    command: float
    start_s: float
    duration_s: float

    def motor_at(self, t_s: float) -> int | None:
        """The motor spinning at ``t_s``: its number, 0 in the pause between two, None once the test is over."""
        # ArduCopter's rhythm: each motor for the duration, then half of it with all stopped; none after the last.
        index, into_s = divmod(t_s - self.start_s, 1.5 * self.duration_s)
        if index >= len(self.motors) or (index == len(self.motors) - 1 and into_s >= self.duration_s):
            return None
        return self.motors[int(index)] if into_s < self.duration_s else 0


@dataclass
class _Links:
    gcs_heard_s: float | None = None
    pilot: PilotInput | None = None
    battery: BatterySample | None = None
    gnss_fix_s: float = -math.inf
    gnss: GnssSample | None = None
    gateway_heard_s: float = 0.0
    logging_fault: str = ""
    events: deque = field(default_factory=lambda: deque(maxlen=200))


class FlightCore:
    """The flight controller's logic for one vehicle.

    Parameters
    ----------
    params : ParameterSet
    home : HomeLocation
        Origin of the estimator's local frame (the config's home); the vehicle's
        home is set at arming.
    bank : ControllerBank, optional
        Default: designed (or taken from the cache) from ``params``.
    kalman_config : KalmanConfig, optional
        Default: the 'ins' filter (gyro and accelerometer in the prediction, their biases
        estimated) at the loop period.
    sensors : callable, optional
        ``(params, event) -> SensorFrontEnd``: the plausibility checks, calibration
        and attitude source (:mod:`fcd.flight.sensor_front_end`); default the hardware's
        attitude (rotation vector), every sensor watched from its first sample.
    """

    def __init__(self, params: ParameterSet, home: HomeLocation | None = None, bank: ControllerBank | None = None,
                 kalman_config: KalmanConfig | None = None, sensors=None) -> None:
        self.params = params
        self.period_s = loop_period_s(params)
        self.vehicle = vehicle_from_params(params)
        home = home or HomeLocation()
        config = kalman_config or KalmanConfig(prediction="ins", period_s=self.period_s, home=home)
        self.kalman = KalmanFilter(self.vehicle, config)
        self.projection = self.kalman.projection
        self.bank = bank if bank is not None else design_bank(params)
        self.mixer = Mixer(self.vehicle)
        self.u_bar = hover_input(self.vehicle)  # the designs' and the filter's equilibrium (eq. 2.43)
        self.hover = HoverThrustLearner(self.vehicle.hover_thrust_n, 4.0 * self.vehicle.thrust.max_force_n,
                                        self.vehicle.gravity_mps2)
        self.hover.start_from(params)
        #: Called (on the control thread) when the core changed a parameter that is to be stored.
        self.on_params_changed: Callable[[], None] | None = None
        self.modes = ModeManager([Stabilize(), AltHold(), Loiter(), Auto(), Guided(),
                                  ReturnToLaunch(), Land(), Brake(), Circle()])
        self.failsafes = FailsafeMonitor()
        self.land_detector = LandDetector()
        self._accel_lost = False  # the vertical speed estimate is the model's alone (LandDetector)
        self.links = _Links()
        self.armed = False
        self.home_enu_m = np.zeros(3)
        self.home_set = False
        self.mission: list[MissionItem] = []
        #: The geofence and rally lists as accepted (MAVLink mission_type 1 and 2), and the fence they make.
        self.fence_items: list[MissionItem] = []
        self.rally_items: list[MissionItem] = []
        self.fence = FenceMonitor()
        self._rally_enu_m: tuple = ()
        self._controller: LinearController | None = None
        self._transfer_pending = False
        self._du = np.zeros(4)
        self._du_applied = np.zeros(4)
        self._saturated = False
        self._t_s: float | None = None
        self._motor_test: _MotorTest | None = None
        self._estimate = np.zeros(12)
        self._estimate_flags = EstimateFlag.NONE
        self._indices = {model: np.array([STATE_NAMES.index(n) for n in MODES[model][0]]) for model in MODES}
        self.last: CoreOutput | None = None
        self.armed_since_s: float | None = None
        self.sensors: SensorFrontEnd = (sensors or SensorFrontEnd)(params, event=self.event)
        self.sensors.on_ground_pressure = self.kalman.set_ground_reference

    # -- inputs from the links, called between periods -------------------------------------

    def gcs_heard(self, t_s: float) -> None:
        """A ground station's heartbeat arrived."""
        self.links.gcs_heard_s = t_s

    def pilot_input(self, pilot: PilotInput) -> None:
        """Sticks from MANUAL_CONTROL, RC override or a local receiver."""
        values = (pilot.roll, pilot.pitch, pilot.yaw, pilot.throttle)
        if not all(math.isfinite(v) for v in values):
            self.event(Severity.WARNING, "pilot input with a non-finite value ignored")
            return
        self.links.pilot = PilotInput(pilot.t_s, *(min(max(v, -1.0), 1.0) for v in values[:3]),
                                      min(max(pilot.throttle, 0.0), 1.0))

    def logging_status(self, fault: str) -> None:
        """The flight log's state from the I/O side: why it cannot be written ('' when it can)."""
        if fault == self.links.logging_fault:
            return
        self.links.logging_fault = fault
        if fault:
            self.event(Severity.ERROR if self.armed else Severity.WARNING, f"Logging failed: {fault}")
        else:
            self.event(Severity.INFO, "Logging ok")

    def event(self, severity: Severity, text: str) -> None:
        """Record a message for the ground station (STATUSTEXT) and the log."""
        self.links.events.append((self._t_s or 0.0, severity, text))
        log.log(logging.WARNING if severity <= Severity.WARNING else logging.INFO, "%s", text)

    def take_events(self) -> list[tuple[float, Severity, str]]:
        events = list(self.links.events)
        self.links.events.clear()
        return events

    # -- commands ----------------------------------------------------------------------

    def _inputs(self) -> ModeInputs:
        t = self._t_s if self._t_s is not None else 0.0
        return ModeInputs(t, self.period_s, self._estimate.copy(), self._pilot_for(self.modes.current),
                          self.params, self.land_detector.landed, self.position_ok, self.hover.thrust_n,
                          self.home_enu_m.copy(), self._to_local, self._rally_enu_m)

    def _to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        east, north, _ = self.projection.to_local(lat_deg, lon_deg, 0.0)
        return east, north

    @property
    def position_ok(self) -> bool:
        """The horizontal position is trustworthy: aligned filter and a recent 3-D fix."""
        aligned = bool(self._estimate_flags & EstimateFlag.HORIZONTAL_ALIGNED)
        fresh = (self._t_s or 0.0) - self.links.gnss_fix_s <= self.params["FS_GNSS_TIMEOUT"]
        return aligned and fresh

    def health(self) -> Health:
        t = self._t_s or 0.0
        variance = self.kalman.covariance
        pilot = self.links.pilot
        return Health(
            t_s=t,
            estimate_aligned=bool(self._estimate_flags & EstimateFlag.HORIZONTAL_ALIGNED)
            and bool(self._estimate_flags & EstimateFlag.VERTICAL_ALIGNED)
            and bool(self._estimate_flags & EstimateFlag.ATTITUDE_ALIGNED),
            position_sigma_m=float(math.sqrt(max(variance[X, X], variance[Y, Y]))),
            tilt_rad=float(max(abs(self._estimate[THETA]), abs(self._estimate[PHI]))),
            estimator_failed=bool(self._estimate_flags & EstimateFlag.RESET)
            or not bool(np.all(np.isfinite(self._estimate))),
            gnss_fix_age_s=t - self.links.gnss_fix_s,
            gateway_age_s=t - self.links.gateway_heard_s,
            battery_v=self.links.battery.voltage_v if self.links.battery else None,
            gcs_age_s=None if self.links.gcs_heard_s is None else t - self.links.gcs_heard_s,
            rc_age_s=None if pilot is None else t - pilot.t_s,
            throttle=pilot.throttle if pilot is not None else 0.0,
            sensor_faults=tuple(sorted(self.sensors.faults(t).items())),
            logging_fault=self.links.logging_fault,
            fence_breach=self.fence.status.reason,
            fence_outside_m=self.fence.status.outside_m,
            fence_prearm=self.fence.prearm_failure(self.params, self.position_ok),
        )

    def prearm_failures(self) -> list[str]:
        """Every reason arming would be refused now."""
        reasons = prearm_failures(self.health(), self.modes.current, self.params, sorted(self.failsafes.active))
        if self.sensors.calibration is not None:
            reasons.insert(0, f"{self.sensors.calibration.name} calibration running")
        if not self.modes.current.allows_arming:
            reasons.insert(0, f"mode {self.modes.name} does not allow arming")
        return reasons

    def arm(self, force: bool = False) -> Outcome:
        """Arm after the pre-arm checks (``force`` or ``ARMING_CHECK`` = 0 skips them); sets home."""
        if self.armed:
            return Outcome.accepted()
        if self._motor_test is not None:
            return Outcome.denied("motor test running")
        if not force and self.params["ARMING_CHECK"]:
            reasons = self.prearm_failures()
            if reasons:
                self.event(Severity.CRITICAL, "PreArm: " + reasons[0])
                return Outcome.denied(reasons[0])
        self.armed = True
        self.armed_since_s = self._t_s
        self.hover.start_from(self.params)
        self.land_detector = LandDetector() if self.land_detector.landed else self.land_detector
        if not self.home_set:
            self.home_enu_m = self._estimate[[X, Y, Z]].copy()
        self.failsafes.reset()
        self._reset_controller()
        self.modes.current.enter(self._inputs())  # re-initialise the mode's references at the take-off point
        self.event(Severity.INFO, f"armed in {self.modes.name}")
        return Outcome.accepted()

    def disarm(self, reason: str = "commanded", force: bool = False) -> Outcome:
        """Disarm: on the ground always; in the air only with ``force`` (motors stop, it falls)."""
        if not self.armed:
            return Outcome.accepted()
        if not force and not self.land_detector.landed:
            return Outcome.denied("in the air: land first, or force the disarm")
        self.armed = False
        self.armed_since_s = None
        self.home_set = False
        self._reset_controller()
        self.failsafes.reset()
        self.fence.reset()
        self.event(Severity.INFO, f"disarmed: {reason}")
        if self.hover.save(self.params):
            self.event(Severity.INFO, f"hover thrust learned: MOT_THST_HOVER {self.params['MOT_THST_HOVER']:.3f}")
            if self.on_params_changed is not None:
                self.on_params_changed()
        return Outcome.accepted()

    def set_mode(self, name: str, reason: str = "commanded") -> Outcome:
        """Change the flight mode through the manager."""
        if name == self.modes.name:
            return Outcome.accepted()
        refusal = self.modes.set_mode(name, self._inputs(), reason)
        if refusal is not None:
            self.event(Severity.WARNING, f"mode change refused: {refusal}")
            return Outcome.denied(refusal)
        self.event(Severity.INFO, f"mode {name} ({reason})")
        return Outcome.accepted()

    def takeoff(self, altitude_rel_m: float) -> Outcome:
        """Guided take-off to ``altitude_rel_m`` above home (0: ``TKOFF_ALT``)."""
        if altitude_rel_m == 0.0:
            altitude_rel_m = self.params["TKOFF_ALT"]
        if not (math.isfinite(altitude_rel_m) and 1.0 <= altitude_rel_m <= 500.0):
            return Outcome.denied(f"take-off altitude {altitude_rel_m} m outside 1..500 m")
        if self.modes.name != "guided":
            return Outcome.denied("take-off needs Guided mode")
        if not self.armed:
            return Outcome.denied("not armed")
        if not self.land_detector.landed:
            return Outcome.denied("already flying")
        self.modes.current.takeoff(self.home_enu_m[2] + altitude_rel_m)
        return Outcome.accepted()

    def go_to(self, lat_deg: float, lon_deg: float, alt_rel_m: float) -> Outcome:
        """Guided: fly to a WGS84 position at ``alt_rel_m`` above home."""
        try:
            validate_mission([MissionItem(16), MissionItem(16, lat_deg, lon_deg, alt_rel_m)],
                             home=self.home_geodetic()[:2])
        except MissionError as error:
            return Outcome.denied(error.reason)
        if self.modes.name != "guided":
            return Outcome.denied("go-to needs Guided mode")
        if not self.armed or self.land_detector.landed:
            return Outcome.denied("not flying: take off first")
        east, north = self._to_local(lat_deg, lon_deg)
        self.modes.current.go_to((east, north, self.home_enu_m[2] + alt_rel_m))
        return Outcome.accepted()

    def orbit(self, lat_deg: float, lon_deg: float, alt_amsl_m: float, radius_m: float, speed_mps: float,
              yaw_behaviour: int) -> Outcome:
        """MAV_CMD_DO_ORBIT: circle a WGS84 centre in Circle mode (as PX4 flies it).

        NaN picks a default, as the command says: the centre the vehicle's position (or the
        circle's, when circling), the altitude the vehicle's, the radius ``CIRCLE_RADIUS`` and
        the speed ``CIRCLE_RATE``'s.  ``radius_m`` > 0 circles clockwise, < 0 counter-clockwise.
        """
        if not self.armed or self.land_detector.landed:
            return Outcome.denied("Orbit: not flying: take off first")
        if yaw_behaviour not in YAW_BEHAVIOURS:
            return Outcome.denied(f"Orbit: yaw behaviour {yaw_behaviour} not flown: one of "
                                  + ", ".join(f"{k} ({v})" for k, v in YAW_BEHAVIOURS.items()))
        circling = self.modes.modes["circle"].orbit_now if self.modes.name == "circle" else None
        x = self._estimate
        if math.isfinite(lat_deg) and math.isfinite(lon_deg):
            try:
                validate_mission([MissionItem(16), MissionItem(16, lat_deg, lon_deg, 10.0)],
                                 home=self.home_geodetic()[:2])
            except MissionError as error:
                return Outcome.denied(f"Orbit: {error.reason}")
            east, north = self._to_local(lat_deg, lon_deg)
        elif circling is not None:
            east, north = circling.center_enu_m[:2]
        else:
            east, north = float(x[X]), float(x[Y])
        z = alt_amsl_m - self._ground_alt_amsl_m() if math.isfinite(alt_amsl_m) else float(x[Z])
        radius = abs(radius_m) if math.isfinite(radius_m) else self.params["CIRCLE_RADIUS"]
        clockwise = radius_m >= 0.0 if math.isfinite(radius_m) else self.params["CIRCLE_RATE"] >= 0.0
        if math.isfinite(speed_mps) and radius > 0.0:
            rate = abs(speed_mps) / radius
        else:
            rate = abs(math.radians(self.params["CIRCLE_RATE"]))
        self.modes.modes["circle"].orbit(Orbit((east, north, z), radius, rate if clockwise else -rate,
                                               yaw_behaviour))
        if self.modes.name == "circle":
            return Outcome.accepted()
        return self.set_mode("circle", "orbit")

    def go_to_local(self, position_enu_m) -> Outcome:
        """Guided: fly to a position in the estimate's frame [m]."""
        p = np.asarray(position_enu_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)) or p[2] < self.home_enu_m[2]:
            return Outcome.denied("position must be three finite numbers at or above home")
        if self.modes.name != "guided":
            return Outcome.denied("go-to needs Guided mode")
        if not self.armed or self.land_detector.landed:
            return Outcome.denied("not flying: take off first")
        self.modes.current.go_to(p)
        return Outcome.accepted()

    def set_mission(self, items: list[MissionItem]) -> Outcome:
        """Replace the mission after validating every item; a bad item loses nothing."""
        if (refused := _refusal(validate_mission, items, home=self.home_geodetic()[:2])) is not None:
            return refused
        self.mission = list(items)
        self.modes.modes["auto"].load(self.mission)
        return Outcome.accepted()

    def set_fence(self, items: list[MissionItem]) -> Outcome:
        """Replace the geofence list (MAVLink mission_type 1) after validating it; a bad one loses nothing."""
        if (refused := _refusal(validate_fence, items)) is not None:
            return refused
        self.fence.geometry = FenceGeometry.from_items(items, self._to_local)
        self.fence_items = list(items)
        return Outcome.accepted()

    def set_rally(self, items: list[MissionItem]) -> Outcome:
        """Replace the rally points (MAVLink mission_type 2) after validating them; RTL goes to the nearest."""
        if (refused := _refusal(validate_rally, items)) is not None:
            return refused
        self.rally_items = list(items)
        self._rally_enu_m = tuple(np.array(self._to_local(item.lat_deg, item.lon_deg)) for item in items)
        return Outcome.accepted()

    def start_mission(self, first: int = 1) -> Outcome:
        """MISSION_START: Auto from item ``first``."""
        if not 1 <= first < max(len(self.mission), 2):
            return Outcome.denied(f"no mission item {first}")
        self.modes.modes["auto"].load(self.mission, first)
        if self.modes.name == "auto":
            self.modes.modes["auto"].enter(self._inputs())
            return Outcome.accepted()
        return self.set_mode("auto", "mission start")

    def change_speed(self, speed_mps: float) -> Outcome:
        """DO_CHANGE_SPEED: the horizontal speed of Guided and Auto [m/s] until the next mode change."""
        if not (math.isfinite(speed_mps) and 0.0 < speed_mps <= 20.0):
            return Outcome.denied(f"speed {speed_mps:g} m/s outside 0..20 m/s")
        if self.modes.name == "guided":
            self.modes.current.speed_mps = speed_mps
        elif self.modes.name == "auto" and self.modes.current.executor is not None:
            self.modes.current.executor.speed_mps = speed_mps
        else:
            return Outcome.denied("speed changes need Guided or Auto")
        return Outcome.accepted()

    def set_heading(self, heading_deg: float, relative: bool = False, clockwise: bool = True) -> Outcome:
        """CONDITION_YAW in Guided: face ``heading_deg`` (clockwise from North), or turn by it when ``relative``."""
        if not (math.isfinite(heading_deg) and -360.0 <= heading_deg <= 360.0):
            return Outcome.denied(f"heading {heading_deg:g} deg outside -360..360")
        if self.modes.name != "guided":
            return Outcome.denied("heading changes need Guided")
        guided = self.modes.current
        if relative:
            guided.psi_rad = guided.psi_rad - math.radians(heading_deg) * (1.0 if clockwise else -1.0)
        else:
            guided.psi_rad = math.pi / 2.0 - math.radians(heading_deg)  # psi is counter-clockwise from East
        return Outcome.accepted()

    def status(self) -> VehicleStatus:
        """The links' :class:`VehicleStatus`, now."""
        lat, lon, alt = self.home_geodetic()
        sensors = self.sensors
        return VehicleStatus(lat, lon, alt, tuple(float(v) for v in self.home_enu_m), self._ground_alt_amsl_m(),
                             tuple(self.prearm_failures()), self.position_ok, bool(self.params["ARMING_CHECK"]),
                             sensors.asked_position(), sensors.accel_six_ended, sensors.accel_six_result,
                             sensors.compass_state(self._t_s or 0.0))

    def _ground_alt_amsl_m(self) -> float:
        """Altitude of the estimate's zero above mean sea level [m]: the barometer's ground, else home's."""
        return float(self.kalman.ground_altitude_amsl_m or self.kalman.config.home.alt_amsl_m)

    def set_current_item(self, seq: int) -> Outcome:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: fly item ``seq`` next (at once when in Auto)."""
        if not 1 <= seq < len(self.mission):
            return Outcome.denied(f"no mission item {seq}")
        self.modes.modes["auto"].load(self.mission, seq)
        if self.modes.name == "auto":
            self.modes.modes["auto"].enter(self._inputs())
        return Outcome.accepted()

    def home_geodetic(self) -> tuple[float, float, float]:
        """Home as (lat_deg, lon_deg, alt_amsl_m)."""
        e, n, u = self.home_enu_m
        return self.projection.to_geodetic(float(e), float(n), float(u))

    def set_home(self, lat_deg: float | None = None, lon_deg: float | None = None) -> Outcome:
        """DO_SET_HOME: here (no arguments) or at a WGS84 position."""
        if lat_deg is None:
            self.home_enu_m = self._estimate[[X, Y, Z]].copy()
        else:
            if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and -90 <= lat_deg <= 90
                    and -180 <= lon_deg <= 180):
                return Outcome.denied("home must be a valid WGS84 position")
            east, north = self._to_local(lat_deg, lon_deg)
            if math.hypot(east, north) > 10_000.0:
                return Outcome.denied("home more than 10 km away")
            self.home_enu_m = np.array([east, north, self.home_enu_m[2]])
        self.home_set = True
        return Outcome.accepted()

    def calibrate(self, name: str, autosave: bool = True) -> Outcome:
        """Start sensor calibration ``name`` ('gyro', 'accel', 'accel6', 'mag', 'baro'); disarmed only.

        ``autosave`` False: a compass result waits for :meth:`accept_compass_calibration`.
        """
        return self.sensors.start_calibration(name, self._t_s or 0.0, self.armed, autosave)

    def accept_compass_calibration(self) -> Outcome:
        """MAV_CMD_DO_ACCEPT_MAG_CAL: store the compass fit waiting for it."""
        return self.sensors.accept_compass()

    def cancel_compass_calibration(self) -> Outcome:
        """MAV_CMD_DO_CANCEL_MAG_CAL: stop the compass calibration, or drop its fit."""
        return self.sensors.cancel_compass()

    def confirm_accel_position(self, position: int, by_command: bool = True) -> Outcome:
        """The ground station says the vehicle stands in ``position`` (six-position calibration, 1..6)."""
        return self.sensors.confirm_position(position, self._t_s or 0.0, by_command)

    def motor_test(self, sequence: int, command: float, duration_s: float, count: int = 1) -> Outcome:
        """Spin motors one at a time, as ArduCopter's MAV_CMD_DO_MOTOR_TEST does; disarmed and landed only.

        Parameters
        ----------
        sequence : int
            The first motor's place in the test sequence, 1..4 for A..D (clockwise from the
            front, :func:`fcd.models.motors.motor_for_test`), whatever the numbering.
        command : float
            Motor command, 0..255.
        duration_s : float
            How long each motor spins [s], up to ``MOT_TEST_MAX_S``.
        count : int
            Motors to test, from ``sequence`` on (0 counts as 1); between two, half a
            ``duration_s`` with every motor stopped.
        """
        if self.armed:
            return Outcome.failed("Motor Test: disarm first")
        if not self.land_detector.landed:
            return Outcome.failed("Motor Test: vehicle not landed")
        count = max(count, 1)
        if not (1 <= sequence and sequence + count - 1 <= 4):
            return Outcome.denied(f"Motor Test: motors {sequence}..{sequence + count - 1} are not within 1..4 (A..D)")
        if not (math.isfinite(command) and 0.0 <= command <= 255.0):
            return Outcome.denied("Motor Test: command outside 0..255")
        if not (math.isfinite(duration_s) and 0.0 < duration_s <= self.params["MOT_TEST_MAX_S"]):
            return Outcome.denied(f"Motor Test: duration outside 0..MOT_TEST_MAX_S {self.params['MOT_TEST_MAX_S']:g} s")
        motors = tuple(motor_for_test(self.vehicle.frame, self.vehicle.motor_order, s)
                       for s in range(sequence, sequence + count))
        self._motor_test = _MotorTest(tuple(m.number for m in motors), command, self._t_s or 0.0, duration_s)
        self.event(Severity.INFO, "Motor Test: " + ", ".join(f"{m.test_letter} = M{m.number} {m.position} {m.spin}"
                                                            for m in motors))
        return Outcome.accepted()

    # -- the period ----------------------------------------------------------------------

    def _pilot_for(self, mode) -> PilotInput:
        t = self._t_s or 0.0
        pilot = self.links.pilot
        if pilot is not None and t - pilot.t_s <= self.params["FS_RC_TIMEOUT"]:
            return pilot
        # No pilot: sticks centred; a manual-throttle mode gets a closed throttle, never hover.
        return PilotInput(t, throttle=0.0 if mode.manual_throttle else 0.5)

    def _reset_controller(self) -> None:
        if self._controller is not None:
            self._controller.reset()
        self._controller = None
        self._du = np.zeros(4)
        self._saturated = False

    def _intake(self, samples: list[SensorSample]) -> list[SensorSample]:
        rest = []
        for sample in samples:
            if isinstance(sample, BatterySample):
                if math.isfinite(sample.voltage_v):
                    self.links.battery = sample
                continue
            if isinstance(sample, GnssSample):
                self.links.gnss = sample
                if sample.fix_type >= 3 and math.isfinite(sample.lat_deg):
                    self.links.gnss_fix_s = sample.t_s
            rest.append(sample)
        return rest

    def _apply_failsafes(self) -> None:
        health = self.health()
        self._accel_lost = any(kind == "accel" for kind, _ in health.sensor_faults)
        for action in self.failsafes.evaluate(health, self.params, self.armed, self.land_detector.landed,
                                              self.modes.current):
            self.event(Severity.CRITICAL, f"failsafe {action.failsafe}: {action.reason} -> {action.action}")
            why = f"failsafe {action.failsafe}"
            if action.action is Response.DISARM:
                self.disarm(why, force=True)
            elif not self.set_mode(action.action.mode, why).ok and action.action.falls_back_to_land:
                self.set_mode(Response.LAND.mode, why)

    def step(self, t_s: float, samples: list[SensorSample], gateway_heard_s: float | None = None,
             source_faults: dict[str, str] | None = None) -> CoreOutput:
        """One control period at time ``t_s`` [s] with the samples that arrived since the last.

        ``source_faults`` is what the hardware's sources report (sensor kind ->
        reason), merged with the core's own checks of the samples.
        """
        previous = self._t_s
        self._t_s = t_s
        if source_faults is not None:
            self.sensors.set_source_faults(source_faults)
        samples = self.sensors.process(t_s, samples, self.armed)
        dt = self.period_s if previous is None else min(max(t_s - previous, 0.0), DT_CLAMP_PERIODS * self.period_s)
        self.links.gateway_heard_s = t_s if gateway_heard_s is None else gateway_heard_s
        estimate = self.kalman.step(t_s, self._du_applied, self._intake(samples),
                                    at_rest=self.land_detector.landed)
        self._estimate = np.array(estimate.state)
        self._estimate_flags = estimate.flags
        self._check_fence(t_s)
        self._apply_failsafes()
        request = self.modes.current.take_request()
        if request is not None and self.set_mode(request.mode, request.reason).result != CommandResult.ACCEPTED:
            self.set_mode("land", f"{request.mode} refused")
        commands, u, reference = np.zeros(4), self.u_bar.copy(), self._estimate.copy()
        landed = self.land_detector.landed
        if self.armed:
            inputs = self._inputs()
            inputs.dt_s = dt if dt > 0 else self.period_s
            setpoint = self.modes.current.update(inputs)
            reference = setpoint.reference
            if landed and not setpoint.wants_airborne:
                self._reset_controller()
                commands = np.full(4, self.params["MOT_SPIN_ARM"])
                u = np.zeros(4)
                self._du_applied = _ON_THE_GROUND
            else:
                if landed:
                    self.land_detector.take_off(ground_z_m=self._estimate[Z])
                    self._reset_controller()
                commands, u = self._control(setpoint, self.land_detector.on_skids(self._estimate[Z], self.params))
                self.hover.update(inputs.dt_s, self._achieved_thrust_n, self._estimate[THETA], self._estimate[PHI],
                                  self._estimate[DZ], reference[DZ], learning=setpoint.thrust_n is None)
                landed = self.land_detector.update(t_s, reference[Z], self._estimate[Z], self._estimate[DZ],
                                                   u[0] / self.hover.thrust_n, self.params,
                                                   velocity_trusted=not self._accel_lost)
                if landed:
                    self.event(Severity.INFO, "landed")
                    if setpoint.touchdown_disarms:
                        self.disarm("landed")
                        commands = np.zeros(4)
            if self.armed and landed and self.params["DISARM_DELAY"] > 0 and self._landed_for_s(t_s) is not None \
                    and self._landed_for_s(t_s) >= self.params["DISARM_DELAY"]:
                self.disarm("auto-disarm after landing")
                commands = np.zeros(4)
        else:
            self._du_applied = _ON_THE_GROUND
            commands = self._motor_test_commands(t_s)
        self._track_landed(t_s, landed)
        auto = self.modes.modes["auto"]
        reached = auto.executor.reached if auto.executor is not None else []
        if auto.executor is not self._reached_executor:
            self._reached_executor, self._reached_before = auto.executor, self._reached_total
        self._reached_total = self._reached_before + len(reached)
        self.last = CoreOutput(t_s, self.armed, self.modes.name, commands, self._estimate, reference, u,
                               self._saturated, landed, self.health(), auto.current_item, self._reached_total,
                               tuple(reached[-8:]), self.links.gnss,
                               estimator_test_ratios=self.kalman.test_ratios(), fence=self.fence.status)
        return self.last

    def _check_fence(self, t_s: float) -> None:
        """The geofence on this period's estimate; a breach and its end are events (STATUSTEXT)."""
        before = self.fence.status.breaches
        flying = self.armed and not self.land_detector.landed
        position = self._estimate[[X, Y, Z]]
        # Disarmed, home is set where the vehicle will arm: here.
        home = self.home_enu_m if self.armed or self.home_set else position
        landing = self.modes.name == "land" or (self.modes.name == "rtl" and self.modes.current.status == "descend")
        status = self.fence.check(t_s, position, home, self.params, self.position_ok, flying, landing)
        if status.breaches and not before:
            self.event(Severity.CRITICAL, f"Fence breached: {status.reason}")
        elif before and not status.breaches:
            self.event(Severity.INFO, "Fence breach cleared")

    _landed_at_s: float | None = None
    _reached_executor = None
    _reached_before = 0
    _reached_total = 0

    def _track_landed(self, t_s: float, landed: bool) -> None:
        if not (landed and self.armed):
            self._landed_at_s = None
        elif self._landed_at_s is None:
            self._landed_at_s = t_s

    def _landed_for_s(self, t_s: float) -> float | None:
        return None if self._landed_at_s is None else t_s - self._landed_at_s

    def _motor_test_commands(self, t_s: float) -> np.ndarray:
        commands = np.zeros(4)
        test = self._motor_test
        if test is not None:
            motor = test.motor_at(t_s)
            if motor is None:
                self._motor_test = None
            elif motor > 0:
                commands[motor - 1] = test.command
        return commands

    @property
    def motor_test_active(self) -> bool:
        return self._motor_test is not None

    def _control(self, setpoint, on_skids: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Motor commands and u for ``setpoint``; ``on_skids``: a take-off that has not lifted off yet.

        On the skids the horizontal controller is relaxed, as ArduCopter's take-off relaxes
        it: the controller is shown the vehicle standing still where the estimate puts it, and
        a target there.  The ground holds the vehicle, while the estimate wanders with the
        GNSS noise (measured: 0.5 m/s of estimated velocity standing, ``gnss-module`` noise);
        shown that, an H-infinity controller's states wound up within a second (its gain from
        a steady velocity to torque is about 20 N m per m/s) and saturated the motors in torque
        before the vehicle left the ground.
        """
        kind = controller_kind(self.params)
        controller = self.bank[(setpoint.model, kind)]
        index = self._indices[setpoint.model]
        estimate, reference = self._estimate.copy(), setpoint.reference.copy()
        if on_skids:
            estimate[[DX, DY]] = 0.0
            reference[[X, Y, DX, DY]] = estimate[[X, Y, DX, DY]]
        if setpoint.model == "gnss":
            _to_heading_frame(estimate, self._estimate[PSI])
            _to_heading_frame(reference, self._estimate[PSI])
        seen = leash_reference(reference, estimate)
        if controller is not self._controller or self._transfer_pending:
            if self._controller is None:  # taking off: start from hover where the estimate says it is
                controller.reset()
                controller.transfer(np.zeros(4), estimate[index], estimate[index])
            else:  # another mode, controller kind or design: continue the last output
                controller.transfer(self._du, seen[index], estimate[index])
            self._controller = controller
            self._transfer_pending = False
        du = controller.step(seen[index], estimate[index], self._saturated)
        self._du = du
        u = self.u_bar + du
        u[0] += self.hover.thrust_n - self.u_bar[0]  # about the learned hover, not the configured m g
        if setpoint.thrust_n is not None:
            u[0] = setpoint.thrust_n
        u[0] = compensate_thrust(u[0], self._estimate[THETA], self._estimate[PHI])
        mix = self.mixer.mix(u)
        self._saturated = mix.saturated
        self._achieved_thrust_n = float(mix.achieved_u[0])
        self._du_applied = mix.achieved_u - self.u_bar
        self._du_applied[0] = mix.achieved_u[0] * math.cos(self._estimate[THETA]) * math.cos(self._estimate[PHI]) \
            - self.u_bar[0]
        return mix.motor_command, u

    def warm_up(self) -> None:
        """Run once what the periods reach (the filter, each controller, the mixer); changes nothing.

        numba loads a compiled kernel on its first call, which costs tens of
        milliseconds, and compiles it first where its cache is empty (a new
        install: the filter's takes about 5 s): done here, before the loop starts,
        and not in the loop's first periods, when commands would time out waiting
        for it, nor in the first period in the air.
        """
        copy.deepcopy(self.kalman).step(0.0, np.zeros(4), [])
        for controller in self.bank.values():
            zeros = np.zeros(len(controller.design.state_names))
            controller.output(zeros, zeros)
        self.mixer.mix(hover_input(self.vehicle))

    def swap_bank(self, bank: ControllerBank) -> None:
        """Use newly designed controllers from the next period, bumplessly."""
        self.bank = bank
        self._transfer_pending = self._controller is not None


def _refusal(validate, items: list[MissionItem], **options) -> Outcome | None:
    """DENIED with the first bad item's reason when ``validate(items, **options)`` refuses the list, else None."""
    try:
        validate(items, **options)
    except MissionError as error:
        return Outcome.denied(str(error))
    return None


def _to_heading_frame(state: np.ndarray, psi_rad: float) -> None:
    """Rotate the horizontal position and velocity of an eq. 2.30 vector by -psi, in place."""
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    for i, j in ((X, Y), (DX, DY)):
        a, b = state[i], state[j]
        state[i], state[j] = c * a + s * b, -s * a + c * b
