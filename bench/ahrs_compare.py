"""Benchmark ``ahrs-compare``: fcd's Mahony AHRS against the ``ahrs`` package's filters on one SITL flight.

A SITL flight with ``gnss-module`` noise (MPU-9250 / AK8963 figures) is recorded
once, and calibrated as a pilot would have (gyro bias and level at rest, the
compass turned through every attitude): the daemon's own core takes off in Guided to 5 m, flies four 6 m legs at
its waypoint speed and hovers, and every gyro, accelerometer and magnetometer
sample is kept with the plant's true attitude at the gyro samples.  Each filter
then runs over the same samples, one step per gyro sample with the latest
accelerometer and magnetometer values, and is scored after ``SETTLE_S``:

* ``tilt_rms_deg``: RMS of the angle between the estimated and the true
  world-up direction in the body (roll and pitch);
* ``rms_deg``: RMS of the angle of the rotation from the estimate to the truth
  (tilt and heading);
* ``step_p50_us`` / ``step_p99_us``: cost of one filter step.

The field of the recorded flight has no declination, so that every filter's
notion of North (magnetic) is the truth's; the ``ahrs`` package's Madgwick
filter works in North-West-Up and is rotated into ENU before scoring.  The
package is optional: without it only fcd's filter is measured.
"""

from __future__ import annotations

import math
import time

import numpy as np

from bench.registry import benchmark, percentile_us

__all__ = ["record_flight", "compare_filters", "SETTLE_S"]

#: Scoring starts after this much of the flight [s] (every filter's initial convergence).
SETTLE_S = 2.0
#: Rotation from North-West-Up to East-North-Up (+90 deg about up), (w, x, y, z).
_ENU_FROM_NWU = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])


def record_flight(seconds: float = 40.0, seed: int = 0, noise: str = "gnss-module"):
    """The samples and the truth of one SITL flight (module docstring).

    Returns
    -------
    samples : list of SensorSample
        Gyro, accelerometer and magnetometer samples in time order, calibrated (gyro bias and level
        from the first 2.5 s at rest, compass from a rotation of the same simulated part).
    truth : dict
        Gyro sample time [s] -> true quaternion (x, y, z, w), body FLU -> ENU.
    """
    from fcd.flight.core import FlightCore
    from fcd.flight.period import run_period
    from fcd.frames import quaternion_from_thesis_euler
    from fcd.messages import AccelSample, GyroSample, MagSample
    from fcd.parameter_table import vehicle_parameters
    from sitl.sensors.suite import earth_field_enu_ut
    from sitl.vehicle import make_sitl_vehicle

    core = FlightCore(vehicle_parameters())
    hardware = make_sitl_vehicle(core.vehicle, core.period_s, noise=noise, seed=seed)
    suite = hardware.simulation.sensors
    suite.earth_field_enu_ut = earth_field_enu_ut(declination_deg=0.0)
    samples, truth = [], {}
    sample = suite.sample

    def recording(plant_truth):
        out = sample(plant_truth)
        for s in out:
            if type(s) in (AccelSample, GyroSample, MagSample):
                samples.append(s)
                if type(s) is GyroSample:
                    truth[s.t_s] = quaternion_from_thesis_euler(*plant_truth.euler_rad)
        return out

    suite.sample = recording

    def fly(duration_s):
        for _ in range(int(round(duration_s / core.period_s))):
            run_period(core, hardware)

    fly(3.0)
    assert core.set_mode("guided").ok and core.arm().ok and core.takeoff(5.0).ok
    fly(8.0)
    for east, north in ((6.0, 0.0), (6.0, 6.0), (0.0, 6.0), (0.0, 0.0)):
        core.go_to_local((east, north, core.home_enu_m[2] + 5.0))
        fly(6.0)
    fly(max(0.0, seconds - 35.0))
    return _calibrated(samples, noise, seed), truth


def _calibrated(samples, noise: str, seed: int):
    """The samples with the calibration a pilot would have done: gyro and level from the first 2.5 s at rest,
    the compass from turning the same simulated vehicle (:func:`sitl.compass_calibration.turned_compass_calibration`)."""
    from fcd.messages import AccelSample, GyroSample
    from fcd.parameter_table import vehicle_parameters
    from fcd.sensors.calibration import Corrections, accel_level, gyro_bias
    from sitl.compass_calibration import turned_compass_calibration
    from sitl.sensors.suite import earth_field_enu_ut

    rest = [s for s in samples if s.t_s < 2.5]
    params = vehicle_parameters()
    for axis, v in zip("XYZ", gyro_bias([s.rate_flu_rads for s in rest if type(s) is GyroSample])):
        params.set(f"INS_GYROFFS_{axis}", float(v))
    for axis, v in zip("XYZ", accel_level([s.accel_flu_mps2 for s in rest if type(s) is AccelSample])):
        params.set(f"INS_ACCOFFS_{axis}", float(v))
    for name, v in turned_compass_calibration(noise, seed, earth_field_enu_ut=earth_field_enu_ut(
            declination_deg=0.0)).items():
        params.set(name, v)
    corrections = Corrections.from_params(params)
    return [corrections.apply(s) for s in samples]


def _angle_deg(q_est_xyzw, q_true_xyzw) -> tuple[float, float]:
    """(3-D, tilt) error angles [deg] between two body -> world quaternions."""
    a, b = np.asarray(q_est_xyzw), np.asarray(q_true_xyzw)
    dot = abs(float(np.dot(a, b)))
    full = 2.0 * math.degrees(math.acos(min(1.0, dot)))

    def up(q):
        x, y, z, w = q
        return np.array([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z])

    tilt = math.degrees(math.acos(min(1.0, float(np.dot(up(a), up(b))))))
    return full, tilt


