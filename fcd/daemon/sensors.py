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
    becomes the Kalman filter's ground reference.  At start-up, with
    ``gyro_cal_at_start``, the gyro is calibrated over the first
    ``CAL_GYRO_S`` if the vehicle is at rest, as ArduCopter does at boot.
"""

from __future__ import annotations

import logging
from typing import Callable

from fcd.daemon.commands import CommandResult, Outcome, Severity
from fcd.estimation.ahrs import AhrsConfig, AttitudeEstimator
from fcd.messages import AttitudeSample, GyroSample, MagSample, PositionSample, SensorSample
from fcd.params.registry import ParameterSet, declare
from fcd.sensors.calibration import CALIBRATIONS, CalibrationError, CalibrationRun, Corrections
from fcd.sensors.plausibility import SensorMonitor

__all__ = ["SensorFrontEnd", "ATTITUDE_SOURCES"]

log = logging.getLogger(__name__)

declare("SENS_STUCK_S", float, 1.0, "s", 0.0, 60.0,
        "Identical samples for this long is a stuck sensor (0: no check; where the sources ask for it).")

#: Where the filter's attitude comes from (config ``[sensors] attitude``).
ATTITUDE_SOURCES = ("rotation-vector", "ahrs")
_CORRECTION_PARAMS = frozenset(
    [f"{p}_{a}" for p in ("INS_GYROFFS", "INS_ACCOFFS", "COMPASS_OFS", "COMPASS_DIA", "COMPASS_ODI") for a in "XYZ"])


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
        self.calibration: CalibrationRun | None = None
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

    def start_calibration(self, name: str, now_s: float, armed: bool) -> Outcome:
        """Begin calibration ``name`` (:data:`fcd.sensors.calibration.CALIBRATIONS`)."""
        if armed:
            return Outcome(CommandResult.TEMPORARILY_REJECTED, "Disarm before calibration")
        if name not in CALIBRATIONS:
            return Outcome(CommandResult.UNSUPPORTED, f"no {name} calibration")
        if self.calibration is not None:
            return Outcome(CommandResult.TEMPORARILY_REJECTED,
                           f"{self.calibration.name} calibration already running")
        duration = self.params[CALIBRATIONS[name][0]]
        self.calibration = CalibrationRun(name, now_s, duration)
        self._event(Severity.INFO, f"{name} calibration started ({duration:g} s"
                    + (": turn the vehicle through every attitude" if name == "mag" else ": keep still") + ")")
        return Outcome.accepted()

    def _run_calibration(self, now_s: float, raw: list[SensorSample]) -> None:
        run = self.calibration
        run.add(raw)
        if not run.due(now_s):
            return
        self.calibration = None
        try:
            result = run.finish()
        except CalibrationError as error:
            self._event(Severity.WARNING, f"{run.name} calibration failed: {error}")
            return
        for name, value in result.params.items():
            self.params.set(name, self.params.check(name, min(max(value, self.params.parameter(name).minimum),
                                                                 self.params.parameter(name).maximum)))
        self.stored.update(result.params)
        if self.on_stored is not None:
            self.on_stored()
        if run.name == "baro" and self.on_ground_pressure is not None:
            self.on_ground_pressure(result.params["BARO_GND_PRESS"])
        if run.name == "gyro" and self.ahrs is not None:
            self.ahrs.reset()  # the bias the integral had learnt is now in the correction
        self._event(Severity.INFO, result.report)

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
