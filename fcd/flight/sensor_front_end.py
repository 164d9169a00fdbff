"""The sensor front end of the flight core: plausibility, health, calibration and the AHRS, in that order.

Every period the core hands :meth:`SensorFrontEnd.process` the samples the
hardware delivered, and gets back what the Kalman filter should see:

1. an external position (MAVLink injection's :class:`~fcd.messages.PositionSample`)
   becomes a GNSS fix when :attr:`SensorFrontEnd.position_to_gnss` is set
   (config ``injection_position = "as-gnss"``); the filter takes no other kind;
2. each sample is checked (:mod:`fcd.sensors.plausibility`): an implausible one
   (NaN, out of range) is dropped and counted, and every sensor's freshness
   and, where asked, stuckness is tracked;
3. a calibration in progress records the raw samples it needs;
4. the stored calibration (:class:`fcd.sensors.calibration.Corrections`) is
   applied;
5. with ``attitude = "ahrs"`` the AHRS (:mod:`fcd.estimation.ahrs`) fuses the
   gyro, accelerometer and magnetometer into the period's
   :class:`~fcd.messages.AttitudeSample` and any attitude sample the hardware
   sent is dropped; with ``"rotation-vector"`` the hardware's attitude (the
   phone's, or SITL's model of it) passes through.

Health
    :meth:`SensorFrontEnd.faults` names every unhealthy sensor: the monitor's
    own findings, plus what the hardware's sources report
    (:class:`fcd.sensors.source.SourceStatus`: a device that vanished, a
    stuck register).  With the AHRS, a failed gyro or accelerometer is a
    failed attitude, and a failed magnetometer makes the AHRS hold its heading
    on the gyro alone until the field is back.
Calibration
    :meth:`start_calibration` begins one run (disarmed only); when it is due,
    its result is stored in the parameters and reported, or its one-line
    reason is reported and nothing changes.  A ground-pressure result also
    becomes the Kalman filter's ground reference.  The six-position
    accelerometer calibration (``accel6``, :class:`fcd.sensors.calibration.SixPositionRun`)
    asks for each position with a STATUSTEXT "Place vehicle ... and press any
    key." (ArduPilot's, until a ground station confirms with a position
    instead of a key) and through :attr:`SensorFrontEnd.on_position`, and
    records it once :meth:`confirm_position` says the vehicle stands so; its
    end is "Calibration successful" or "Calibration FAILED: reason".  The
    compass calibration a ground station starts with MAV_CMD_DO_START_MAG_CAL
    (``autosave`` False) keeps its result until :meth:`accept_compass` stores it or
    :meth:`cancel_compass` drops it; :meth:`compass_state` is what MAG_CAL_PROGRESS
    and MAG_CAL_REPORT say, and while it runs :attr:`SensorFrontEnd.on_turn` is called
    each period (SITL's simulated user turns the vehicle).  At start-up, with
    ``gyro_cal_at_start``, the gyro is calibrated over the first
    ``CAL_GYRO_S`` if the vehicle is at rest, as ArduCopter does at boot.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Callable

from fcd.flight.commands import CommandResult, Outcome, Severity
from fcd.estimation.ahrs import AhrsConfig, AttitudeEstimator
from fcd.messages import AttitudeSample, GyroSample, MagSample, PositionSample, SensorSample
from fcd.params.registry import ParameterSet, declare
from fcd.sensors.calibration import (ACCEL_POSITIONS, CALIBRATIONS, CalibrationError, CalibrationResult,
                                     CalibrationRun, Corrections, SixPositionRun)
from fcd.sensors.plausibility import SensorMonitor

__all__ = ["SensorFrontEnd", "ATTITUDE_SOURCES", "CompassCalState"]

log = logging.getLogger(__name__)

declare("SENS_STUCK_S", float, 1.0, "s", 0.0, 60.0,
        "Identical samples for this long is a stuck sensor (0: no check; where the sources ask for it).")

#: Where the filter's attitude comes from (config ``[sensors] attitude``).
ATTITUDE_SOURCES = ("rotation-vector", "ahrs")
_CORRECTION_PARAMS = frozenset(
    [f"{p}_{a}" for p in ("INS_GYROFFS", "INS_ACCOFFS", "INS_ACCSCAL", "COMPASS_OFS", "COMPASS_DIA", "COMPASS_ODI")
     for a in "XYZ"])


@dataclass(frozen=True)
class CompassCalState:
    """The compass calibration as a ground station sees it (MAG_CAL_PROGRESS, MAG_CAL_REPORT).

    Attributes
    ----------
    running : bool
    completion_pct : int
        0..100 while running.
    ended : int
        Compass calibrations ended since the start (a new one: report it).
    success : bool
        The last one fitted.
    saved : bool
        Its result is in the parameters (saved or accepted).
    offset_ut, diagonal, off_diagonal : tuple of 3 float
        Its fit: hard iron [uT], soft-iron diagonal and off-diagonals (xy, xz, yz).
    fit_rms_ut : float
        RMS of the corrected field's length about its mean [uT].
    """

    running: bool = False
    completion_pct: int = 0
    ended: int = 0
    success: bool = False
    saved: bool = False
    offset_ut: tuple[float, float, float] = (0.0, 0.0, 0.0)
    diagonal: tuple[float, float, float] = (1.0, 1.0, 1.0)
    off_diagonal: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fit_rms_ut: float = 0.0


class SensorFrontEnd:
    """Samples from the hardware in, samples for the Kalman filter out (module docstring).

    Parameters
    ----------
    params : ParameterSet
        Holds the calibration (read when it changes) and receives new results.
    attitude : {'rotation-vector', 'ahrs'}
    expected : iterable of str
        Sensor kinds that must deliver (:data:`fcd.sensors.plausibility.KINDS`).
    stuck_check : bool
        Apply ``SENS_STUCK_S`` (real sensors; a noiseless simulated one repeats itself).
    ahrs_config : AhrsConfig, optional
    gyro_cal_at_start : bool
    event : callable, optional
        ``(severity, text)``: reports (STATUSTEXT and the log).
    """

    def __init__(self, params: ParameterSet, attitude: str = "rotation-vector", expected=(),
                 stuck_check: bool = False, ahrs_config: AhrsConfig | None = None, gyro_cal_at_start: bool = False,
                 event: Callable[[Severity, str], None] | None = None) -> None:
        if attitude not in ATTITUDE_SOURCES:
            raise ValueError(f"attitude = {attitude!r}: one of {', '.join(ATTITUDE_SOURCES)}")
        self.params = params
        self.attitude = attitude
        expected = tuple(expected)
        if attitude == "ahrs":
            expected = tuple(k for k in expected if k != "attitude")
        self.monitor = SensorMonitor(expected=expected,
                                     stuck_after_s=params["SENS_STUCK_S"] if stuck_check else 0.0)
        self.stuck_check = stuck_check
        self.ahrs = AttitudeEstimator(ahrs_config) if attitude == "ahrs" else None
        self.corrections = Corrections.from_params(params)
        self._event = event or (lambda severity, text: log.info("%s", text))
        self.calibration: CalibrationRun | SixPositionRun | None = None
        #: Six-position calibrations ended since the start, and how the last one ended ('success', 'failed').
        self.accel_six_ended = 0
        self.accel_six_result = ""
        #: Called (on the control thread) with the position a six-position calibration asks for (1..6), and with
        #: 0 when a calibration that turns the vehicle has ended: whoever can turn it (SITL's simulated user,
        #: :mod:`sitl.bench_user`).
        self.on_position: Callable[[int], None] | None = None
        self._prompt_by_text = True
        #: Called (on the control thread) each period of a compass calibration with the seconds since it began.
        self.on_turn: Callable[[float], None] | None = None
        self._compass = CompassCalState()
        self._compass_result: CalibrationResult | None = None  # a fit waiting for accept_compass
        self._compass_autosave = True
        self._pending_start_cal = gyro_cal_at_start
        self._source_faults: dict[str, str] = {}
        #: The newest calibration result's parameters (for the parameter store), cleared by the reader.
        self.stored: dict[str, float] = {}
        #: Called with the ground pressure [hPa] when the barometer is calibrated.
        self.on_ground_pressure: Callable[[float], None] | None = None
        #: Called (on the control thread) after a calibration stored its parameters: save them.
        self.on_stored: Callable[[], None] | None = None
        #: Turns an injected external position into a GNSS fix (its frame's origin is home), or None: dropped.
        self.position_to_gnss: Callable[[PositionSample], SensorSample] | None = None
        params.subscribe(self._param_changed)

    def _param_changed(self, name: str, value) -> None:
        if name in _CORRECTION_PARAMS:
            self.corrections = Corrections.from_params(self.params)
        elif name == "SENS_STUCK_S" and self.stuck_check:
            self.monitor.stuck_after_s = float(value)

    # -- health ---------------------------------------------------------------------------

    def set_source_faults(self, faults: dict[str, str]) -> None:
        """What the hardware's sources report this period, by sensor kind (empty: nothing)."""
        self._source_faults = faults

    def faults(self, now_s: float) -> dict[str, str]:
        """Every unhealthy sensor kind and its one-line reason."""
        out = dict(self._source_faults)
        for kind, reason in self.monitor.faults(now_s).items():
            out.setdefault(kind, reason)
        if self.ahrs is not None:
            out.pop("attitude", None)
            if not self.ahrs.initialised and "gyro" not in out and "accel" not in out:
                out["attitude"] = "AHRS waiting for the accelerometer and the magnetometer"
        return out

    # -- calibration ------------------------------------------------------------------------

    def start_calibration(self, name: str, now_s: float, armed: bool, autosave: bool = True) -> Outcome:
        """Begin calibration ``name`` (:data:`fcd.sensors.calibration.CALIBRATIONS`, or ``accel6``).

        ``autosave`` False: a compass result waits for :meth:`accept_compass`.
        """
        if armed:
            return Outcome(CommandResult.TEMPORARILY_REJECTED, "Disarm before calibration")
        if name not in CALIBRATIONS and name != SixPositionRun.name:
            return Outcome(CommandResult.UNSUPPORTED, f"no {name} calibration")
        if self.calibration is not None:
            return Outcome(CommandResult.TEMPORARILY_REJECTED,
                           f"{self.calibration.name} calibration already running")
        if name == SixPositionRun.name:
            self.calibration = SixPositionRun(now_s, self.params["CAL_ACC_S"])
            self._prompt_by_text = True
            self._ask_position()
            return Outcome.accepted()
        duration = self.params[CALIBRATIONS[name][0]]
        self.calibration = CalibrationRun(name, now_s, duration, accel_scale=self.corrections.accel_scale)
        if name == "mag":
            self._compass_autosave, self._compass_result = autosave, None
        self._event(Severity.INFO, f"{name} calibration started ({duration:g} s"
                    + (": turn the vehicle through every attitude" if name == "mag" else ": keep still") + ")")
        return Outcome.accepted()

    def compass_state(self, now_s: float) -> CompassCalState:
        """The compass calibration now, for MAG_CAL_PROGRESS and MAG_CAL_REPORT."""
        run = self.calibration
        if type(run) is CalibrationRun and run.name == "mag":
            return replace(self._compass, running=True, completion_pct=run.progress_pct(now_s))
        return self._compass

    def accept_compass(self) -> Outcome:
        """MAV_CMD_DO_ACCEPT_MAG_CAL: store the compass fit waiting for it (ACCEPTED too when it is stored)."""
        if self._compass_result is not None:
            self._store(self._compass_result)
            self._compass_result = None
            self._compass = replace(self._compass, saved=True)
            self._event(Severity.INFO, "compass calibration accepted")
        if not self._compass.saved:
            return Outcome.failed("no compass calibration to accept")
        return Outcome.accepted()

    def cancel_compass(self) -> Outcome:
        """MAV_CMD_DO_CANCEL_MAG_CAL: stop a running compass calibration, or drop the fit waiting."""
        run = self.calibration
        if type(run) is CalibrationRun and run.name == "mag":
            self.calibration = None
            self._back_on_its_feet()
            self._event(Severity.INFO, "compass calibration cancelled")
        self._compass_result = None
        return Outcome.accepted()

    def asked_position(self) -> int:
        """The position the six-position calibration waits for (1..6), 0 when it waits for none."""
        run = self.calibration
        return run.position if type(run) is SixPositionRun and run.recording_since_s is None else 0

    def confirm_position(self, position: int, now_s: float, by_command: bool = True) -> Outcome:
        """The ground station says the vehicle stands in ``position`` (1..6): record it.

        ``by_command``: a MAV_CMD_ACCELCAL_VEHICLE_POS, after which no more prompts go
        as STATUSTEXT (as ArduPilot); False: the COMMAND_ACK older MAVProxy sends.
        """
        run = self.calibration
        if type(run) is not SixPositionRun:
            return Outcome.failed("no six-position accelerometer calibration running")
        if by_command:
            self._prompt_by_text = False
        if not run.confirm(position, now_s):
            return Outcome.failed(f"position {position} is not the one asked: place vehicle "
                                  f"{ACCEL_POSITIONS[run.position - 1]} (position {run.position})")
        return Outcome.accepted()

    def _ask_position(self) -> None:
        position = self.calibration.position
        if self._prompt_by_text:
            self._event(Severity.CRITICAL, f"Place vehicle {ACCEL_POSITIONS[position - 1]} and press any key.")
        if self.on_position is not None:
            self.on_position(position)

    def _run_six_positions(self, now_s: float, raw: list[SensorSample]) -> None:
        run = self.calibration
        run.add(raw)
        if not run.due(now_s):
            return
        try:
            run.close()
            if not run.complete:
                self._ask_position()
                return
            result = run.finish()
        except CalibrationError as error:
            self._end_six_positions("failed")
            self._event(Severity.CRITICAL, f"Calibration FAILED: {error}")
            return
        self._end_six_positions("success")
        self._store(result)
        self._event(Severity.CRITICAL, "Calibration successful")
        self._event(Severity.INFO, result.report)

    def _end_six_positions(self, result: str) -> None:
        self.calibration = None
        self.accel_six_ended += 1
        self.accel_six_result = result
        self._back_on_its_feet()

    def _back_on_its_feet(self) -> None:
        if self.on_position is not None:
            self.on_position(0)

    def _run_calibration(self, now_s: float, raw: list[SensorSample]) -> None:
        run = self.calibration
        if type(run) is SixPositionRun:
            self._run_six_positions(now_s, raw)
            return
        run.add(raw)
        if run.name == "mag" and self.on_turn is not None:
            self.on_turn(now_s - run.start_s)
        if not run.due(now_s):
            return
        self.calibration = None
        if run.name == "mag":
            self._back_on_its_feet()
        try:
            result = run.finish()
        except CalibrationError as error:
            if run.name == "mag":
                self._compass = CompassCalState(ended=self._compass.ended + 1)
            self._event(Severity.WARNING, f"{run.name} calibration failed: {error}")
            return
        if run.name == "mag":
            self._compass_ended(result)
            if not self._compass_autosave:
                self._event(Severity.INFO, result.report + " (waiting to be accepted)")
                return
        self._store(result)
        if run.name == "baro" and self.on_ground_pressure is not None:
            self.on_ground_pressure(result.params["BARO_GND_PRESS"])
        if run.name == "gyro" and self.ahrs is not None:
            self.ahrs.reset()  # the bias the integral had learnt is now in the correction
        self._event(Severity.INFO, result.report)

    def _compass_ended(self, result: CalibrationResult) -> None:
        p = result.params
        self._compass = CompassCalState(False, 100, self._compass.ended + 1, True, self._compass_autosave,
                                        tuple(p[f"COMPASS_OFS_{a}"] for a in "XYZ"),
                                        tuple(p[f"COMPASS_DIA_{a}"] for a in "XYZ"),
                                        tuple(p[f"COMPASS_ODI_{a}"] for a in "XYZ"), result.fit_rms)
        self._compass_result = None if self._compass_autosave else result

    def _store(self, result: CalibrationResult) -> None:
        """Put a result's parameters (each within its range) into the parameters, and have them saved."""
        for name, value in result.params.items():
            self.params.set(name, self.params.check(name, min(max(value, self.params.parameter(name).minimum),
                                                                 self.params.parameter(name).maximum)))
        self.stored.update(result.params)
        if self.on_stored is not None:
            self.on_stored()

    # -- the period -----------------------------------------------------------------------------

    def process(self, now_s: float, samples: list[SensorSample], armed: bool = False) -> list[SensorSample]:
        """This period's samples for the filter (module docstring)."""
        if self.position_to_gnss is not None:
            samples = [self.position_to_gnss(s) if type(s) is PositionSample else s for s in samples]
        kept = self.monitor.keep(samples)
        if self._pending_start_cal and any(type(s) is GyroSample for s in kept):
            self._pending_start_cal = False
            self.start_calibration("gyro", now_s, armed)
        if self.calibration is not None:
            self._run_calibration(now_s, kept)
        corrections = self.corrections
        out = [corrections.apply(s) for s in kept]
        if self.ahrs is None:
            return out
        mag_failed = bool(self.monitor.fault("mag", now_s)) or "mag" in self._source_faults
        if mag_failed == self.ahrs.use_mag:
            self.ahrs.use_mag = not mag_failed
            self._event(Severity.WARNING if mag_failed else Severity.INFO,
                        "AHRS: heading on the gyro alone (compass unhealthy)" if mag_failed
                        else "AHRS: compass back in use")
        if self.monitor.fault("accel", now_s):
            self.ahrs.forget_accel()  # an old specific force would pull the tilt towards the past
        inertial = [s for s in out if type(s) is not AttitudeSample and not (mag_failed and type(s) is MagSample)]
        return inertial + self.ahrs.update(inertial)