class _Fcd:
    name = "fcd Mahony (numba)"

    def __init__(self):
        from fcd.estimation.ahrs import AttitudeEstimator

        self.filter = AttitudeEstimator()

    def step(self, gyro, accel, mag):
        out = self.filter.update([accel, mag, gyro])
        return out[0].quat_xyzw if out else None


class _Package:
    """One of the ``ahrs`` package's filters, stepped as its docs show (q in (w, x, y, z))."""

    def __init__(self, name, make, call, nwu=False, gravity_sign=1.0):
        self.name, self.filter, self.call, self.nwu = name, make(), call, nwu
        self.gravity_sign = gravity_sign  # -1: the filter wants the gravity vector, not the specific force
        self.q = None

    def step(self, gyro, accel, mag):
        from fcd.estimation.ahrs import quaternion_from_accel_mag

        g, a, m = (np.array(gyro.rate_flu_rads), np.array(accel.accel_flu_mps2), np.array(mag.field_flu_ut))
        if self.q is None:
            x, y, z, w = quaternion_from_accel_mag(a, m)
            q = np.array([w, x, y, z])
            if self.nwu:  # the start in the filter's own world
                q = _product(_conjugate(_ENU_FROM_NWU), q)
            self.q = q
            return None
        self.q = self.call(self.filter, self.q, g, self.gravity_sign * a, m)
        q = _product(_ENU_FROM_NWU, self.q) if self.nwu else self.q
        return (q[1], q[2], q[3], q[0])


def _product(p, q):
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array([pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw])


def _conjugate(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def _filters(rate_hz: float):
    out = [_Fcd()]
    try:
        from ahrs.filters import EKF, Madgwick, Mahony
    except ImportError:
        return out, False
    from sitl.sensors.suite import earth_field_enu_ut

    field = np.array(earth_field_enu_ut(declination_deg=0.0))
    out.append(_Package("ahrs Mahony (updateMARG)", lambda: Mahony(frequency=rate_hz),
                        lambda f, q, g, a, m: f.updateMARG(q, g, a, m)))
    out.append(_Package("ahrs Mahony (updateMARG, k_P 0.05, k_I 0.005)",
                        lambda: Mahony(frequency=rate_hz, k_P=0.05, k_I=0.005),
                        lambda f, q, g, a, m: f.updateMARG(q, g, a, m)))
    out.append(_Package("ahrs Madgwick (updateMARG)", lambda: Madgwick(frequency=rate_hz),
                        lambda f, q, g, a, m: f.updateMARG(q, g, a, m), nwu=True))
    out.append(_Package("ahrs EKF (MARG, ENU)",
                        lambda: EKF(frequency=rate_hz, frame="ENU", magnetic_ref=field / np.linalg.norm(field),
                                    mag=np.zeros((1, 3))),
                        lambda f, q, g, a, m: f.update(q, g, a, m), gravity_sign=-1.0))
    return out, True


def compare_filters(samples, truth, rate_hz: float = 200.0) -> list[dict]:
    """Score every filter on the recorded flight (module docstring); one dict per filter."""
    from fcd.messages import AccelSample, GyroSample, MagSample

    filters, _ = _filters(rate_hz)
    start = min(truth) + SETTLE_S
    rows = []
    for f in filters:
        accel = mag = None
        errors, tilts, costs = [], [], []
        for s in samples:
            kind = type(s)
            if kind is AccelSample:
                accel = s
            elif kind is MagSample:
                mag = s
            elif kind is GyroSample and accel is not None and mag is not None:
                t0 = time.perf_counter()
                q = f.step(s, accel, mag)
                costs.append(time.perf_counter() - t0)
                if q is not None and s.t_s >= start:
                    full, tilt = _angle_deg(q, truth[s.t_s])
                    errors.append(full)
                    tilts.append(tilt)
        rows.append({"filter": f.name, "tilt_rms_deg": float(np.sqrt(np.mean(np.square(tilts)))),
                     "rms_deg": float(np.sqrt(np.mean(np.square(errors)))),
                     "max_deg": float(np.max(errors)),
                     "step_p50_us": percentile_us(costs[10:], 50), "step_p99_us": percentile_us(costs[10:], 99)})
    return rows


@benchmark("ahrs-compare", "fcd's Mahony AHRS vs the ahrs package's Mahony, Madgwick and EKF on one SITL flight "
                           "(gnss-module noise): attitude RMS error and cost per step")
def run(seconds: float | None = None) -> dict:
    samples, truth = record_flight(seconds or 40.0)
    rows = compare_filters(samples, truth)
    result = {"gyro_steps": len(truth)}
    for row in rows:
        key = row["filter"].split(" (")[0].lower().replace(" ", "_")
        for name in ("tilt_rms_deg", "rms_deg", "max_deg", "step_p50_us", "step_p99_us"):
            result[f"{key}_{name}"] = row[name]
    return result


if __name__ == "__main__":
    s, t = record_flight()
    for row in compare_filters(s, t):
        print(f"| {row['filter']} | {row['tilt_rms_deg']:.2f} | {row['rms_deg']:.2f} | {row['max_deg']:.2f} | "
              f"{row['step_p50_us']:.1f} | {row['step_p99_us']:.1f} |")
