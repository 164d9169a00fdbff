"""The attitude from gyroscope, accelerometer and magnetometer: the measurement the Kalman filter consumes.

The thesis's phone fused its own attitude (Android's rotation-vector sensor,
eq. 4.43); a single-board computer or a phone read through IIO delivers the
raw rates, specific force and field, so fcd fuses them itself.
:class:`AttitudeEstimator` turns the samples of one control period into an
:class:`fcd.messages.AttitudeSample` (quaternion body FLU -> world ENU,
scalar-last), exactly what the rotation-vector path hands the filter, so the
Kalman filter cannot tell the two apart.

Filter
    A Mahony explicit complementary filter on SO(3) (Mahony, Hamel, Pflimlin,
    "Nonlinear complementary filters on the special orthogonal group", IEEE
    TAC 53(5), 2008), with its integral term as a gyro-bias estimate:

    * the rotation is integrated from the gyroscope at its own rate (one
      step per gyro sample, 200 Hz in SITL, whatever the IIO device gives);
    * the accelerometer corrects tilt through e_a = a_n x v, v the world's up
      expressed in the body, weighted by ``accel_gain`` and only while the
      specific force is within ``accel_trust_band`` of g (a vehicle that
      accelerates hard does not measure gravity);
    * the magnetometer corrects heading only: its error is projected on v,
      so a disturbed field never tilts the estimate, and its reference is the
      measured field's own horizontal direction (the declination is the
      world model's business: ``declination_rad`` rotates it to true North);
    * the integral of the error, gain ``bias_gain``, tracks the gyro's bias.

    Initialisation is the TRIAD solution of the first accelerometer and
    magnetometer samples (gyro steps before them are skipped).  One attitude
    sample per period is emitted, stamped with the period's last gyro sample,
    so the filter sees the loop rate (>= 100 Hz).
Why this and not the ``ahrs`` package
    Measured by ``fcd bench ahrs-compare`` on one recorded SITL flight
    (``gnss-module`` noise: MPU-9250 and AK8963 figures, calibrated as a pilot
    would: gyro and level at rest, the compass turned through every attitude;
    Guided take-off to 5 m, four 6 m legs, hover; 40 s, 200 Hz gyro): the error
    is the angle of the rotation from estimate to truth (3-D) and between the
    estimated and true up directions (tilt), RMS after 2 s; the cost is one
    filter step (one gyro sample) on the 2-core development machine under load.

    =============================================  ========  ======  =======  =======  =======
    filter (ahrs 0.4.0 for the package)            tilt RMS  3-D RMS 3-D max  step p50 step p99
                                                   deg       deg     deg      us       us
    =============================================  ========  ======  =======  =======  =======
    fcd Mahony, this module (numba)                0.29      0.30    0.57     2.4      4.5
    ahrs Mahony, its defaults (k_P 1, k_I 0.3)     2.08      2.18    5.94     77       400
    ahrs Mahony, k_P 0.05, k_I 0.005 (our gains)   0.28      0.38    0.64     77       296
    ahrs Madgwick, its default gain                1.67      1.73    5.03     65       185
    ahrs EKF, MARG, ENU                            1.26      1.29    3.54     139      687
    =============================================  ========  ======  =======  =======  =======

    With the same gains the package's Mahony is as good on tilt; its heading is
    worse because its magnetometer term also tilts the estimate, where ours
    corrects the heading only.  The defaults of all three (tuned for hand-held
    motion) trust the accelerometer far more than a multirotor can: in flight it
    measures the thrust, not gravity, so they pull the estimate towards level
    during every manoeuvre.  Each of the package's steps allocates numpy arrays,
    30 to 300 times our cost, beside a 10 ms period that holds everything else.
    So: our own filter, with the package's Mahony as the reference it matches.
Cost
    One compiled numba kernel on a preallocated state (2.4 us a gyro step,
    median, above); compiled on first use, cached on disk by numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fcd.errors import ParameterError
from fcd.kernels import kernel
from fcd.messages import AccelSample, AttitudeSample, GyroSample, MagSample, SensorSample

__all__ = ["AhrsConfig", "AttitudeEstimator", "quaternion_from_accel_mag"]

# State vector layout: quaternion (x, y, z, w), integral (gyro-bias) term, initialised flag.
_QX, _QY, _QZ, _QW, _BX, _BY, _BZ, _INIT = range(8)
_STATE = 8


@dataclass(frozen=True)
class AhrsConfig:
    """Gains of :class:`AttitudeEstimator` (module docstring).

    Every field must be a finite number (not a bool) in its range below, ends
    included; anything else raises :class:`fcd.errors.ParameterError` naming it.

    Parameters
    ----------
    accel_gain : float
        Proportional gain of the tilt correction [rad/s per unit error], 0..20.
    mag_gain : float
        Proportional gain of the heading correction [rad/s per unit error], 0..20.
    bias_gain : float
        Integral gain, the gyro-bias tracking [rad/s^2 per unit error], 0..5.
    accel_trust_band : float
        The accelerometer corrects only while | |a| / g - 1 | < this, 0..1.
    declination_rad : float
        Magnetic declination, positive East of true North [rad], -pi..pi.
    gravity_mps2 : float
        g [m/s^2], 1e-3..100.
    max_dt_s : float
        A gap between gyro samples longer than this is integrated as this [s], 1e-4..1.
    """

    accel_gain: float = 0.05
    mag_gain: float = 0.5
    bias_gain: float = 0.005
    accel_trust_band: float = 0.15
    declination_rad: float = 0.0
    gravity_mps2: float = 9.807
    max_dt_s: float = 0.05

    def __post_init__(self) -> None:
        for name, low, high in (("accel_gain", 0.0, 20.0), ("mag_gain", 0.0, 20.0), ("bias_gain", 0.0, 5.0),
                                ("accel_trust_band", 0.0, 1.0), ("declination_rad", -math.pi, math.pi),
                                ("gravity_mps2", 1e-3, 100.0), ("max_dt_s", 1e-4, 1.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not low <= value <= high:
                raise ParameterError(name, value, f"a number in {low:g}..{high:g}")


@kernel("b1(f8[::1], f8, f8, f8, f8, f8, f8, f8)")
def _triad(state, ax, ay, az, mx, my, mz, dec):
    """Set the quaternion from one accel and one mag vector; False if they are degenerate."""
    na = math.sqrt(ax * ax + ay * ay + az * az)
    if na < 1e-6:
        return False
    ux, uy, uz = ax / na, ay / na, az / na  # world up in the body
    # east = m x up, north = up x east (ENU: y x z = x)
    ex, ey, ez = my * uz - mz * uy, mz * ux - mx * uz, mx * uy - my * ux
    ne = math.sqrt(ex * ex + ey * ey + ez * ez)
    if ne < 1e-9:
        return False
    ex, ey, ez = ex / ne, ey / ne, ez / ne
    nx, ny, nz = uy * ez - uz * ey, uz * ex - ux * ez, ux * ey - uy * ex
    # magnetic north -> true north: rotate the world frame about up by the declination
    c, s = math.cos(dec), math.sin(dec)
    tex, tey, tez = c * ex + s * nx, c * ey + s * ny, c * ez + s * nz
    tnx, tny, tnz = -s * ex + c * nx, -s * ey + c * ny, -s * ez + c * nz
    # R (body -> world) has rows east, north, up (each a world axis in body coordinates)
    r00, r01, r02 = tex, tey, tez
    r10, r11, r12 = tnx, tny, tnz
    r20, r21, r22 = ux, uy, uz
    trace = r00 + r11 + r22
    if trace > 0.0:
        s4 = math.sqrt(trace + 1.0) * 2.0
        qw, qx, qy, qz = 0.25 * s4, (r21 - r12) / s4, (r02 - r20) / s4, (r10 - r01) / s4
    elif r00 > r11 and r00 > r22:
        s4 = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        qw, qx, qy, qz = (r21 - r12) / s4, 0.25 * s4, (r01 + r10) / s4, (r02 + r20) / s4
    elif r11 > r22:
        s4 = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        qw, qx, qy, qz = (r02 - r20) / s4, (r01 + r10) / s4, 0.25 * s4, (r12 + r21) / s4
    else:
        s4 = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
        qw, qx, qy, qz = (r10 - r01) / s4, (r02 + r20) / s4, (r12 + r21) / s4, 0.25 * s4
    state[_QX], state[_QY], state[_QZ], state[_QW] = qx, qy, qz, qw
    state[_INIT] = 1.0
    return True


@kernel("void(f8[::1], f8, f8, f8, f8, f8, f8, f8, b1, f8, f8, f8, b1, f8, f8, f8, f8, f8, f8)")
def _step(state, wx, wy, wz, dt, ax, ay, az, use_accel, mx, my, mz, use_mag, kp_a, kp_m, ki, band, g, dec):
    """One Mahony step: the error terms, the bias integral, the quaternion's integration."""
    qx, qy, qz, qw = state[_QX], state[_QY], state[_QZ], state[_QW]
    # v = R^T [0, 0, 1]: the world's up in the body (third row of R)
    vx = 2.0 * (qx * qz - qw * qy)
    vy = 2.0 * (qy * qz + qw * qx)
    vz = qw * qw - qx * qx - qy * qy + qz * qz
    ex = ey = ez = 0.0
    if use_accel:
        na = math.sqrt(ax * ax + ay * ay + az * az)
        if na > 1e-6 and abs(na / g - 1.0) < band:
            ax, ay, az = ax / na, ay / na, az / na
            ex += kp_a * (ay * vz - az * vy)
            ey += kp_a * (az * vx - ax * vz)
            ez += kp_a * (ax * vy - ay * vx)
    if use_mag:
        nm = math.sqrt(mx * mx + my * my + mz * mz)
        if nm > 1e-9:
            mx, my, mz = mx / nm, my / nm, mz / nm
            # the field in the world: h = R m; its reference direction keeps h's horizontal magnitude,
            # pointing at magnetic north (true north rotated by the declination)
            r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
            r01 = 2.0 * (qx * qy - qw * qz)
            r02 = 2.0 * (qx * qz + qw * qy)
            r10 = 2.0 * (qx * qy + qw * qz)
            r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
            r12 = 2.0 * (qy * qz - qw * qx)
            hx = r00 * mx + r01 * my + r02 * mz
            hy = r10 * mx + r11 * my + r12 * mz
            hz = vx * mx + vy * my + vz * mz
            bh = math.sqrt(hx * hx + hy * hy)
            bx, by = bh * math.sin(dec), bh * math.cos(dec)
            # w = R^T [bx, by, hz]
            r20, r21, r22 = vx, vy, vz
            wx_, wy_, wz_ = (r00 * bx + r10 * by + r20 * hz, r01 * bx + r11 * by + r21 * hz,
                             r02 * bx + r12 * by + r22 * hz)
            cx, cy, cz = my * wz_ - mz * wy_, mz * wx_ - mx * wz_, mx * wy_ - my * wx_
            along = cx * vx + cy * vy + cz * vz  # heading only: the part about the world's up
            ex += kp_m * along * vx
            ey += kp_m * along * vy
            ez += kp_m * along * vz
    if ki > 0.0:
        state[_BX] += ki * ex * dt
        state[_BY] += ki * ey * dt
        state[_BZ] += ki * ez * dt
    wx += ex + state[_BX]
    wy += ey + state[_BY]
    wz += ez + state[_BZ]
    # q' = 1/2 q (x) (0, w); integrated over dt with the exact rotation of a constant rate
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    half = 0.5 * rate * dt
    if rate > 1e-12:
        s = math.sin(half) / rate
        dx, dy, dz, dw = wx * s, wy * s, wz * s, math.cos(half)
    else:
        dx, dy, dz, dw = 0.5 * wx * dt, 0.5 * wy * dt, 0.5 * wz * dt, 1.0
    nx = qw * dx + qx * dw + qy * dz - qz * dy
    ny = qw * dy - qx * dz + qy * dw + qz * dx
    nz = qw * dz + qx * dy - qy * dx + qz * dw
    nw = qw * dw - qx * dx - qy * dy - qz * dz
    n = math.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
    state[_QX], state[_QY], state[_QZ], state[_QW] = nx / n, ny / n, nz / n, nw / n


