"""A SITL flight as an NMEA 0183 log: what a serial GNSS receiver would have said during it.

:func:`flight_gnss_samples` flies a SITL scenario (default the thesis's
``gnss-square``, cut to ``duration_s``) and passes its true trajectory through the
SITL GNSS model (:class:`sitl.sensors.suite.SensorSuite`, with the chosen noise profile
and the same projection the estimator uses), giving the fixes a receiver would
report.  :func:`epoch_sentences` writes one fix as the sentences of one receiver
epoch, in the order a u-blox receiver sends them:

RMC
    UTC time and date, status A, position, speed over ground [kn] and course [deg]
    from the fix's velocity, when given.
GGA
    UTC time, position, quality 1 (GPS fix), satellites used, HDOP, altitude above
    mean sea level [m] and a geoid separation (:data:`GEOID_SEPARATION_M`).
GSA
    Auto, mode 3 (3-D), the used satellites' PRNs, PDOP, HDOP, VDOP.  One GSA
    sentence has room for 12 PRNs, so a fix with more satellites lists its first 12
    (GGA still gives the full count).
GSV
    The satellites in view (the used ones), four per sentence, at made-up but
    fixed elevations, azimuths and a 40 dB-Hz signal: gpsd reports satellites
    (its SKY report) only from GSV.
GST
    The receiver's error statistics: rms, the error ellipse (major, minor,
    orientation) and the 1-sigma errors of latitude, longitude and altitude [m],
    from ``h_acc_m`` (per axis h_acc / sqrt(2), DRMS as :mod:`fcd.messages` states)
    and ``v_acc_m``.

Latitude and longitude are written as ddmm.mmmmmm (six decimals of a minute,
1.9 mm), as u-blox's high-precision NMEA mode does, so the log's rounding is far
below any receiver's error.  DOPs are derived from the accuracies with an assumed
1-sigma user range error (:data:`UERE_M`).  Every sentence carries its checksum
(:func:`nmea_sentence`) and ends in CR LF.

Examples
--------
>>> nmea_sentence("GPGSA,A,3,,,,,,,,,,,,,1.5,0.9,1.2")
'$GPGSA,A,3,,,,,,,,,,,,,1.5,0.9,1.2*3C\\r\\n'
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone

from fcd.errors import ParameterError
from fcd.messages import GnssSample, PlantTruth

__all__ = ["nmea_sentence", "epoch_sentences", "flight_gnss_samples", "NmeaLog", "flight_nmea_log",
           "GEOID_SEPARATION_M", "UERE_M", "DEFAULT_START_UTC"]

#: The geoid separation GGA reports [m] (an assumed constant: the log's altitudes are AMSL already).
GEOID_SEPARATION_M = 10.0
#: 1-sigma user range error assumed to turn accuracies into DOPs [m].
UERE_M = 2.0
#: UTC of a log's first epoch, unless given.
DEFAULT_START_UTC = datetime(2026, 12, 16, 8, 0, 0, tzinfo=timezone.utc)
_KNOTS_PER_MPS = 3600.0 / 1852.0


def nmea_sentence(body: str) -> str:
    """``$body*CS\\r\\n`` with CS the XOR of ``body``'s characters, two upper-case hex digits."""
    checksum = 0
    for ch in body.encode("ascii"):
        checksum ^= ch
    return f"${body}*{checksum:02X}\r\n"


def _lat_field(lat_deg: float) -> str:
    hemisphere = "N" if lat_deg >= 0.0 else "S"
    minutes = round(abs(lat_deg) * 60.0, 6)
    return f"{int(minutes // 60):02d}{minutes % 60:09.6f},{hemisphere}"


def _lon_field(lon_deg: float) -> str:
    hemisphere = "E" if lon_deg >= 0.0 else "W"
    minutes = round(abs(lon_deg) * 60.0, 6)
    return f"{int(minutes // 60):03d}{minutes % 60:09.6f},{hemisphere}"


