"""The phone's sensors, simulated: typed samples from the plant's truth at the phone's rates.

:class:`SensorSuite` turns :class:`fcd.messages.PlantTruth` into the samples the
LG Nexus 5X would deliver (:mod:`fcd.messages`), each at its own rate (thesis
Table 3.1), with the noise of a :mod:`sitl.sensors.noise` profile:

========== ======= ===================================================================
sensor     rate    measures
========== ======= ===================================================================
accel      400 Hz  ``truth.imu_specific_force()`` (at the IMU's mount) + bias + white noise
gyro       200 Hz  ``truth.imu_rate()`` (in the IMU's axes) + bias + white noise
mag        50 Hz   the Earth's field at home rotated into FLU by the true attitude
baro       10 Hz   pressure [hPa] at home altitude + z + error, by the inverse of eq. 4.46
GNSS       1 Hz    WGS84 fix of the true ENU position + error, through the projection
attitude   100 Hz  rotation-vector quaternion of the true (psi, theta, phi) + drift + noise
========== ======= ===================================================================

Scheduling
    Each sensor keeps its own schedule ``start_s + n / rate``.  A call to
    :meth:`SensorSuite.sample` with truth at ``t_s`` emits, for every sensor whose
    next due time is <= ``t_s + tolerance_s`` (default 1e-9 s, only to absorb
    rounding of the caller's clock), one sample stamped ``t_s``, and advances that
    sensor's schedule by exactly one period *from its schedule*, not from the call
    time.  So a caller on a 1 kHz grid gets the exact average rates (400 Hz
    arrives as 3, 2, 3, 2 ms gaps).  A call later than a whole period after a due
    time emits one sample, not a burst of identical timestamps: the slots it
    skipped are dropped, counted in :attr:`SensorSuite.missed_samples`, and the
    schedule stays on its grid.
Randomness
    One :class:`numpy.random.Generator` per stream, spawned from
    ``SeedSequence(seed)`` in the fixed order of :data:`STREAMS`, so identical
    seeds give identical samples and one sensor's draws never shift another's.
    Normals are drawn in blocks of 1024, since one numpy call per value would
    cost about a microsecond.  Coloured processes advance with the time between
    a sensor's samples (:mod:`sitl.sensors.noise`), so their statistics do not depend on
    the caller's step.
Barometer
    Eq. 4.46 with p0 the sea-level pressure gives an altitude above mean sea
    level in the standard atmosphere; the suite emits the pressure whose eq. 4.46
    altitude is ``home.alt_amsl_m + z + error`` for the configured
    ``sea_level_pressure_hpa``.  An estimator wanting z subtracts the altitude it
    reads on the ground at home.
GNSS
    The truth position is taken as coordinates in the chosen projection's local
    frame ("local": exact ENU; "magna-sirgas": EPSG:3115 grid offsets from home),
    so an estimator that uses the same projection recovers the plant's x, y, z.
Cost
    Measured median about 1-2 microseconds per emitted sample (ideal 1.1,
    thesis-phone 1.4, gnss-module 2.1 us); a GNSS fix, at 1 Hz, adds one PROJ
    call (~1 us) and its Gauss-Markov steps; a call with nothing due costs
    about 0.3 us.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Callable

import numpy as np

from fcd.errors import ParameterError
from fcd.frames import quaternion_from_thesis_euler
from fcd.geodesy.projection import (
    STANDARD_SEA_LEVEL_PRESSURE_HPA,
    THESIS_HOME,
    HomeLocation,
    Projection,
    make_projection,
    pressure_from_altitude_hpa,
)
from fcd.kernels import kernel
from fcd.messages import (
    AccelSample,
    AttitudeSample,
    BaroSample,
    GnssSample,
    GyroSample,
    MagSample,
    PlantTruth,
    SensorSample,
)
from fcd.models.rigid_body import rotation_body_to_world
from sitl.sensors.noise import NoiseProfile, get_profile
from sitl.plant.dynamics import (
    TRUTH_EULER_RAD,
    TRUTH_IMU_RATE_RADS,
    TRUTH_IMU_SPECIFIC_FORCE_MPS2,
    TRUTH_POSITION_ENU_M,
    TRUTH_VELOCITY_ENU_MPS,
    truth_row,
)

__all__ = [
    "SensorRates",
    "SensorSuite",
    "STREAMS",
    "SENSOR_ORDER",
    "DUE_SENSORS",
    "EARTH_FIELD_TOTAL_UT",
    "EARTH_FIELD_INCLINATION_DEG",
    "EARTH_FIELD_DECLINATION_DEG",
    "EARTH_FIELD_ENU_UT",
    "earth_field_enu_ut",
]

# The Earth's field at the thesis's home (lat 3.3752, lon -76.5335, 0.98 km), from
# the World Magnetic Model WMM2015 at epoch 2017.0 (the thesis's year), evaluated
# once offline (pygeomag 1.1); not a run-time dependency.  Approximate: the model
# is good to ~0.1 uT / 0.3 deg, the field changes ~0.1 uT and ~0.15 deg a year
# (WMM2025 at 2026.0 gives 29.6 uT, +25.3 deg, -6.8 deg), and local anomalies add more.
#: Total intensity at home [uT].
EARTH_FIELD_TOTAL_UT = 30.38
#: Inclination (dip) at home [deg], positive down: the field points below the horizon.
EARTH_FIELD_INCLINATION_DEG = 26.68
#: Declination at home [deg], positive East of true North: here it points West of North.
EARTH_FIELD_DECLINATION_DEG = -5.31

#: The sensors in the order of their schedules and of the samples within one instant.
SENSOR_ORDER = ("accel", "gyro", "mag", "baro", "gnss", "attitude")

#: Names of the random streams, in SeedSequence.spawn order (append, never reorder).
STREAMS = ("bias", "accel", "gyro", "mag", "baro", "baro-jumps", "gnss", "attitude", "gnss-velocity")

_BLOCK = 1024


def earth_field_enu_ut(total_ut: float = EARTH_FIELD_TOTAL_UT,
                       inclination_deg: float = EARTH_FIELD_INCLINATION_DEG,
                       declination_deg: float = EARTH_FIELD_DECLINATION_DEG) -> tuple[float, float, float]:
    """The Earth's field in the world frame ENU [uT] from intensity, inclination and declination.

    Examples
    --------
    >>> [round(b, 2) for b in earth_field_enu_ut(30.0, 0.0, 0.0)]
    [0.0, 30.0, -0.0]
    """
    inc, dec = math.radians(inclination_deg), math.radians(declination_deg)
    horizontal = total_ut * math.cos(inc)
    return (horizontal * math.sin(dec), horizontal * math.cos(dec), -total_ut * math.sin(inc))


#: The documented field at the thesis's home in the world frame ENU [uT].
EARTH_FIELD_ENU_UT = earth_field_enu_ut()


@dataclass(frozen=True, slots=True)
class SensorRates:
    """Sample rates [Hz], default the LG Nexus 5X's (thesis Table 3.1; attitude: 4.4.1, 100 Hz).

    Each must be finite and in (0, 10000] Hz.
    """

    accel_hz: float = 400.0
    gyro_hz: float = 200.0
    mag_hz: float = 50.0
    baro_hz: float = 10.0
    gnss_hz: float = 1.0
    # Android's rotation vector runs at the sensor hub's fusion rate; 100 Hz matches
    # the controller's t_k = 0.01 s (4.1).
    attitude_hz: float = 100.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not (math.isfinite(value) and 0.0 < value <= 10000.0):
                raise ParameterError(f"rates.{f.name}", value, "0 < rate <= 10000 Hz")

    def as_tuple(self) -> tuple[float, ...]:
        """(accel, gyro, mag, baro, gnss, attitude) [Hz], the order of the suite's schedules."""
        return (self.accel_hz, self.gyro_hz, self.mag_hz, self.baro_hz, self.gnss_hz, self.attitude_hz)


