"""A step's sensor samples read into the Kalman filter's measurements (:class:`SampleReader`).

Of each sensor the latest valid sample of the step counts; the accelerometer's
samples are averaged (they drive the ``'imu'`` and ``'ins'`` prediction), and in
``'ins'`` the gyro's too.  A sample not newer than the last used one of its sensor
is stale; one the converters of :mod:`fcd.estimation.measurements` refuse is
rejected as invalid; both are counted and dropped (:mod:`fcd.estimation.kalman`,
"Robustness", "Timing").
"""

from __future__ import annotations

import math
from typing import Iterable

from fcd.estimation.kalman_config import KalmanConfig
from fcd.estimation.kalman_output import EstimateFlag, SensorBookkeeping
from fcd.estimation.measurements import (
    accel_flu,
    attitude_measurement,
    baro_altitude_amsl_m,
    gnss_measurement,
    gyro_rates_flu,
)
from fcd.geodesy.projection import Projection
from fcd.messages import AccelSample, AttitudeSample, BaroSample, GnssSample, GyroSample, SensorSample

__all__ = ["GNSS", "BARO", "ATTITUDE", "GYRO", "ACCEL", "GATED", "SENSOR_OF_SAMPLE", "StepMeasurements",
           "SampleReader", "gnss_variance"]

#: Sensors: the index of each one's bookkeeping, and its rows' group id in the compiled period.
GNSS, BARO, ATTITUDE, GYRO, ACCEL = range(5)
#: Groups 0..GATED-1 go through the gate; the accelerometer is an input.
GATED = 4
#: Sample type -> its sensor; other types (the magnetometer's) are not read.
SENSOR_OF_SAMPLE = {AttitudeSample: ATTITUDE, AccelSample: ACCEL, GyroSample: GYRO, BaroSample: BARO,
                    GnssSample: GNSS}

# Plain ints: an IntFlag operation costs about a microsecond.
_F_REJECTED = int(EstimateFlag.REJECTED)
_F_ACCEL_USED = int(EstimateFlag.ACCEL_USED)
_F_GYRO_UPDATED = int(EstimateFlag.GYRO_UPDATED)


def gnss_variance(sample: GnssSample, config: KalmanConfig) -> float:
    """Per-axis variance of a fix's x_m, y_m [m^2], from its reported ``h_acc_m`` ("Measurement noise R_k")."""
    h_acc = sample.h_acc_m
    sigma = config.gnss_sigma_per_h_acc * h_acc \
        if (math.isfinite(h_acc) and h_acc > 0.0) else config.gnss_fallback_sigma_m
    sigma = max(sigma, config.gnss_min_sigma_m)
    return sigma * sigma


class StepMeasurements:
    """What one step's samples measure; ``None`` (times ``-inf``) where a sensor gave nothing valid.

    Attributes
    ----------
    flags : int
        :class:`~fcd.estimation.kalman_output.EstimateFlag` bits so far: rejected
        samples, the accelerometer used, the ``'ins'`` gyro used.
    attitude, attitude_t_s : (psi, theta, phi) [rad] and its sample's time [s]
    baro_alt_amsl_m, baro_t_s : barometric altitude [m] and time
    gnss_xy, gnss_t_s, gnss_var : (x, y) [m], time and per-axis variance [m^2]
    gyro, gyro_t_s : FLU body rates [rad/s] (the latest, or in ``'ins'`` the mean) and time
    accel : mean FLU specific force [m/s^2], or None
    z_m : height above the ground reference [m] (set by the filter's barometer stage)
    align : bit mask of the sensors (GNSS, BARO, ATTITUDE) whose first sample aligns its states
    """

    __slots__ = ("flags", "attitude", "attitude_t_s", "baro_alt_amsl_m", "baro_t_s", "gnss_xy", "gnss_t_s",
                 "gnss_var", "gyro", "gyro_t_s", "accel", "z_m", "align")

    def __init__(self) -> None:
        self.flags = self.align = 0
        self.attitude = self.baro_alt_amsl_m = self.gnss_xy = self.gyro = self.accel = self.z_m = None
        self.attitude_t_s = self.baro_t_s = self.gnss_t_s = self.gyro_t_s = -math.inf
        self.gnss_var = 0.0


