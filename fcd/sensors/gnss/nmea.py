"""GNSS straight from a serial receiver speaking NMEA 0183, parsed with pynmea2.

:class:`NmeaDecoder` is pure: bytes in, :class:`fcd.messages.GnssSample` out.  It
reads four sentences, from any talker (GP, GN, GL, GA, BD, ...):

GGA (position, one sample each)
    Quality 0 (invalid), 6 (dead reckoning) and 7 (manual input) -> ``fix_type`` 1
    (no fix) with NaN position: none is a satellite fix; otherwise latitude,
    longitude, altitude above mean sea level (GGA's altitude field is MSL; the
    geoid separation beside it is not needed), satellites used.
GSA (fix mode and DOPs)
    Mode 2 or 3 gives ``fix_type``; without a recent GSA a fix with an altitude
    counts as 3-D, one without as 2-D.
GST (the receiver's error statistics)
    The 1-sigma errors of latitude and longitude [m] give ``h_acc_m`` =
    sqrt(sigma_lat^2 + sigma_lon^2), that of altitude ``v_acc_m``.  Without a recent
    GST, ``h_acc_m`` = HDOP * ``uere_m`` and ``v_acc_m`` = VDOP * ``uere_m`` (the DOP
    definition with an assumed 1-sigma user range error, default
    :data:`DEFAULT_UERE_M`), NaN where the DOP is missing.
RMC (date, speed and course)
    Its date, with GGA's time of day, gives ``time_utc_s`` (GGA has no date);
    NaN until an RMC arrived.  Its speed over ground (knots) and true course give
    ``ground_speed_mps`` and ``course_deg`` (NaN without a recent RMC, or where it
    leaves them empty).

"Recent" means received at most :data:`CONTEXT_MAX_AGE_S` before the GGA.  Within
one epoch receivers send RMC and GGA before GSA and GST, so a GGA takes the
previous epoch's mode and accuracy: the position is never held back for them.

Refused and counted in ``errors`` (never raised): a line that is not ASCII, does
not start with ``$``, is longer than :data:`MAX_SENTENCE_CHARS`, has no checksum
or a wrong one (pynmea2's ``check=True``), or a GGA/GSA/GST whose fields do not
parse or are impossible (latitude beyond 90 deg, a negative DOP, a negative speed).  Well-formed
sentences of other types (GSV, VTG, GLL, proprietary $PUBX, ...) are ignored and
counted in ``ignored``.

:class:`NmeaSource` reads a serial port on its own thread
(:class:`fcd.sensors.gnss.stream.StreamGnssSource`): unhealthy after
``GNSS_LOSS_S`` (1.5 s) without a fix, reopening the port with backoff when the
receiver vanishes.

Examples
--------
>>> d = NmeaDecoder()
>>> gga = b"$GPGGA,080000.00,0322.512000,N,07632.010000,W,1,09,0.7,980.000,M,10.0,M,,*7C\\r\\n"
>>> [s] = d.feed(gga, 5.0)
>>> round(s.lat_deg, 6), round(s.lon_deg, 6), s.alt_amsl_m, s.fix_type, s.satellites, s.h_acc_m
(3.3752, -76.5335, 980.0, 3, 9, 1.75)
>>> d.feed(gga.replace(b"*7C", b"*7D"), 6.0), d.errors
([], 1)
"""

from __future__ import annotations

import math
import time
from datetime import date, datetime, timedelta, timezone

import pynmea2

from fcd.messages import GnssSample
from fcd.sensors.gnss.stream import (DEFAULT_LOSS_TIMEOUT_S, DEFAULT_UERE_M, Backoff, LineDecoder, SerialTransport,
                                     StreamGnssSource, check_uere_m, horizontal_accuracy_m)

__all__ = ["NmeaDecoder", "NmeaSource", "DEFAULT_UERE_M", "CONTEXT_MAX_AGE_S", "MAX_SENTENCE_CHARS"]