#: The sensors (indices into SENSOR_ORDER) of each due bitmask (bit i: SENSOR_ORDER[i]).
DUE_SENSORS = tuple(tuple(i for i in range(6) if mask >> i & 1) for mask in range(64))


@kernel("i8(f8, f8, f8, f8[::1], i8[::1], f8[::1], f8[::1], i8[::1])")
def _take_due(t_s, start_s, tolerance_s, rates_hz, count, due, next_due, missed):
    """The bitmask of the sensors due at ``t_s``; each moved to its next slot on its own grid.

    Sensor i's slots are ``start_s + n / rates_hz[i]``; ``count[i]`` is the n of its
    next one, ``due[i]`` its time, ``next_due[0]`` the earliest.  A call later than a
    whole period drops the slots it skipped (added to ``missed[0]``), so the schedule
    stays on its grid.
    """
    t_limit = t_s + tolerance_s
    mask = 0
    if t_limit < next_due[0]:
        return mask
    for i in range(6):
        if due[i] <= t_limit:
            mask |= 1 << i
            rate = rates_hz[i]
            n = count[i] + 1
            slot = start_s + n / rate
            if slot <= t_limit:
                k = int(math.floor((t_limit - start_s) * rate)) + 1
                while start_s + k / rate <= t_limit:
                    k += 1
                missed[0] += k - n
                n = k
                slot = start_s + n / rate
            count[i] = n
            due[i] = slot
    next_due[0] = due.min()
    return mask