class SampleReader:
    """Reads a step's samples for the filter, counting into its per-sensor bookkeeping.

    Parameters
    ----------
    counters : tuple of SensorBookkeeping
        The filter's, indexed by sensor (:data:`GNSS` ... :data:`ACCEL`).
    config : KalmanConfig
    projection : Projection
        The filter's GNSS projection.
    """

    def __init__(self, counters: tuple[SensorBookkeeping, ...], config: KalmanConfig, projection: Projection) -> None:
        self._counters = counters
        self._config = config
        self._projection = projection
        self._sea_level_hpa = config.sea_level_pressure_hpa
        self._inertial = config.prediction in ("imu", "ins")  # the accelerometer (and gyro) are read
        self._ins = config.prediction == "ins"
        self._measured = StepMeasurements()

    def read(self, samples: Iterable[SensorSample]) -> StepMeasurements:
        """The step's measurements (one object, reused by the next call)."""
        c = self._counters
        kinds = SENSOR_OF_SAMPLE
        inertial, ins = self._inertial, self._ins
        flags = 0
        att = baro_alt = gyro = gnss_xy = gnss_sample = None
        att_t = baro_t = gyro_t = gnss_t = -math.inf
        fx = fy = fz = 0.0
        wx = wy = wz = 0.0
        n_accel = n_gyro = 0
        accel_last_t = -math.inf
        for s in samples:
            slot = kinds.get(type(s))
            if slot is None:
                continue
            k = c[slot]
            k.received += 1
            if slot >= GYRO and not inertial:  # gyro and accelerometer: 'imu' and 'ins' only
                continue
            st = s.t_s
            if st <= k.last_t_s:
                k.stale += 1
                continue
            # An older sample of this period than the latest kept one is superseded
            # (before its conversion); the accelerometer's samples are all averaged, and in
            # 'ins' the gyro's, which drive the prediction.
            if slot == ATTITUDE:
                if st < att_t:
                    continue
                value = attitude_measurement(s)
            elif slot == ACCEL:
                value = accel_flu(s)
            elif slot == GYRO:
                if st < gyro_t and not ins:
                    continue
                value = gyro_rates_flu(s)
            elif slot == BARO:
                if st < baro_t:
                    continue
                value = baro_altitude_amsl_m(s, self._sea_level_hpa)
            else:
                if st < gnss_t:
                    continue
                value = gnss_measurement(s, self._projection)
            if value is None:
                k.rejected_invalid += 1
                flags |= _F_REJECTED
                continue
            if slot == ATTITUDE:
                att, att_t = value, st
            elif slot == ACCEL:
                fx += value[0]
                fy += value[1]
                fz += value[2]
                n_accel += 1
                if st > accel_last_t:
                    accel_last_t = st
            elif slot == GYRO:
                if ins:
                    wx += value[0]
                    wy += value[1]
                    wz += value[2]
                    n_gyro += 1
                    gyro_t = max(gyro_t, st)
                else:
                    gyro, gyro_t = value, st
            elif slot == BARO:
                baro_alt, baro_t = value, st
            else:
                gnss_xy, gnss_t, gnss_sample = value, st, s
        m = self._measured
        m.flags = flags
        m.attitude, m.attitude_t_s = att, att_t
        m.baro_alt_amsl_m, m.baro_t_s = baro_alt, baro_t
        m.gnss_xy, m.gnss_t_s = gnss_xy, gnss_t
        m.gnss_var = 0.0 if gnss_sample is None else gnss_variance(gnss_sample, self._config)
        m.gyro, m.gyro_t_s = gyro, gyro_t
        m.accel = self._mean(ACCEL, n_accel, fx, fy, fz, accel_last_t) if n_accel else None
        if n_gyro:
            m.gyro = self._mean(GYRO, n_gyro, wx, wy, wz, gyro_t)
        return m

    def _mean(self, sensor: int, count: int, sx: float, sy: float, sz: float, last_t_s: float) -> tuple:
        """The mean of ``count`` averaged samples (accelerometer, 'ins' gyro) from their sums; counted as used."""
        inv = 1.0 / count
        k = self._counters[sensor]
        k.used += count
        k.last_t_s = last_t_s
        if sensor == GYRO:
            k.last_accepted_t_s = last_t_s
        self._measured.flags |= _F_ACCEL_USED if sensor == ACCEL else _F_GYRO_UPDATED
        return (sx * inv, sy * inv, sz * inv)
