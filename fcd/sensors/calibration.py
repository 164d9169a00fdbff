"""Sensor calibration: the fits (pure functions), the runs that collect their samples, the stored corrections.

What is calibrated, how, and where the result goes (parameters declared here,
stored by the parameter store like any other):

==============  ==========================================  =================================
calibration     from                                        parameters
==============  ==========================================  =================================
gyro            the mean rate over ``CAL_GYRO_S`` at rest    ``INS_GYROFFS_X/Y/Z`` [rad/s]
accel level     the mean specific force over ``CAL_ACC_S``   ``INS_ACCOFFS_X/Y/Z`` [m/s^2]
                level and at rest, less (0, 0, g) / scale
accel six       the mean specific force over ``CAL_ACC_S``   ``INS_ACCOFFS_X/Y/Z`` [m/s^2],
positions       in each of :data:`ACCEL_POSITIONS`, at       ``INS_ACCSCAL_X/Y/Z``
                rest; an axis-aligned ellipsoid fitted to
                the six means (:func:`fit_accel_six`)
mag             an ellipsoid fitted to the field recorded    ``COMPASS_OFS_X/Y/Z`` [uT] (hard
                while the vehicle is turned through every    iron), ``COMPASS_DIA_X/Y/Z``,
                attitude (``CAL_MAG_S``)                     ``COMPASS_ODI_X/Y/Z`` (soft iron)
baro            the mean pressure over ``CAL_BARO_S``        ``BARO_GND_PRESS`` [hPa]
==============  ==========================================  =================================

A corrected sample is ``gyro - INS_GYROFFS``, ``INS_ACCSCAL * (accel - INS_ACCOFFS)`` (per axis) and
``W (mag - COMPASS_OFS)`` with W the symmetric soft-iron matrix (diagonal DIA,
off-diagonals ODI: xy, xz, yz), ArduPilot's parameter layout; the barometer's
ground pressure becomes the Kalman filter's ground reference.

Ellipsoid fit
    The field measured through hard iron b and soft iron A^-1 lies on the
    ellipsoid (m - b)^T M (m - b) = 1.  Its nine coefficients solve a linear
    least-squares problem in the samples (x^2, y^2, z^2, 2xy, 2xz, 2yz, 2x, 2y,
    2z); the centre is b, and W = r sqrt(M) (symmetric square root) maps it to
    a sphere of the mean corrected radius r, so the field's magnitude is kept.
    A fit is refused when the samples do not cover the sphere (fewer than
    :data:`MAG_MIN_OCTANTS` of the eight octants around the centre), when M is
    not positive definite, or when the residual exceeds
    :data:`MAG_MAX_RESIDUAL` of r.
Six positions
    ArduPilot's procedure (AP_AccelCal): the vehicle is asked for each position of
    :data:`ACCEL_POSITIONS` in turn, numbered 1..6 in that order as ArduPilot
    numbers them; the user confirms that it stands so, the accelerometer is
    recorded for ``CAL_ACC_S``, and after the sixth the offsets and scales
    making every mean of length g are fitted (:class:`SixPositionRun`).  A
    position that is not the one asked (its mean more than
    :data:`POSITION_MAX_ERROR_DEG` from the expected direction), a vehicle that
    moved, or scales outside ``INS_ACCSCAL``'s range fail the whole
    calibration, as ArduPilot's does.
Refusals
    Every fit says why it failed in one line ("moved during gyro calibration:
    rate spread 0.21 rad/s > 0.05 rad/s"); nothing is stored then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fcd.messages import AccelSample, BaroSample, GyroSample, MagSample, SensorSample
from fcd.params.registry import declare

__all__ = ["CalibrationError", "CalibrationResult", "CalibrationRun", "CALIBRATIONS", "Corrections",
           "gyro_bias", "accel_level", "fit_ellipsoid", "ground_pressure", "MAG_MIN_OCTANTS", "MAG_MAX_RESIDUAL",
           "ACCEL_POSITIONS", "POSITION_UP_FLU", "POSITION_MAX_ERROR_DEG", "ACCEL_SCALE_RANGE", "fit_accel_six",
           "SixPositionRun"]

#: The accelerometer scales a calibration may find (ArduPilot's bounds).
ACCEL_SCALE_RANGE = (0.8, 1.2)
for _axis in "XYZ":
    declare(f"INS_GYROFFS_{_axis}", float, 0.0, "rad/s", -0.5, 0.5, f"Gyro bias about body {_axis} (calibration).")
    declare(f"INS_ACCOFFS_{_axis}", float, 0.0, "m/s^2", -3.5, 3.5, f"Accelerometer offset along body {_axis}.")
    declare(f"INS_ACCSCAL_{_axis}", float, 1.0, "", *ACCEL_SCALE_RANGE, f"Accelerometer scale along body {_axis}.")
    declare(f"COMPASS_OFS_{_axis}", float, 0.0, "uT", -200.0, 200.0, f"Magnetometer hard-iron offset along {_axis}.")
    declare(f"COMPASS_DIA_{_axis}", float, 1.0, "", 0.2, 5.0, f"Magnetometer soft-iron diagonal {_axis}{_axis}.")
for _pair in ("X", "Y", "Z"):
    declare(f"COMPASS_ODI_{_pair}", float, 0.0, "", -1.0, 1.0,
            {"X": "Magnetometer soft-iron off-diagonal xy.", "Y": "Magnetometer soft-iron off-diagonal xz.",
             "Z": "Magnetometer soft-iron off-diagonal yz."}[_pair])
declare("BARO_GND_PRESS", float, 0.0, "hPa", 0.0, 1100.0,
        "Ground pressure of the barometer (calibration; 0: taken from the first samples at start).")
declare("CAL_GYRO_S", float, 2.0, "s", 0.5, 30.0, "Length of the gyro calibration at rest.")
declare("CAL_ACC_S", float, 2.0, "s", 0.5, 30.0,
        "Length of the accelerometer level calibration, and of each position of the six-position one.")
declare("CAL_MAG_S", float, 60.0, "s", 10.0, 300.0, "Longest magnetometer calibration (turn the vehicle).")
declare("CAL_BARO_S", float, 2.0, "s", 0.5, 30.0, "Length of the barometer ground calibration.")

#: The samples of a mag calibration must reach at least this many octants around the fitted centre.
MAG_MIN_OCTANTS = 8
#: Largest RMS residual of the corrected field, as a fraction of its radius.
MAG_MAX_RESIDUAL = 0.05
#: Largest spread (standard deviation, per axis) of the gyro at rest [rad/s], and of the accelerometer [m/s^2].
GYRO_REST_SPREAD_RADS = 0.05
ACCEL_REST_SPREAD_MPS2 = 0.5
#: A level calibration refuses a vehicle tilted more than this [deg].
LEVEL_MAX_TILT_DEG = 10.0
#: The six positions of ArduPilot's accelerometer calibration, in its order (numbered 1..6), as its prompts name them.
ACCEL_POSITIONS = ("level", "on its LEFT side", "on its RIGHT side", "nose DOWN", "nose UP", "on its BACK")
#: Where "up" points in body axes (FLU) in each position: the direction of the specific force at rest.
POSITION_UP_FLU = ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (1.0, 0.0, 0.0),
                   (0.0, 0.0, -1.0))
#: Largest RMS of |corrected mean| - g over the six positions [m/s^2].
ACCEL_MAX_RESIDUAL_MPS2 = 0.2
#: A position whose mean specific force is further than this from its "up" is not the position asked [deg].
POSITION_MAX_ERROR_DEG = 30.0
_MAG_MIN_SAMPLES = 200
_MAG_GOOD_SAMPLES = 1500


class CalibrationError(ValueError):
    """A calibration that cannot be trusted; the message is the one-line reason."""


@dataclass(frozen=True)
class CalibrationResult:
    """A finished calibration: the parameters to store and a one-line report."""

    name: str
    params: dict[str, float]
    report: str
    #: RMS residual of the fit in the sensor's unit (compass: uT, six positions: m/s^2; 0: no fit).
    fit_rms: float = 0.0


def _arrays(samples, kind, field) -> np.ndarray:
    values = [getattr(s, field) for s in samples if isinstance(s, kind)]
    return np.asarray(values, dtype=float).reshape(-1, 3 if kind is not BaroSample else 1)


def gyro_bias(rates_flu_rads) -> np.ndarray:
    """The gyro bias [rad/s] from rates recorded at rest (N x 3).

    Raises
    ------
    CalibrationError
        Too few samples, or the vehicle moved.

    Examples
    --------
    >>> [round(float(v), 6) for v in gyro_bias([[0.01, -0.02, 0.0]] * 50)]
    [0.01, -0.02, 0.0]
    """
    return np.mean(_at_rest(rates_flu_rads, "gyro", "rate spread", GYRO_REST_SPREAD_RADS, "rad/s"), axis=0)


def _at_rest(vectors, name: str, what: str, limit: float, unit: str) -> np.ndarray:
    """``vectors`` (N x 3) if there are enough of them and their spread says the vehicle kept still."""
    v = np.asarray(vectors, dtype=float).reshape(-1, 3)
    if len(v) < 20:
        raise CalibrationError(f"{name} calibration: {len(v)} samples, at least 20 needed")
    spread = float(np.max(np.std(v, axis=0)))
    if spread > limit:
        raise CalibrationError(f"moved during {name} calibration: {what} {spread:.2f} {unit} > {limit:g} {unit}")
    return v


def accel_level(forces_flu_mps2, gravity_mps2: float = 9.807, scale=(1.0, 1.0, 1.0)) -> np.ndarray:
    """The accelerometer offsets [m/s^2] from specific forces recorded level and at rest (N x 3).

    The vehicle is taken to be level: the offset is what makes the corrected mean
    (0, 0, g) with the stored ``scale`` (``INS_ACCSCAL``), and it also absorbs a
    small board tilt (the level the pilot chose).

    Examples
    --------
    >>> [round(float(v), 3) for v in accel_level([[0.1, -0.05, 9.9]] * 50)]
    [0.1, -0.05, 0.093]
    """
    mean = np.mean(_at_rest(forces_flu_mps2, "accelerometer", "spread", ACCEL_REST_SPREAD_MPS2, "m/s^2"), axis=0)
    tilt = math.degrees(math.atan2(math.hypot(mean[0], mean[1]), mean[2]))
    if tilt > LEVEL_MAX_TILT_DEG:
        raise CalibrationError(f"not level for the accelerometer calibration: tilt {tilt:.0f} deg > "
                               f"{LEVEL_MAX_TILT_DEG:g} deg")
    return mean - np.array([0.0, 0.0, gravity_mps2]) / np.asarray(scale, dtype=float)


def fit_accel_six(means_flu_mps2, gravity_mps2: float = 9.807) -> tuple[np.ndarray, np.ndarray, float]:
    """Offsets and scales from the mean specific forces of the six positions (module docstring).

    Fits the axis-aligned ellipsoid ``|scale * (mean - offset)| = g`` by Gauss-Newton,
    from the estimate each axis's two opposite positions give.

    Parameters
    ----------
    means_flu_mps2 : array_like, 6 x 3
        The means in :data:`ACCEL_POSITIONS` order [m/s^2].
    gravity_mps2 : float

    Returns
    -------
    offset_mps2 : ndarray (3,)
    scale : ndarray (3,)
    residual_mps2 : float
        RMS of ``|corrected mean| - g``.

    Raises
    ------
    CalibrationError
        Scales outside :data:`ACCEL_SCALE_RANGE`, or a fit that does not converge.

    Examples
    --------
    >>> g = 9.807
    >>> up = np.array(POSITION_UP_FLU)
    >>> offset, scale, residual = fit_accel_six(up * g / np.array([1.02, 0.99, 1.0]) + [0.1, -0.2, 0.3])
    >>> [round(float(v), 4) for v in offset], [round(float(v), 4) for v in scale]
    ([0.1, -0.2, 0.3], [1.02, 0.99, 1.0])
    """
    m = np.asarray(means_flu_mps2, dtype=float).reshape(6, 3)
    g = gravity_mps2
    # Each axis is +g in one position and -g in another: their mean is the offset, their spread 2 g / scale.
    plus, minus = (4, 2, 0), (3, 1, 5)  # nose up, right side, level; nose down, left side, back
    offset = np.array([(m[p, i] + m[n, i]) / 2.0 for i, (p, n) in enumerate(zip(plus, minus))])
    spread = np.array([m[p, i] - m[n, i] for i, (p, n) in enumerate(zip(plus, minus))])
    if np.any(spread <= 0.0):
        raise CalibrationError("accelerometer calibration: an axis reads the same up and down")
    scale = 2.0 * g / spread
    for _ in range(20):
        c = scale * (m - offset)
        length = np.linalg.norm(c, axis=1)
        residuals = length - g
        jacobian = np.hstack([-(c * scale) / length[:, None], c * (m - offset) / length[:, None]])
        step, *_ = np.linalg.lstsq(jacobian, -residuals, rcond=None)
        offset, scale = offset + step[:3], scale + step[3:]
        if np.max(np.abs(step)) < 1e-9:
            break
    residual = float(np.sqrt(np.mean((np.linalg.norm(scale * (m - offset), axis=1) - g) ** 2)))
    if not np.all(np.isfinite(scale)) or residual > ACCEL_MAX_RESIDUAL_MPS2:
        raise CalibrationError(f"accelerometer calibration: fit residual {residual:.2f} m/s^2 > "
                               f"{ACCEL_MAX_RESIDUAL_MPS2:g} m/s^2")
    low, high = ACCEL_SCALE_RANGE
    if np.any(scale < low) or np.any(scale > high):
        raise CalibrationError("accelerometer calibration: scales " + ", ".join(f"{v:.3f}" for v in scale)
                               + f" outside {low:g}..{high:g}")
    return offset, scale, residual


def fit_ellipsoid(fields_ut) -> tuple[np.ndarray, np.ndarray, float]:
    """Hard- and soft-iron correction from a recorded rotation (module docstring).

    Parameters
    ----------
    fields_ut : array_like, N x 3
        Raw magnetometer samples [uT].

    Returns
    -------
    offset_ut : ndarray (3,)
        The hard-iron centre.
    soft_iron : ndarray (3, 3)
        Symmetric W: corrected = W (m - offset).
    residual : float
        RMS of | |corrected| - r | / r.

    Raises
    ------
    CalibrationError
        Too few samples, poor coverage, a degenerate fit or a large residual.
    """
    m = np.asarray(fields_ut, dtype=float).reshape(-1, 3)
    if len(m) < _MAG_MIN_SAMPLES:
        raise CalibrationError(f"compass calibration: {len(m)} samples, at least {_MAG_MIN_SAMPLES} needed")
    scale = float(np.mean(np.linalg.norm(m - m.mean(axis=0), axis=1))) or 1.0
    p = m / scale  # well-conditioned design matrix
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    design = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    coef, *_ = np.linalg.lstsq(design, np.ones(len(p)), rcond=None)
    a, b, c, d, e, f, g, h, i = coef
    q = np.array([[a, d, e], [d, b, f], [e, f, c]])
    v = np.array([g, h, i])
    try:
        centre = -np.linalg.solve(q, v)
    except np.linalg.LinAlgError:
        raise CalibrationError("compass calibration: degenerate fit (turn the vehicle through every attitude)") \
            from None
    k = 1.0 + float(centre @ q @ centre)
    eigenvalues, vectors = np.linalg.eigh(q / k)
    if not np.all(eigenvalues > 0.0) or k <= 0.0:
        raise CalibrationError("compass calibration: the samples do not lie on an ellipsoid")
    offset = centre * scale
    root = vectors @ np.diag(np.sqrt(eigenvalues)) @ vectors.T  # maps the ellipsoid to the unit sphere
    unit = (m - offset) @ root.T / scale
    directions = np.sign(unit)
    octants = len({tuple(row) for row in directions.astype(int)})
    if octants < MAG_MIN_OCTANTS:
        raise CalibrationError(f"compass calibration: samples in {octants} of 8 octants; turn the vehicle "
                               "through every attitude")
    # The sphere keeps the ellipsoid's volume: its radius is the geometric mean of the semi-axes.
    radius_ut = scale * float(np.prod(eigenvalues)) ** (-1.0 / 6.0)
    soft = root * (radius_ut / scale)
    corrected = (m - offset) @ soft.T
    r = np.linalg.norm(corrected, axis=1)
    residual = float(np.sqrt(np.mean(((r - r.mean()) / r.mean()) ** 2)))
    if residual > MAG_MAX_RESIDUAL:
        raise CalibrationError(f"compass calibration: residual {100 * residual:.1f} % of the field > "
                               f"{100 * MAG_MAX_RESIDUAL:g} % (a disturbed field, or the vehicle was not turned)")
    return offset, soft, residual


def ground_pressure(pressures_hpa) -> float:
    """The barometer's ground reference [hPa]: the mean of samples on the ground."""
    p = np.asarray(pressures_hpa, dtype=float).ravel()
    if len(p) < 5:
        raise CalibrationError(f"barometer calibration: {len(p)} samples, at least 5 needed")
    return float(np.mean(p))