@kernel("Tuple((i8[::1], i8[::1], f8[::1], i8[::1]))(i8, f8, i8, f8, f8, f8[::1], i8[::1], f8[::1], f8[::1], "
        "i8[::1])")
def _take_due_on_grid(step, dt, n_steps, start_s, tolerance_s, rates_hz, count, due, next_due, missed):
    """The plan of :meth:`SensorSuite.sample_on_grid`: (chunks, each due instant's chunk, time, bitmask)."""
    chunks = np.empty(max(n_steps, 1), dtype=np.int64)
    at_chunk = np.empty(n_steps + 1, dtype=np.int64)
    at_t = np.empty(n_steps + 1)
    masks = np.empty(n_steps + 1, dtype=np.int64)
    n_chunks = n_instants = 0
    remaining = n_steps
    while True:
        t = step * dt
        if next_due[0] <= t + 1e-9:
            mask = _take_due(t, start_s, tolerance_s, rates_hz, count, due, next_due, missed)
            if mask:
                at_chunk[n_instants], at_t[n_instants], masks[n_instants] = n_chunks, t, mask
                n_instants += 1
        if remaining <= 0:
            break
        # To the first step at or past the next due time; the 1e-9 (of a step) absorbs rounding.
        n = min(remaining, max(1, math.ceil((next_due[0] - t) / dt - 1e-9)))
        chunks[n_chunks] = n
        n_chunks += 1
        step += n
        remaining -= n
        if remaining == 0:
            break
    return chunks[:n_chunks], at_chunk[:n_instants], at_t[:n_instants], masks[:n_instants]


_kernels_compiled = False


def _compile_kernels() -> None:
    """Run the schedule's kernels once on scratch arrays, so that the first suite built compiles them.

    As :func:`sitl.plant.dynamics._compile_kernels`: where numba's cache is empty, compiling in a
    daemon's first periods would make its commands time out.
    """
    global _kernels_compiled
    if _kernels_compiled:
        return
    _kernels_compiled = True
    scratch = (np.ones(6), np.zeros(6, dtype=np.int64), np.zeros(6), np.zeros(1), np.zeros(1, dtype=np.int64))
    _take_due(0.0, 0.0, 1e-9, *scratch)
    _take_due_on_grid(0, 1e-3, 1, 0.0, 1e-9, *scratch)