def quaternion_from_accel_mag(accel_flu, field_flu, declination_rad: float = 0.0) -> tuple[float, ...] | None:
    """The attitude (x, y, z, w), body FLU -> world ENU, of a vehicle at rest (TRIAD); None if degenerate.

    Examples
    --------
    >>> q = quaternion_from_accel_mag((0.0, 0.0, 9.8), (20.0, 0.0, -10.0))  # level, nose North
    >>> [round(a, 6) for a in q]
    [0.0, 0.0, 0.707107, 0.707107]
    """
    state = np.zeros(_STATE)
    if not _triad(state, *map(float, accel_flu), *map(float, field_flu), float(declination_rad)):
        return None
    return tuple(float(v) for v in state[:4])


class AttitudeEstimator:
    """Gyro, accelerometer and magnetometer samples in, one attitude sample per period out.

    Parameters
    ----------
    config : AhrsConfig, optional
    use_mag : bool
        False: heading from the gyro alone (a magnetometer that failed, or none).

    Examples
    --------
    >>> from fcd.messages import AccelSample, GyroSample, MagSample
    >>> ahrs = AttitudeEstimator()
    >>> out = ahrs.update([AccelSample(0.0, (0.0, 0.0, 9.807)), MagSample(0.0, (0.0, 20.0, -10.0)),
    ...                    GyroSample(0.005, (0.0, 0.0, 0.0))])
    >>> [round(a, 6) for a in out[0].quat_xyzw]   # level, nose East: the identity
    [0.0, 0.0, 0.0, 1.0]
    """

    def __init__(self, config: AhrsConfig | None = None, use_mag: bool = True) -> None:
        self.config = config or AhrsConfig()
        self.use_mag = use_mag
        self._state = np.zeros(_STATE)
        self._accel: tuple[float, float, float] | None = None
        self._mag: tuple[float, float, float] | None = None
        self._gyro_t_s: float | None = None
        #: Gyro steps integrated since start.
        self.steps = 0

    @property
    def initialised(self) -> bool:
        return bool(self._state[_INIT])

    @property
    def quat_xyzw(self) -> tuple[float, float, float, float]:
        return tuple(float(v) for v in self._state[:4])

    @property
    def gyro_bias_flu_rads(self) -> tuple[float, float, float]:
        """The integral term: minus the gyro bias it has learnt [rad/s]."""
        return tuple(-float(v) for v in self._state[_BX:_BZ + 1])

    def forget_accel(self) -> None:
        """Stop correcting with the last accelerometer value (the accelerometer failed): gyro only."""
        self._accel = None

    def reset(self) -> None:
        """Start again from the next accelerometer and magnetometer samples."""
        self._state[:] = 0.0
        self._gyro_t_s = None

    def update(self, samples: list[SensorSample]) -> list[AttitudeSample]:
        """Integrate this period's samples (oldest first); the attitude at the last gyro sample, if any."""
        cfg = self.config
        state = self._state
        last_t = None
        for s in samples:
            kind = type(s)
            if kind is AccelSample:
                self._accel = s.accel_flu_mps2
            elif kind is MagSample:
                self._mag = s.field_flu_ut
            elif kind is GyroSample:
                if not state[_INIT]:
                    if self._accel is None or (self._mag is None and self.use_mag):
                        continue
                    mag = self._mag if self.use_mag else _perpendicular(self._accel)
                    if not _triad(state, *self._accel, *mag, cfg.declination_rad):
                        continue
                    self._gyro_t_s = s.t_s
                    last_t = s.t_s
                    continue
                dt = s.t_s - self._gyro_t_s if self._gyro_t_s is not None else 0.0
                if dt <= 0.0:
                    continue
                self._gyro_t_s = s.t_s
                accel = self._accel
                mag = self._mag if self.use_mag else None
                w = s.rate_flu_rads
                _step(state, w[0], w[1], w[2], min(dt, cfg.max_dt_s),
                      *(accel if accel is not None else (0.0, 0.0, 0.0)), accel is not None,
                      *(mag if mag is not None else (0.0, 0.0, 0.0)), mag is not None,
                      cfg.accel_gain, cfg.mag_gain, cfg.bias_gain, cfg.accel_trust_band, cfg.gravity_mps2,
                      cfg.declination_rad)
                self.steps += 1
                last_t = s.t_s
        if last_t is None:
            return []
        return [AttitudeSample(last_t, (float(state[0]), float(state[1]), float(state[2]), float(state[3])))]


def _perpendicular(v) -> tuple[float, float, float]:
    """Some vector not parallel to ``v`` (a heading of 'whatever the body's x is' without a magnetometer)."""
    return (1.0, 0.0, 0.0) if abs(v[0]) < 0.9 * math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) else (0.0, 1.0, 0.0)