def epoch_sentences(sample: GnssSample, utc: datetime, velocity_en_mps: tuple[float, float] = (0.0, 0.0),
                    talker: str = "GP") -> list[str]:
    """The RMC, GGA, GSA, GSV and GST sentences of one 3-D fix at ``utc``.

    Parameters
    ----------
    sample : GnssSample
        Position (WGS84, altitude AMSL), ``h_acc_m`` (DRMS), ``v_acc_m`` (1-sigma), satellites.
    utc : datetime
        The fix's time (aware, UTC); written to the hundredth of a second.
    velocity_en_mps : tuple of 2 float
        East and north velocity [m/s] for RMC's speed and course.
    talker : str
        Two letters: "GP" (GPS), "GN" (multi-constellation).

    Examples
    --------
    >>> s = GnssSample(0.0, 3.3752, -76.5335, 980.0, 1.414, 2.0, 3, 9)
    >>> [line[:6] for line in epoch_sentences(s, DEFAULT_START_UTC)]
    ['$GPRMC', '$GPGGA', '$GPGSA', '$GPGSV', '$GPGSV', '$GPGSV', '$GPGST']
    >>> epoch_sentences(s, DEFAULT_START_UTC)[1]
    '$GPGGA,080000.00,0322.512000,N,07632.010000,W,1,09,0.7,980.000,M,10.0,M,,*7C\\r\\n'
    """
    if len(talker) != 2 or not talker.isalpha():
        raise ParameterError("talker", talker, "two letters")
    if not (math.isfinite(sample.lat_deg) and math.isfinite(sample.lon_deg) and math.isfinite(sample.alt_amsl_m)):
        raise ParameterError("sample", sample, "a fix with finite latitude, longitude and altitude")
    utc = utc.astimezone(timezone.utc)
    hhmmss = f"{utc:%H%M%S}.{utc.microsecond // 10000:02d}"
    ddmmyy = f"{utc:%d%m%y}"
    position = f"{_lat_field(sample.lat_deg)},{_lon_field(sample.lon_deg)}"
    ve, vn = velocity_en_mps
    speed_kn = math.hypot(ve, vn) * _KNOTS_PER_MPS
    course_deg = math.degrees(math.atan2(ve, vn)) % 360.0
    sigma_axis_m = sample.h_acc_m / math.sqrt(2.0)
    hdop = max(0.1, sample.h_acc_m / UERE_M)
    vdop = max(0.1, sample.v_acc_m / UERE_M)
    pdop = math.hypot(hdop, vdop)
    satellites = max(0, min(99, int(sample.satellites)))
    prns = [f"{prn:02d}" for prn in range(1, min(satellites, 12) + 1)] + [""] * (12 - min(satellites, 12))
    in_view = [f"{prn:02d},{15 + (prn * 37) % 70:02d},{(prn * 67) % 360:03d},40" for prn in range(1, satellites + 1)]
    gsv_count = max(1, (len(in_view) + 3) // 4)
    gsv = [nmea_sentence(f"{talker}GSV,{gsv_count},{k + 1},{satellites:02d}"
                         + "".join("," + sat for sat in in_view[4 * k:4 * k + 4])) for k in range(gsv_count)]
    return [
        nmea_sentence(f"{talker}RMC,{hhmmss},A,{position},{speed_kn:.3f},{course_deg:.2f},{ddmmyy},,,A"),
        nmea_sentence(f"{talker}GGA,{hhmmss},{position},1,{satellites:02d},{hdop:.1f},{sample.alt_amsl_m:.3f},M,"
                      f"{GEOID_SEPARATION_M:.1f},M,,"),
        nmea_sentence(f"{talker}GSA,A,3,{','.join(prns)},{pdop:.1f},{hdop:.1f},{vdop:.1f}"),
        *gsv,
        nmea_sentence(f"{talker}GST,{hhmmss},{sigma_axis_m:.2f},{sigma_axis_m:.2f},{sigma_axis_m:.2f},0.0,"
                      f"{sigma_axis_m:.2f},{sigma_axis_m:.2f},{sample.v_acc_m:.2f}"),
    ]


def flight_gnss_samples(duration_s: float = 20.0, noise: str = "gnss-module", seed: int = 0,
                        rate_hz: float = 1.0, scenario: str = "gnss-square"
                        ) -> tuple[list[GnssSample], list[tuple[float, float]]]:
    """The fixes a receiver would report during a SITL flight, and the true (east, north) velocity at each.

    Parameters
    ----------
    duration_s : float
        How much of the scenario to fly [s], 10..600 (its position tracking starts at 5 s).
    noise : str
        The GNSS noise profile (:mod:`sitl.sensors.noise`).
    seed : int
        Seeds the noise.
    rate_hz : float
        Fix rate [Hz], 0.1..20.
    scenario : str
        A scenario of :data:`sitl.scenarios.library.SCENARIO_SPECS`.
    """
    from sitl.scenarios.flights import run_scenario
    from sitl.sensors.suite import SensorRates, SensorSuite

    if not (math.isfinite(duration_s) and 10.0 <= duration_s <= 600.0):
        raise ParameterError("duration_s", duration_s, "10..600 s")
    if not (math.isfinite(rate_hz) and 0.1 <= rate_hz <= 20.0):
        raise ParameterError("rate_hz", rate_hz, "0.1..20 Hz")
    flight = run_scenario(scenario, noise=noise, seed=seed, estimator="truth", duration_s=duration_s)
    suite = SensorSuite(noise, seed=seed, rates=SensorRates(gnss_hz=rate_hz))
    samples: list[GnssSample] = []
    velocities: list[tuple[float, float]] = []
    zero3 = (0.0, 0.0, 0.0)
    for t_s, x in zip(flight.t_s, flight.state):
        if suite.next_due_s > t_s + 1e-9:
            continue
        truth = PlantTruth(float(t_s), (float(x[0]), float(x[2]), float(x[4])), (float(x[1]), float(x[3]),
                           float(x[5])), (float(x[6]), float(x[8]), float(x[10])), zero3, zero3, (0.0, 0.0, 9.807),
                           (0.0, 0.0, 0.0, 0.0), False)
        for sample in suite.sample(truth):
            if isinstance(sample, GnssSample):
                samples.append(sample)
                velocities.append((float(x[1]), float(x[3])))
    return samples, velocities


@dataclass(frozen=True)
class NmeaLog:
    """A flight's fixes and the NMEA log that says them.

    Attributes
    ----------
    samples : list of GnssSample
        The fixes, as the SITL GNSS model made them (``t_s`` in simulated time).
    utc : list of datetime
        Each fix's UTC in the log.
    sentences : list of str
        Every sentence, CR LF terminated (RMC, GGA, GSA, GSV..., GST per fix).
    """

    samples: list[GnssSample]
    utc: list[datetime]
    sentences: list[str]

    @property
    def text(self) -> str:
        """The log as one string (what a receiver writes to its port)."""
        return "".join(self.sentences)


def flight_nmea_log(duration_s: float = 20.0, noise: str = "gnss-module", seed: int = 0, rate_hz: float = 1.0,
                    start_utc: datetime = DEFAULT_START_UTC, scenario: str = "gnss-square") -> NmeaLog:
    """A SITL flight (:func:`flight_gnss_samples`) written as NMEA (:func:`epoch_sentences`)."""
    samples, velocities = flight_gnss_samples(duration_s, noise, seed, rate_hz, scenario)
    utc = [start_utc + timedelta(seconds=round(s.t_s - samples[0].t_s, 2)) for s in samples]
    sentences = [line for s, when, v in zip(samples, utc, velocities) for line in epoch_sentences(s, when, v)]
    return NmeaLog(samples, utc, sentences)