@dataclass(frozen=True)
class Corrections:
    """The stored calibration, applied to every sample before the AHRS and the filter."""

    gyro_rads: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mag_offset_ut: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mag_soft_iron: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    accel_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @classmethod
    def from_params(cls, params) -> "Corrections":
        """The corrections the parameters hold now."""
        dx, dy, dz = (params[f"COMPASS_DIA_{a}"] for a in "XYZ")
        oxy, oxz, oyz = (params[f"COMPASS_ODI_{a}"] for a in "XYZ")
        return cls(tuple(params[f"INS_GYROFFS_{a}"] for a in "XYZ"),
                   tuple(params[f"INS_ACCOFFS_{a}"] for a in "XYZ"),
                   tuple(params[f"COMPASS_OFS_{a}"] for a in "XYZ"),
                   ((dx, oxy, oxz), (oxy, dy, oyz), (oxz, oyz, dz)),
                   tuple(params[f"INS_ACCSCAL_{a}"] for a in "XYZ"))

    def apply(self, sample: SensorSample) -> SensorSample:
        """``sample`` corrected (other kinds unchanged)."""
        kind = type(sample)
        if kind is GyroSample:
            w, b = sample.rate_flu_rads, self.gyro_rads
            return GyroSample(sample.t_s, (w[0] - b[0], w[1] - b[1], w[2] - b[2]))
        if kind is AccelSample:
            f, b, k = sample.accel_flu_mps2, self.accel_mps2, self.accel_scale
            return AccelSample(sample.t_s, (k[0] * (f[0] - b[0]), k[1] * (f[1] - b[1]), k[2] * (f[2] - b[2])))
        if kind is MagSample:
            m, b, w = sample.field_flu_ut, self.mag_offset_ut, self.mag_soft_iron
            x, y, z = m[0] - b[0], m[1] - b[1], m[2] - b[2]
            return MagSample(sample.t_s, (w[0][0] * x + w[0][1] * y + w[0][2] * z,
                                          w[1][0] * x + w[1][1] * y + w[1][2] * z,
                                          w[2][0] * x + w[2][1] * y + w[2][2] * z))
        return sample


