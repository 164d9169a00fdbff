"""Is a sensor sample believable, and is the sensor behind it alive: the checks every source shares.

Pure functions and one small stateful class, no I/O and no clock of their own:
every real source (IIO, GNSS, injection) and the flight core run the same
checks, so a NaN from a driver, a field of 5 mT or a barometer that stopped
changing is named the same way wherever it shows up.

Checks, per sample (:func:`implausible`)
    Every value finite; the magnitude within what the parts this project
    supports can measure (:data:`LIMITS`): specific force 16 g (the largest
    full-scale range of an MPU-9250, ICM-20x or LSM9DS1), angular rate
    2000 deg/s (the same parts), magnetic field 4912 uT (the AK8963's full
    scale), pressure 300..1100 hPa (the BMP280's and BMP388's range),
    latitude and longitude in WGS84's range, a unit quaternion within 10 %.
Checks, per sensor over time (:class:`SensorMonitor`)
    stale
        no plausible sample for longer than the sensor's ``stale_after_s``
        (:data:`STALE_AFTER_S`, a few of its periods), including a sensor that
        vanished; a sensor that never delivered is "no samples yet" when it is
        expected;
    stuck
        every value identical (bit for bit) for ``stuck_after_s``: a real
        converter always flickers in its last bits, so this is a frozen driver
        or a bus returning the same register; off (0) for a simulated sensor
        without noise, which repeats itself exactly by construction;
    implausible
        the newest samples failed :func:`implausible` (reported with its reason
        while no plausible sample has come since).
    A fault clears by itself as soon as plausible, changing samples come again.

Examples
--------
>>> from fcd.messages import AccelSample
>>> implausible(AccelSample(0.0, (0.0, float("nan"), 9.8)))
'non-finite value'
>>> monitor = SensorMonitor(expected=("accel",))
>>> monitor.faults(0.0)
{'accel': 'no samples yet'}
>>> monitor.observe(AccelSample(0.0, (0.0, 0.0, 9.8)))
True
>>> monitor.faults(0.05), monitor.faults(0.5)["accel"]
({}, 'stale: no sample for 0.50 s')
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from fcd.messages import (AccelSample, AttitudeSample, BaroSample, GnssSample, GyroSample, MagSample,
                          SensorSample)

__all__ = ["KINDS", "KIND_OF_TYPE", "LIMITS", "STALE_AFTER_S", "implausible", "sample_values", "SensorMonitor",
           "SensorLimits"]

#: The sensor kinds, as SYS_STATUS knows them (plus the fused attitude of a phone).
KINDS = ("gyro", "accel", "mag", "baro", "gnss", "attitude")
#: The kind of each sample type.
KIND_OF_TYPE = {GyroSample: "gyro", AccelSample: "accel", MagSample: "mag", BaroSample: "baro",
                GnssSample: "gnss", AttitudeSample: "attitude"}

_G0_MPS2 = 9.80665


@dataclass(frozen=True, slots=True)
class SensorLimits:
    """The largest plausible magnitudes (module docstring for where each comes from)."""

    accel_max_mps2: float = 16.0 * _G0_MPS2
    gyro_max_rads: float = math.radians(2000.0)
    mag_max_ut: float = 4912.0
    pressure_min_hpa: float = 300.0
    pressure_max_hpa: float = 1100.0
    quat_norm_tolerance: float = 0.1


#: The limits every source checks against.
LIMITS = SensorLimits()

#: No plausible sample for this long is a stale sensor [s] (about 10 periods at the usual rates; GNSS as
#: ``FS_GNSS_TIMEOUT``'s default).
STALE_AFTER_S = {"gyro": 0.1, "accel": 0.1, "mag": 0.5, "baro": 1.0, "gnss": 3.0, "attitude": 0.1}


def sample_values(sample: SensorSample) -> tuple[float, ...]:
    """The measured values of a sample (what the stuck check compares)."""
    if isinstance(sample, AccelSample):
        return sample.accel_flu_mps2
    if isinstance(sample, GyroSample):
        return sample.rate_flu_rads
    if isinstance(sample, MagSample):
        return sample.field_flu_ut
    if isinstance(sample, BaroSample):
        return (sample.pressure_hpa,)
    if isinstance(sample, GnssSample):
        return (sample.lat_deg, sample.lon_deg, sample.alt_amsl_m)
    return sample.quat_xyzw


def _norm(v) -> float:
    return math.sqrt(sum(a * a for a in v))


def implausible(sample: SensorSample, limits: SensorLimits = LIMITS) -> str | None:
    """Why ``sample`` cannot be a measurement (one short line), or None when it can.

    A GNSS sample without a fix (``fix_type`` < 2) is plausible: it says so; its
    position is then not checked.

    Examples
    --------
    >>> from fcd.messages import BaroSample, GyroSample
    >>> implausible(BaroSample(0.0, 1013.25)) is None
    True
    >>> implausible(BaroSample(0.0, 101.3))
    'pressure 101.3 hPa outside 300..1100 hPa'
    >>> implausible(GyroSample(0.0, (40.0, 0.0, 0.0)))
    'rate 40 rad/s beyond 34.9 rad/s'
    """
    if not math.isfinite(sample.t_s):
        return "non-finite time stamp"
    if isinstance(sample, GnssSample):
        if sample.fix_type < 2:
            return None
        if not (math.isfinite(sample.lat_deg) and math.isfinite(sample.lon_deg)):
            return "non-finite value"
        if not (-90.0 <= sample.lat_deg <= 90.0 and -180.0 <= sample.lon_deg <= 180.0):
            return f"position {sample.lat_deg:g}, {sample.lon_deg:g} outside WGS84"
        return None
    values = sample_values(sample)
    if not all(math.isfinite(v) for v in values):
        return "non-finite value"
    if isinstance(sample, AccelSample):
        if _norm(values) > limits.accel_max_mps2:
            return f"specific force {_norm(values):.0f} m/s^2 beyond {limits.accel_max_mps2:.0f} m/s^2"
    elif isinstance(sample, GyroSample):
        if _norm(values) > limits.gyro_max_rads:
            return f"rate {_norm(values):.0f} rad/s beyond {limits.gyro_max_rads:.1f} rad/s"
    elif isinstance(sample, MagSample):
        if _norm(values) > limits.mag_max_ut:
            return f"field {_norm(values):.0f} uT beyond {limits.mag_max_ut:.0f} uT"
    elif isinstance(sample, BaroSample):
        if not limits.pressure_min_hpa <= values[0] <= limits.pressure_max_hpa:
            return (f"pressure {values[0]:.1f} hPa outside {limits.pressure_min_hpa:.0f}.."
                    f"{limits.pressure_max_hpa:.0f} hPa")
    elif abs(_norm(values) - 1.0) > limits.quat_norm_tolerance:
        return f"quaternion norm {_norm(values):.2f} is not 1"
    return None


@dataclass(slots=True)
class _Track:
    last_good_s: float = -math.inf
    last_bad_s: float = -math.inf
    bad_reason: str = ""
    values: tuple = ()
    same_since_s: float = -math.inf
    good: int = 0
    bad: int = 0


@dataclass
class SensorMonitor:
    """Stale, stuck and implausible sensors, from the samples seen (module docstring).

    Parameters
    ----------
    expected : iterable of str
        Kinds (:data:`KINDS`) that must deliver: one never seen is a fault. A kind
        not listed is watched from its first sample on.
    stale_after_s : dict, optional
        Per kind [s]; default :data:`STALE_AFTER_S`.
    stuck_after_s : float
        Identical values for this long is a stuck sensor [s]; 0 turns the check off.
    limits : SensorLimits
    """

    expected: tuple[str, ...] = ()
    stale_after_s: dict = field(default_factory=lambda: dict(STALE_AFTER_S))
    stuck_after_s: float = 0.0
    limits: SensorLimits = LIMITS
    _tracks: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.expected = tuple(self.expected)
        for kind in self.expected:
            if kind not in KINDS:
                raise ValueError(f"sensor kind {kind!r} is not one of {', '.join(KINDS)}")
        if not (math.isfinite(self.stuck_after_s) and self.stuck_after_s >= 0.0):
            raise ValueError(f"stuck_after_s = {self.stuck_after_s!r} must be >= 0")

    def observe(self, sample: SensorSample) -> bool:
        """Record ``sample``; True if it is plausible (use it), False if it must be dropped."""
        kind = KIND_OF_TYPE.get(type(sample))
        if kind is None:
            return True
        track = self._tracks.get(kind)
        if track is None:
            track = self._tracks[kind] = _Track()
        reason = implausible(sample, self.limits)
        if reason is not None:
            track.bad += 1
            track.last_bad_s = sample.t_s
            track.bad_reason = reason
            return False
        values = sample_values(sample)
        if values != track.values:
            track.values = values
            track.same_since_s = sample.t_s
        track.good += 1
        track.last_good_s = sample.t_s
        return True

    def keep(self, samples: list[SensorSample]) -> list[SensorSample]:
        """The plausible samples of ``samples``, each observed."""
        return [s for s in samples if self.observe(s)]

    def fault(self, kind: str, now_s: float) -> str:
        """Why sensor ``kind`` is unhealthy at ``now_s`` (empty: healthy, or not watched)."""
        track = self._tracks.get(kind)
        if track is None:
            return "no samples yet" if kind in self.expected else ""
        if track.last_good_s == -math.inf and track.last_bad_s > -math.inf:
            return f"implausible: {track.bad_reason}"
        age = now_s - track.last_good_s
        if age > self.stale_after_s.get(kind, 1.0):
            if track.last_bad_s > track.last_good_s:
                return f"implausible: {track.bad_reason}"
            return f"stale: no sample for {age:.2f} s"
        if self.stuck_after_s > 0.0 and track.last_good_s - track.same_since_s >= self.stuck_after_s:
            return f"stuck: identical values for {track.last_good_s - track.same_since_s:.1f} s"
        return ""

    def faults(self, now_s: float) -> dict[str, str]:
        """Every unhealthy kind and its reason at ``now_s``."""
        kinds = dict.fromkeys(self.expected)
        kinds.update(dict.fromkeys(self._tracks))
        out = {}
        for kind in kinds:
            reason = self.fault(kind, now_s)
            if reason:
                out[kind] = reason
        return out

    def counts(self, kind: str) -> tuple[int, int]:
        """(plausible, dropped) samples of ``kind`` since start."""
        track = self._tracks.get(kind)
        return (track.good, track.bad) if track else (0, 0)