#: A GSA, GST or RMC older than this [s] no longer applies to a GGA.
CONTEXT_MAX_AGE_S = 2.0
#: One knot [m/s].
KNOT_MPS = 1852.0 / 3600.0
#: NMEA 0183 allows 82 characters; receivers' high-precision modes go a little beyond.
MAX_SENTENCE_CHARS = 120
_NAN = float("nan")
#: GGA qualities that are no satellite fix: invalid, dead reckoning, manual input.
_NOT_A_FIX = (0, 6, 7)


def _float(text) -> float:
    """A field as a float; NaN when empty; ValueError when not a number."""
    return _NAN if text is None or text == "" else float(text)


class NmeaDecoder(LineDecoder):
    """NMEA 0183 bytes -> :class:`GnssSample`, pure (no port, no clock).

    Parameters
    ----------
    uere_m : float
        Assumed 1-sigma user range error [m], 0.1..50, for accuracies from DOPs.

    Attributes
    ----------
    errors : int
        Sentences refused (not ASCII, bad framing, checksum missing or wrong, bad fields).
    ignored : int
        Well-formed sentences of types this decoder does not use.
    """

    def __init__(self, uere_m: float = DEFAULT_UERE_M) -> None:
        self.uere_m = check_uere_m(uere_m)
        super().__init__(MAX_SENTENCE_CHARS)
        self.ignored = 0
        self._gsa: tuple[float, int, float, float] | None = None  # t_s, mode, hdop, vdop
        self._gst: tuple[float, float, float] | None = None       # t_s, h_acc, v_acc
        self._date: tuple[float, date, datetime] | None = None    # t_s, date, the RMC's UTC
        self._motion: tuple[float, float, float] | None = None    # t_s, the RMC's ground speed [m/s] and course [deg]

    def _line(self, line: bytes, t_s: float) -> GnssSample | None:
        if len(line) > MAX_SENTENCE_CHARS or not line.startswith(b"$"):
            self.errors += 1
            return None
        try:
            message = pynmea2.parse(line.decode("ascii"), check=True)
        except pynmea2.SentenceTypeError:
            self.ignored += 1
            return None
        except (pynmea2.ParseError, UnicodeDecodeError, ValueError):  # ChecksumError is a ParseError
            self.errors += 1
            return None
        try:
            if isinstance(message, pynmea2.GGA):
                return self._gga(message, t_s)
            if isinstance(message, pynmea2.GSA):
                self._gsa_in(message, t_s)
            elif isinstance(message, pynmea2.GST):
                self._gst_in(message, t_s)
            elif isinstance(message, pynmea2.RMC):
                if message.datestamp is not None and message.timestamp is not None:
                    self._date = (t_s, message.datestamp, datetime.combine(message.datestamp, message.timestamp))
                self._rmc_motion_in(message, t_s)
            else:
                self.ignored += 1
        except (ValueError, TypeError, AttributeError):
            self.errors += 1
        return None

    def _gsa_in(self, m, t_s: float) -> None:
        mode = int(m.mode_fix_type) if m.mode_fix_type else 1
        hdop, vdop = _float(m.hdop), _float(m.vdop)
        if mode not in (1, 2, 3) or hdop < 0.0 or vdop < 0.0:
            raise ValueError("impossible GSA")
        self._gsa = (t_s, mode, hdop, vdop)

    def _gst_in(self, m, t_s: float) -> None:
        s_lat, s_lon, s_alt = _float(m.std_dev_latitude), _float(m.std_dev_longitude), _float(m.std_dev_altitude)
        if s_lat < 0.0 or s_lon < 0.0 or s_alt < 0.0:
            raise ValueError("negative GST sigma")
        if not (math.isnan(s_lat) or math.isnan(s_lon)):
            self._gst = (t_s, horizontal_accuracy_m(s_lat, s_lon), s_alt)

    def _rmc_motion_in(self, m, t_s: float) -> None:
        speed_kn, course = _float(m.spd_over_grnd), _float(m.true_course)
        if speed_kn < 0.0 or (math.isfinite(course) and not 0.0 <= course <= 360.0):
            raise ValueError("impossible RMC speed or course")
        self._motion = (t_s, speed_kn * KNOT_MPS, course % 360.0)

    def _utc_s(self, m, t_s: float) -> float:
        if self._date is None or m.timestamp is None or t_s - self._date[0] > CONTEXT_MAX_AGE_S:
            return _NAN
        _, day, rmc_utc = self._date
        utc = datetime.combine(day, m.timestamp)
        if utc < rmc_utc - timedelta(hours=12):  # the GGA is past midnight, the RMC's date is not yet
            utc += timedelta(days=1)
        elif utc > rmc_utc + timedelta(hours=12):
            utc -= timedelta(days=1)
        return utc.replace(tzinfo=timezone.utc).timestamp()

    def _gga(self, m, t_s: float) -> GnssSample | None:
        quality = int(m.gps_qual) if m.gps_qual not in (None, "") else 0
        satellites = int(m.num_sats) if m.num_sats else 0
        if quality < 0 or not 0 <= satellites <= 255:
            raise ValueError("impossible GGA")
        utc_s = self._utc_s(m, t_s)
        if quality in _NOT_A_FIX:
            return GnssSample(t_s, _NAN, _NAN, _NAN, _NAN, _NAN, 1, satellites, utc_s)
        if not (m.lat and m.lon and m.lat_dir in ("N", "S") and m.lon_dir in ("E", "W")):
            raise ValueError("GGA fix without a position")
        lat, lon = float(m.latitude), float(m.longitude)
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise ValueError("GGA position out of range")
        alt = _float(m.altitude)
        hdop = _float(m.horizontal_dil)
        vdop = _NAN
        gsa = self._gsa
        if gsa is not None and t_s - gsa[0] <= CONTEXT_MAX_AGE_S:
            fix_type, vdop = gsa[1], gsa[3]
            if fix_type < 2:  # GSA said no fix while GGA has one: the older word loses
                fix_type = 3 if math.isfinite(alt) else 2
        else:
            fix_type = 3 if math.isfinite(alt) else 2
        gst = self._gst
        if gst is not None and t_s - gst[0] <= CONTEXT_MAX_AGE_S:
            h_acc, v_acc = gst[1], gst[2]
        else:
            h_acc, v_acc = hdop * self.uere_m, vdop * self.uere_m
        speed, course = _NAN, _NAN
        motion = self._motion
        if motion is not None and t_s - motion[0] <= CONTEXT_MAX_AGE_S:
            speed, course = motion[1], motion[2]
        return GnssSample(t_s, lat, lon, alt, h_acc, v_acc, fix_type, satellites, utc_s, speed, course)


class NmeaSource(StreamGnssSource):
    """GNSS from an NMEA receiver on a serial port: a :class:`fcd.sensors.source.SensorSource` named ``"nmea"``.

    Parameters
    ----------
    port : str
        The serial device ("/dev/ttyAMA0", "/dev/serial0", "/dev/ttyACM0").
    baud : int
        Line rate [bit/s], 1200..4000000 (most receivers ship at 9600).
    loss_timeout_s : float
        No fix for longer than this [s], 0.2..10, and the source is unhealthy
        (``GNSS_LOSS_S``, default 1.5 s).
    uere_m : float
        Assumed user range error [m] for accuracies from DOPs when the receiver sends no GST.
    clock : callable
        The samples' clock [s] (default monotonic, the daemon's).
    backoff : Backoff, optional
        Delays between attempts to reopen the port (default 0.25 s doubling to 2 s).
    """

    def __init__(self, port: str, baud: int = 9600, loss_timeout_s: float = DEFAULT_LOSS_TIMEOUT_S,
                 uere_m: float = DEFAULT_UERE_M, clock=time.monotonic, backoff: Backoff | None = None) -> None:
        super().__init__("nmea", SerialTransport(port, baud), NmeaDecoder(uere_m), loss_timeout_s, clock, backoff)