#: The calibrations, each with the parameter of its duration and the kind of samples it records.
CALIBRATIONS = {"gyro": ("CAL_GYRO_S", GyroSample), "accel": ("CAL_ACC_S", AccelSample),
                "mag": ("CAL_MAG_S", MagSample), "baro": ("CAL_BARO_S", BaroSample)}


class CalibrationRun:
    """One calibration in progress: records raw samples for its duration, then fits.

    Parameters
    ----------
    name : {'gyro', 'accel', 'mag', 'baro'}
    start_s : float
        When it started [s].
    duration_s : float
        How long it records [s]; a mag calibration ends earlier once it has
        enough samples covering every octant.
    gravity_mps2 : float
    accel_scale : sequence of float
        The stored accelerometer scales (a level calibration keeps them).
    """

    def __init__(self, name: str, start_s: float, duration_s: float, gravity_mps2: float = 9.807,
                 accel_scale=(1.0, 1.0, 1.0)) -> None:
        if name not in CALIBRATIONS:
            raise ValueError(f"calibration {name!r} is not one of {', '.join(CALIBRATIONS)}")
        self.name = name
        self.start_s = start_s
        self.duration_s = duration_s
        self.gravity_mps2 = gravity_mps2
        self.accel_scale = tuple(accel_scale)
        self._kind = CALIBRATIONS[name][1]
        self._samples: list[SensorSample] = []

    def add(self, samples: list[SensorSample]) -> None:
        """Record the raw (uncorrected) samples of one period."""
        kind = self._kind
        self._samples.extend(s for s in samples if type(s) is kind)

    def due(self, now_s: float) -> bool:
        """The run has recorded long enough (or, for the compass, enough)."""
        if now_s - self.start_s >= self.duration_s:
            return True
        return self.name == "mag" and len(self._samples) >= _MAG_GOOD_SAMPLES and len(self._samples) % 100 == 0 \
            and self._covered()

    def progress_pct(self, now_s: float) -> int:
        """How far the run is, 0..100 (the compass: its samples towards enough, or its time)."""
        done = (now_s - self.start_s) / self.duration_s if self.duration_s > 0 else 1.0
        if self.name == "mag":
            done = max(done, len(self._samples) / _MAG_GOOD_SAMPLES)
        return int(min(max(done, 0.0), 0.99) * 100)

    def _covered(self) -> bool:
        try:
            fit_ellipsoid(_arrays(self._samples, MagSample, "field_flu_ut"))
        except CalibrationError:
            return False
        return True

    def finish(self) -> CalibrationResult:
        """Fit the recorded samples; raises CalibrationError with the reason."""
        s = self._samples
        if self.name == "gyro":
            b = gyro_bias(_arrays(s, GyroSample, "rate_flu_rads"))
            return CalibrationResult("gyro", {f"INS_GYROFFS_{a}": float(v) for a, v in zip("XYZ", b)},
                                     "gyro calibrated: bias " + ", ".join(f"{v:+.4f}" for v in b) + " rad/s")
        if self.name == "accel":
            b = accel_level(_arrays(s, AccelSample, "accel_flu_mps2"), self.gravity_mps2, self.accel_scale)
            return CalibrationResult("accel", {f"INS_ACCOFFS_{a}": float(v) for a, v in zip("XYZ", b)},
                                     "accelerometer level calibrated: offsets "
                                     + ", ".join(f"{v:+.3f}" for v in b) + " m/s^2")
        if self.name == "baro":
            p = ground_pressure(_arrays(s, BaroSample, "pressure_hpa"))
            return CalibrationResult("baro", {"BARO_GND_PRESS": p}, f"barometer ground pressure {p:.2f} hPa")
        fields = _arrays(s, MagSample, "field_flu_ut")
        offset, soft, residual = fit_ellipsoid(fields)
        radius_ut = float(np.mean(np.linalg.norm((fields - offset) @ soft.T, axis=1)))
        params = {f"COMPASS_OFS_{a}": float(v) for a, v in zip("XYZ", offset)}
        params.update({f"COMPASS_DIA_{a}": float(soft[i, i]) for i, a in enumerate("XYZ")})
        params.update({"COMPASS_ODI_X": float(soft[0, 1]), "COMPASS_ODI_Y": float(soft[0, 2]),
                       "COMPASS_ODI_Z": float(soft[1, 2])})
        return CalibrationResult("mag", params, "compass calibrated: offsets "
                                 + ", ".join(f"{v:+.1f}" for v in offset)
                                 + f" uT, fit residual {100 * residual:.1f} %", residual * radius_ut)