class _Draws:
    """Endless standard normals (or uniforms on [0, 1)) of one stream: call it for the next.

    Drawn in blocks (a numpy call per value would dominate the cost).  Unlike a
    generator it copies with its flight (``copy.deepcopy``), the stream's position too.
    """

    __slots__ = ("_rng", "_uniform", "_block", "_next")

    def __init__(self, rng: np.random.Generator, uniform: bool = False) -> None:
        self._rng, self._uniform = rng, uniform
        self._block: list[float] = []
        self._next = 0

    def __call__(self) -> float:
        i = self._next
        if i == len(self._block):
            rng = self._rng
            self._block = (rng.random(_BLOCK) if self._uniform else rng.standard_normal(_BLOCK)).tolist()
            i = 0
        self._next = i + 1
        return self._block[i]

    def three(self) -> tuple[float, float, float]:
        """The next three draws (as three calls would return them)."""
        i, block = self._next, self._block
        if i + 3 <= len(block):
            self._next = i + 3
            return block[i], block[i + 1], block[i + 2]
        return self(), self(), self()


class _GaussMarkov:
    """Stationary first-order Gauss-Markov process, discretised exactly with the actual dt."""

    __slots__ = ("sigma", "tau_s", "value", "_t_s", "_dt_s", "_a", "_b")

    def __init__(self, sigma: float, tau_s: float, z0: float) -> None:
        self.sigma, self.tau_s = sigma, tau_s
        self.value = sigma * z0  # drawn from the stationary distribution
        self._t_s = None
        self._dt_s = -1.0
        self._a = self._b = 0.0

    def step(self, t_s: float, z: float) -> float:
        if self._t_s is None:
            self._t_s = t_s
            return self.value
        dt = t_s - self._t_s
        if dt <= 0.0:
            return self.value
        self._t_s = t_s
        if dt != self._dt_s:  # the sample period is nearly always the same: cache a and b
            a = math.exp(-dt / self.tau_s)
            self._dt_s, self._a, self._b = dt, a, self.sigma * math.sqrt(1.0 - a * a)
        self.value = self._a * self.value + self._b * z
        return self.value


class SensorSuite:
    """Every sensor of the phone, sampling the plant's truth on its own schedule.

    Parameters
    ----------
    profile : NoiseProfile or str
        Noise figures, or a profile name (:func:`sitl.sensors.noise.get_profile`).
    home : HomeLocation
        Where the world frame's origin is (default the thesis's field in Cali).
    projection_name : {'local', 'magna-sirgas'}
        How GNSS fixes are made from the truth's local position.
    seed : int
        Seed (>= 0) of every random stream.
    rates : SensorRates, optional
        Sample rates; default Table 3.1.
    sea_level_pressure_hpa : float
        p0 of eq. 4.46 [hPa], default ISA 1013.25.
    start_s : float
        Time of every sensor's first due sample [s]; drift starts here.
    tolerance_s : float
        A sensor due at t is emitted at the first call with ``t_s >= t - tolerance_s`` [s].
    projection : Projection, optional
        A ready projection (must have ``home`` as origin), overriding
        ``projection_name``; saves building the PROJ transformers per suite.
    earth_field_enu_ut : tuple of 3 float, optional
        The field in ENU [uT]; default the documented value at Cali.
    biases : bool
        Whether accelerometer, gyroscope and magnetometer have the profile's
        turn-on biases (drawn per seed from the ``bias`` stream, constant during
        the run); False: none, every other error unchanged.

    Examples
    --------
    >>> from fcd.messages import PlantTruth
    >>> truth = PlantTruth(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
    ...                    (0.0, 0.0, 0.0), (0.0, 0.0, 9.807), (0.0, 0.0, 0.0, 0.0), True)
    >>> suite = SensorSuite("ideal")
    >>> [type(s).__name__ for s in suite.sample(truth)]
    ['AccelSample', 'GyroSample', 'MagSample', 'BaroSample', 'GnssSample', 'AttitudeSample']
    >>> suite.next_due_s
    0.0025
    """

    def __init__(self, profile: NoiseProfile | str, home: HomeLocation = THESIS_HOME,
                 projection_name: str = "local", seed: int = 0, rates: SensorRates | None = None, *,
                 sea_level_pressure_hpa: float = STANDARD_SEA_LEVEL_PRESSURE_HPA,
                 start_s: float = 0.0, tolerance_s: float = 1e-9,
                 projection: Projection | None = None,
                 earth_field_enu_ut: tuple[float, float, float] | None = None, biases: bool = True) -> None:
        if isinstance(profile, str):
            profile = get_profile(profile)
        if not isinstance(profile, NoiseProfile):
            raise ParameterError("profile", profile, "a NoiseProfile or a profile name")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ParameterError("seed", seed, "an integer >= 0")
        if not (math.isfinite(sea_level_pressure_hpa) and sea_level_pressure_hpa > 0.0):
            raise ParameterError("sea_level_pressure_hpa", sea_level_pressure_hpa, "finite and > 0 hPa")
        if not math.isfinite(start_s):
            raise ParameterError("start_s", start_s, "finite")
        if not (math.isfinite(tolerance_s) and 0.0 <= tolerance_s < 1e-3):
            raise ParameterError("tolerance_s", tolerance_s, "0 <= tolerance_s < 1e-3 s")
        if projection is None:
            projection = make_projection(projection_name, home)
        elif projection.home != home:
            raise ParameterError("projection", projection, f"a projection around home {home}")
        self.profile = profile
        self.home = home
        self.projection = projection
        self.seed = int(seed)
        self.rates = rates or SensorRates()
        self.sea_level_pressure_hpa = float(sea_level_pressure_hpa)
        self.start_s = float(start_s)
        self.tolerance_s = float(tolerance_s)
        field = EARTH_FIELD_ENU_UT if earth_field_enu_ut is None else tuple(earth_field_enu_ut)
        if len(field) != 3 or not all(isinstance(b, (int, float)) and math.isfinite(b) for b in field):
            raise ParameterError("earth_field_enu_ut", earth_field_enu_ut, "3 finite numbers in uT")
        self.earth_field_enu_ut = tuple(float(b) for b in field)
        if not isinstance(biases, bool):
            raise ParameterError("biases", biases, "True or False")
        self.biases = biases

        self._rates_hz = self.rates.as_tuple()
        # The schedules, in arrays the compiled _take_due moves on (SENSOR_ORDER): slots taken,
        # next due time [s], their minimum [s], and the slots skipped by late calls.
        self._rates = np.array(self._rates_hz)
        self._count = np.zeros(6, dtype=np.int64)
        self._due = np.full(6, self.start_s)
        self._next_due = np.array([self.start_s])
        self._missed = np.zeros(1, dtype=np.int64)
        self._init_noise(profile)
        # In SENSOR_ORDER, the order of the schedules.
        self._measurers = (self._accel, self._gyro, self._mag, self._baro, self._gnss, self._attitude)
        _compile_kernels()

    # -- noise state -------------------------------------------------------------------

    def _init_noise(self, p: NoiseProfile) -> None:
        rngs = dict(zip(STREAMS, (np.random.default_rng(s)
                                  for s in np.random.SeedSequence(self.seed).spawn(len(STREAMS)))))
        bias = rngs["bias"].standard_normal(9).tolist()  # accel xyz, gyro xyz, mag xyz
        if not self.biases:
            bias = [0.0] * 9  # drawn all the same, so that no other stream moves
        accel_hz, gyro_hz = self._rates_hz[0], self._rates_hz[1]

        self._accel_sigma = p.imu.accel_noise_density_mps2_per_rthz * math.sqrt(accel_hz)
        self._accel_bias = tuple(p.imu.accel_bias_sigma_mps2 * z for z in bias[0:3])
        self._accel_noisy = self._accel_sigma > 0.0 or p.imu.accel_bias_sigma_mps2 > 0.0
        self._accel_z = _Draws(rngs["accel"])

        self._gyro_sigma = p.imu.gyro_noise_density_rads_per_rthz * math.sqrt(gyro_hz)
        self._gyro_bias = tuple(p.imu.gyro_bias_sigma_rads * z for z in bias[3:6])
        self._gyro_noisy = self._gyro_sigma > 0.0 or p.imu.gyro_bias_sigma_rads > 0.0
        self._gyro_z = _Draws(rngs["gyro"])

        self._mag_sigma = p.mag.white_sigma_ut
        self._mag_bias = tuple(p.mag.bias_sigma_ut * z for z in bias[6:9])
        self._mag_noisy = self._mag_sigma > 0.0 or p.mag.bias_sigma_ut > 0.0
        self._mag_z = _Draws(rngs["mag"])

        b = p.baro
        self._baro_z = _Draws(rngs["baro"])
        self._baro_u = _Draws(rngs["baro-jumps"], uniform=True)
        self._baro_drift = _GaussMarkov(b.drift_sigma_m, b.drift_time_constant_s, self._baro_z())
        self._baro_level_m = b.jump_sigma_m * self._baro_z()  # the jump process starts stationary
        self._baro_last_t = None
        self._baro_noisy = b.white_sigma_m > 0.0 or b.drift_sigma_m > 0.0 or b.jump_sigma_m > 0.0

        g = p.gnss
        z = _Draws(rngs["gnss"])
        self._gnss_z = z
        self._gnss_err = (_GaussMarkov(g.horizontal_sigma_m, g.error_time_constant_s, z()),
                          _GaussMarkov(g.horizontal_sigma_m, g.error_time_constant_s, z()),
                          _GaussMarkov(g.vertical_sigma_m, g.error_time_constant_s, z()))
        self._gnss_hacc = _GaussMarkov(g.h_acc_sigma_m, g.h_acc_time_constant_s, z())
        self._gnss_noisy = g.horizontal_sigma_m > 0.0 or g.vertical_sigma_m > 0.0
        self._gnss_velocity_z = _Draws(rngs["gnss-velocity"])  # its own stream: the others stay as seeded

        a = p.attitude
        self._att_z = _Draws(rngs["attitude"])
        self._att_drift = a.drift_final_rad
        self._att_sigma = a.white_sigma_rad
        self._att_tau_s = a.drift_time_constant_s
        self._att_noisy = any(a.drift_final_rad) or any(a.white_sigma_rad)

    # -- scheduling ----------------------------------------------------------------------

    @property
    def next_due_s(self) -> float:
        """The earliest time any sensor is due [s]."""
        return float(self._next_due[0])

    @property
    def accel_bias_mps2(self) -> tuple[float, float, float]:
        """The accelerometer's turn-on bias, FLU [m/s^2]: what its calibration should find."""
        return self._accel_bias

    @property
    def mag_bias_ut(self) -> tuple[float, float, float]:
        """The magnetometer's hard-iron offset, FLU [uT]: what its calibration should find."""
        return self._mag_bias

    @property
    def missed_samples(self) -> int:
        """Due slots skipped because a call came later than a whole period, all sensors together."""
        return int(self._missed[0])

    def take_due(self, t_s: float) -> tuple[int, ...]:
        """The sensors due at ``t_s`` (indices into :data:`SENSOR_ORDER`), their schedules moved on.

        What :meth:`sample` does before it measures: a caller that knows the times
        ahead takes the due sensors first and measures them with :meth:`measure`
        once it has the truth.
        """
        if t_s + self.tolerance_s < self._next_due[0]:
            return ()
        return DUE_SENSORS[_take_due(t_s, self.start_s, self.tolerance_s, self._rates, self._count, self._due,
                                     self._next_due, self._missed)]

    def sample_on_grid(self, step: int, dt_s: float, n_steps: int,
                       fly: Callable[[np.ndarray], list]) -> list[SensorSample]:
        """Every sample due while ``fly`` advances ``n_steps`` steps of ``dt_s`` from ``step * dt_s``.

        The schedules depend on time only, so the instants where sensors are due
        are planned first (compiled, as this runs every control period): a sample
        due now is taken before stepping, one due at the end is left for the next
        call, a sensor is due at step k when its slot is at most 1e-9 s after
        ``k * dt_s`` (and within :attr:`tolerance_s`).  ``fly(chunks)`` then steps
        the chunks between those instants and returns the truth row (``TRUTH_*``)
        before each chunk and after the last (:meth:`sitl.plant.dynamics.Plant.step_recording`),
        and every due sensor is measured from its instant's row, in time order and
        in :data:`SENSOR_ORDER` within an instant: what stepping to each instant and
        calling :meth:`sample` there gives, bit for bit.

        Parameters
        ----------
        step : int
            The caller's step count now; its time is ``step * dt_s`` [s].
        dt_s : float
            The step [s].
        n_steps : int
            Steps to advance (>= 0).
        fly : callable
            ``fly(chunks)`` with ``chunks`` an int64 array of step counts (> 0)
            adding up to ``n_steps``; returns ``len(chunks) + 1`` truth rows.
        """
        chunks, at_chunk, at_t, masks = _take_due_on_grid(
            step, dt_s, n_steps, self.start_s, self.tolerance_s, self._rates, self._count, self._due,
            self._next_due, self._missed)
        rows = fly(chunks)
        measurers = self._measurers
        samples: list[SensorSample] = []
        for j, t_s, mask in zip(at_chunk.tolist(), at_t.tolist(), masks.tolist()):
            row = rows[j]
            for i in DUE_SENSORS[mask]:
                samples.append(measurers[i](row, t_s))
        return samples

    def measure(self, t_s: float, due: tuple[int, ...], row) -> list[SensorSample]:
        """The samples of the ``due`` sensors (from :meth:`take_due`), stamped ``t_s``, from a truth row.

        ``row`` is the truth at ``t_s`` as a sequence of floats in the layout of
        :mod:`sitl.plant.dynamics` (``TRUTH_*``).  Each sensor's random stream moves on only
        when it is measured.
        """
        measurers = self._measurers
        return [measurers[i](row, t_s) for i in due]

    def sample(self, truth: PlantTruth) -> list[SensorSample]:
        """Every sample due at ``truth.t_s``, stamped ``truth.t_s``.

        Order within one call: accel, gyro, mag, baro, GNSS, attitude.  Call it at
        every plant step; a call with nothing due costs about 0.3 microseconds.
        """
        due = self.take_due(truth.t_s)
        return self.measure(truth.t_s, due, truth_row(truth)) if due else []

    # -- the sensors: each measures from a truth row (sitl.plant.dynamics's TRUTH_* layout) ---------

    def _accel(self, row, t: float) -> AccelSample:
        i = TRUTH_IMU_SPECIFIC_FORCE_MPS2
        if self._accel_noisy:
            s, b = self._accel_sigma, self._accel_bias
            z0, z1, z2 = self._accel_z.three()
            return AccelSample(t, (row[i] + b[0] + s * z0, row[i + 1] + b[1] + s * z1, row[i + 2] + b[2] + s * z2))
        return AccelSample(t, (row[i], row[i + 1], row[i + 2]))

    def _gyro(self, row, t: float) -> GyroSample:
        i = TRUTH_IMU_RATE_RADS
        if self._gyro_noisy:
            s, b = self._gyro_sigma, self._gyro_bias
            z0, z1, z2 = self._gyro_z.three()
            return GyroSample(t, (row[i] + b[0] + s * z0, row[i + 1] + b[1] + s * z1, row[i + 2] + b[2] + s * z2))
        return GyroSample(t, (row[i], row[i + 1], row[i + 2]))

    def _mag(self, row, t: float) -> MagSample:
        psi, theta, phi = row[TRUTH_EULER_RAD:TRUTH_EULER_RAD + 3]
        # R_b^w = Rz(psi) Ry(theta) Rx(-phi) (fcd.frames); the body sees R^T B_world.
        r = rotation_body_to_world(-phi, theta, psi)
        ex, ey, ez = self.earth_field_enu_ut
        bx = r[0] * ex + r[3] * ey + r[6] * ez
        by = r[1] * ex + r[4] * ey + r[7] * ez
        bz = r[2] * ex + r[5] * ey + r[8] * ez
        if self._mag_noisy:
            s, b = self._mag_sigma, self._mag_bias
            z0, z1, z2 = self._mag_z.three()
            bx, by, bz = bx + b[0] + s * z0, by + b[1] + s * z1, bz + b[2] + s * z2
        return MagSample(t, (bx, by, bz))

    def _baro(self, row, t: float) -> BaroSample:
        alt_m = self.home.alt_amsl_m + row[TRUTH_POSITION_ENU_M + 2]
        if self._baro_noisy:
            b = self.profile.baro
            z = self._baro_z
            dt = 0.0 if self._baro_last_t is None else max(0.0, t - self._baro_last_t)
            self._baro_last_t = t
            if b.jump_sigma_m > 0.0 and self._baro_u() < -math.expm1(-dt / b.jump_mean_interval_s):
                self._baro_level_m = b.jump_sigma_m * z()
            error_m = self._baro_level_m + b.white_sigma_m * z()
            if b.drift_sigma_m > 0.0:
                error_m += self._baro_drift.step(t, z())
            limit = b.error_limit_m
            alt_m += -limit if error_m < -limit else (limit if error_m > limit else error_m)
        return BaroSample(t, pressure_from_altitude_hpa(alt_m, self.sea_level_pressure_hpa))

    def _gnss(self, row, t: float) -> GnssSample:
        x, y, z_up = row[TRUTH_POSITION_ENU_M:TRUTH_POSITION_ENU_M + 3]
        g = self.profile.gnss
        if self._gnss_noisy:
            z = self._gnss_z
            ex, ey, ez = self._gnss_err
            x += ex.step(t, z())
            y += ey.step(t, z())
            z_up += ez.step(t, z())
            h_acc = self._gnss_hacc.step(t, z()) + g.h_acc_mean_m
            h_acc = min(g.h_acc_max_m, max(g.h_acc_min_m, h_acc))
        else:
            h_acc = g.h_acc_mean_m
        lat, lon, alt = self.projection.to_geodetic(x, y, z_up)
        v_east, v_north = row[TRUTH_VELOCITY_ENU_MPS:TRUTH_VELOCITY_ENU_MPS + 2]
        if g.speed_sigma_mps > 0.0:
            v_east += g.speed_sigma_mps * self._gnss_velocity_z()
            v_north += g.speed_sigma_mps * self._gnss_velocity_z()
        return GnssSample(t_s=t, lat_deg=lat, lon_deg=lon, alt_amsl_m=alt, h_acc_m=h_acc,
                          v_acc_m=h_acc * g.v_acc_per_h_acc, fix_type=3, satellites=g.satellites,
                          ground_speed_mps=math.hypot(v_east, v_north),
                          course_deg=math.degrees(math.atan2(v_east, v_north)) % 360.0)

    def _attitude(self, row, t: float) -> AttitudeSample:
        psi, theta, phi = row[TRUTH_EULER_RAD:TRUTH_EULER_RAD + 3]
        if self._att_noisy:
            s, d = self._att_sigma, self._att_drift
            approach = -math.expm1(-max(0.0, t - self.start_s) / self._att_tau_s)
            z0, z1, z2 = self._att_z.three()
            psi += d[0] * approach + s[0] * z0
            theta += d[1] * approach + s[1] * z1
            phi += d[2] * approach + s[2] * z2
        return AttitudeSample(t, quaternion_from_thesis_euler(psi, theta, phi))