class SixPositionRun:
    """ArduPilot's six-position accelerometer calibration in progress (module docstring).

    The run asks for :attr:`position` (1..6, :data:`ACCEL_POSITIONS` order);
    :meth:`confirm` starts recording it, :meth:`add` records, and once
    :meth:`due`, :meth:`close` takes its mean and moves on to the next.  After the
    sixth, :attr:`complete` is True and :meth:`finish` fits.

    Parameters
    ----------
    start_s : float
        When it started [s].
    sample_s : float
        How long each position is recorded [s].
    gravity_mps2 : float

    Examples
    --------
    >>> run = SixPositionRun(0.0, 1.0)
    >>> run.position, run.confirm(2, 0.0), run.confirm(1, 0.0)
    (1, False, True)
    """

    name = "accel6"

    def __init__(self, start_s: float, sample_s: float, gravity_mps2: float = 9.807) -> None:
        self.start_s = start_s
        self.sample_s = sample_s
        self.gravity_mps2 = gravity_mps2
        #: The position asked (1..6), recorded once confirmed.
        self.position = 1
        #: When the recording of :attr:`position` began [s]; None while waiting for the user.
        self.recording_since_s: float | None = None
        self._samples: list[tuple[float, float, float]] = []
        self._means: list[np.ndarray] = []

    @property
    def complete(self) -> bool:
        """All six positions are recorded."""
        return len(self._means) == len(ACCEL_POSITIONS)

    def confirm(self, position: int, now_s: float) -> bool:
        """The user says the vehicle stands in ``position``; False if that is not the one asked, or it is recording."""
        if self.recording_since_s is not None or self.complete or position != self.position:
            return False
        self.recording_since_s = now_s
        self._samples = []
        return True

    def add(self, samples: list[SensorSample]) -> None:
        """Record the raw accelerometer samples of one period (while a position is being recorded)."""
        if self.recording_since_s is not None:
            self._samples.extend(s.accel_flu_mps2 for s in samples if type(s) is AccelSample)

    def due(self, now_s: float) -> bool:
        """The position being recorded has been recorded long enough."""
        return self.recording_since_s is not None and now_s - self.recording_since_s >= self.sample_s

    def close(self) -> None:
        """Take the recorded position's mean and ask for the next; CalibrationError if it was not that position."""
        name = ACCEL_POSITIONS[self.position - 1]
        mean = np.mean(_at_rest(self._samples, "accelerometer", "spread", ACCEL_REST_SPREAD_MPS2, "m/s^2"), axis=0)
        up = np.array(POSITION_UP_FLU[self.position - 1])
        error_deg = math.degrees(math.acos(min(1.0, max(-1.0, float(mean @ up) / float(np.linalg.norm(mean))))))
        if error_deg > POSITION_MAX_ERROR_DEG:
            raise CalibrationError(f"vehicle not {name}: {error_deg:.0f} deg from it")
        self._means.append(mean)
        self.recording_since_s = None
        self._samples = []
        if not self.complete:
            self.position += 1

    def finish(self) -> CalibrationResult:
        """Fit the six means; raises CalibrationError with the reason."""
        offset, scale, residual = fit_accel_six(self._means, self.gravity_mps2)
        params = {f"INS_ACCOFFS_{a}": float(v) for a, v in zip("XYZ", offset)}
        params.update({f"INS_ACCSCAL_{a}": float(v) for a, v in zip("XYZ", scale)})
        return CalibrationResult("accel6", params, "accelerometer calibrated: offsets "
                                 + ", ".join(f"{v:+.3f}" for v in offset) + " m/s^2, scales "
                                 + ", ".join(f"{v:.4f}" for v in scale) + f", fit residual {residual:.3f} m/s^2",
                                 residual)
