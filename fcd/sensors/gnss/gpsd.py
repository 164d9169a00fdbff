"""GNSS through gpsd, the standard Linux GNSS service: its JSON protocol on TCP 2947.

On connecting, the source sends ``?WATCH={"enable":true,"json":true}`` and gpsd
answers with a stream of newline-terminated JSON reports (``gpsd_json(5)``).
:class:`GpsdDecoder` reads two of them, purely:

TPV (time-position-velocity), one :class:`fcd.messages.GnssSample` each
    ``mode`` 0 (nothing seen yet) and 1 (no fix) -> ``fix_type`` 1 (MAVLink
    GPS_FIX_TYPE_NO_FIX: the receiver is there, without a fix) with NaN position;
    2 and 3 -> 2-D and 3-D fixes.  ``lat``, ``lon`` [deg].  Altitude above mean sea
    level: ``altMSL`` (gpsd >= 3.20); failing that ``altHAE - geoidSep`` (the
    ellipsoidal height less the geoid separation); failing that the deprecated
    ``alt``, which gpsd before 3.20 reported as MSL; NaN if none (a 2-D fix).
    Accuracy: gpsd's ``epx``, ``epy`` (longitude, latitude) and ``epv`` are 95 %
    confidence bounds, so a per-axis 1-sigma is ``ep / 1.96`` and ``h_acc_m`` =
    sqrt(sigma_x^2 + sigma_y^2) (:func:`fcd.sensors.gnss.stream.horizontal_accuracy_m`),
    ``v_acc_m`` = ``epv / 1.96``.  Without ``epx``/``epy``, ``eph`` read as a 95 %
    circular radius (2.448 sigma) gives ``h_acc_m`` = eph * sqrt(2) / 2.448; without
    any, NaN (the filter then uses its fallback sigma).  gpsd's ep* come from its
    own error model (DOPs times an assumed range error) unless the receiver
    reports statistics: when a GST report (the receiver's 1-sigma ``lat``, ``lon``,
    ``alt`` errors [m], from NMEA GST or UBX NAV-PVT) arrived at most
    :data:`GST_MAX_AGE_S` before the TPV, its figures are used instead.  ``time``
    (ISO 8601 UTC) becomes ``time_utc_s``.
SKY
    ``uSat`` (satellites used in the solution), or when absent the number of
    ``satellites`` entries with ``"used": true``, or ``nSat``; kept and put into
    the following TPVs (gpsd sends SKY about once per epoch, after or before TPV).

Every other class (VERSION, DEVICES, WATCH, DEVICE, GST, PPS, TOFF, ...) is read
and ignored.  A line that is not JSON, not an object, a TPV whose ``mode`` is
missing or not 0..3, or one with a fix and a non-numeric or impossible ``lat`` /
``lon`` (outside +-90 / +-180) is refused and counted in ``errors``.

Why our own client, not a library
    The ``gps`` module that gpsd ships is a Debian package, not on PyPI, so a venv
    cannot depend on it.  ``gpsdclient`` (PyPI, 1.3.2, last released January 2023)
    is a small blocking generator over the same socket: it does not reconnect, a
    gpsd restart ends its iterator with an exception, a read cannot be interrupted
    by ``close()`` other than by closing the socket under it, and it gives parsed
    dicts that we would still have to map field by field.  What we need of the
    protocol is one request line and ``json.loads`` per report; the reconnection,
    the interruptible thread and the loss rule are shared with the serial sources
    (:mod:`fcd.sensors.gnss.stream`), so a library would add a dependency and
    remove nothing.  ``gpsd-py3`` and ``gps3`` are unmaintained since 2016-2017.
Loss and reconnection
    :class:`fcd.sensors.gnss.stream.StreamGnssSource`: unhealthy when no TPV with a
    fix arrived for ``GNSS_LOSS_S`` (1.5 s), reconnecting with 0.25..2 s backoff
    when gpsd is down or restarts.

Examples
--------
>>> d = GpsdDecoder()
>>> sky = b'{"class":"SKY","uSat":9,"nSat":14}\\n'
>>> tpv = (b'{"class":"TPV","mode":3,"time":"2026-12-16T08:00:00.000Z","lat":3.3752,'
...        b'"lon":-76.5335,"altMSL":980.0,"epx":3.92,"epy":3.92,"epv":5.88}\\n')
>>> [s] = d.feed(sky + tpv, 12.5)
>>> s.fix_type, s.satellites, round(s.h_acc_m, 3), round(s.v_acc_m, 3), s.alt_amsl_m
(3, 9, 2.828, 3.0, 980.0)
>>> d.feed(b'not json\\n{"class":"TPV"}\\n', 13.0), d.errors
([], 2)
"""

from __future__ import annotations

import json
import math
import time
from datetime import datetime

from fcd.errors import ParameterError
from fcd.messages import GnssSample
from fcd.sensors.gnss.stream import (DEFAULT_LOSS_TIMEOUT_S, Backoff, LineDecoder, StreamGnssSource, TcpTransport,
                                     horizontal_accuracy_m)

__all__ = ["GpsdDecoder", "GpsdSource", "WATCH_REQUEST", "DEFAULT_PORT", "Z95", "GST_MAX_AGE_S"]

#: gpsd's registered port.
DEFAULT_PORT = 2947
#: The request that starts the JSON report stream.
WATCH_REQUEST = b'?WATCH={"enable":true,"json":true}\n'
#: A 95 % bound of a 1-D Gaussian in sigmas.
Z95 = 1.96
#: A 95 % radius of a circular 2-D Gaussian in per-axis sigmas, sqrt(-2 ln 0.05).
_R95 = 2.4477
#: A GST report older than this [s] (arrival time) no longer gives the TPVs' accuracy.
GST_MAX_AGE_S = 2.0
#: A report longer than this without a newline is garbage, dropped and counted.
MAX_LINE_BYTES = 16384
_NAN = float("nan")


def _number(report: dict, key: str) -> float:
    """The report's finite number at ``key``, else NaN (absent, null, a string, a bool)."""
    value = report.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return _NAN
    value = float(value)
    return value if math.isfinite(value) else _NAN


def _utc_s(text) -> float:
    if not isinstance(text, str):
        return _NAN
    try:
        return datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()
    except ValueError:
        return _NAN


class GpsdDecoder(LineDecoder):
    """gpsd's JSON reports -> :class:`GnssSample`, pure (no socket, no clock).

    Attributes
    ----------
    errors : int
        Lines refused (not JSON, a TPV without a valid mode or with impossible coordinates).
    reports : int
        JSON objects read, of any class.
    """

    def __init__(self) -> None:
        super().__init__(MAX_LINE_BYTES)
        self.reports = 0
        self._satellites = 0
        self._gst: tuple[float, float, float, float] | None = None  # t_s, sigma lat, lon, alt [m]

    def _line(self, line: bytes, t_s: float) -> GnssSample | None:
        try:
            report = json.loads(line)
        except (ValueError, UnicodeDecodeError):
            self._refuse(line)
            return None
        if not isinstance(report, dict):
            self._refuse(line)
            return None
        self.reports += 1
        kind = report.get("class")
        if kind == "SKY":
            self._sky(report)
            return None
        if kind == "GST":
            lat, lon, alt = _number(report, "lat"), _number(report, "lon"), _number(report, "alt")
            if lat >= 0.0 and lon >= 0.0:  # NaN fails
                self._gst = (t_s, lat, lon, alt)
            return None
        if kind != "TPV":
            return None
        return self._tpv(report, t_s)

    def _sky(self, report: dict) -> None:
        used = _number(report, "uSat")
        if math.isnan(used):
            satellites = report.get("satellites")
            if isinstance(satellites, list):
                used = float(sum(1 for s in satellites if isinstance(s, dict) and s.get("used") is True))
            else:
                used = _number(report, "nSat")
        if not math.isnan(used) and 0 <= used <= 255:
            self._satellites = int(used)

    def _tpv(self, report: dict, t_s: float) -> GnssSample | None:
        mode = report.get("mode")
        if isinstance(mode, bool) or mode not in (0, 1, 2, 3):
            self._refuse(json.dumps(report).encode())
            return None
        utc_s = _utc_s(report.get("time"))
        if mode < 2:
            return GnssSample(t_s, _NAN, _NAN, _NAN, _NAN, _NAN, 1, self._satellites, utc_s)
        lat, lon = _number(report, "lat"), _number(report, "lon")
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):  # NaN fails too
            self._refuse(json.dumps(report).encode())
            return None
        alt = _number(report, "altMSL")
        if math.isnan(alt):
            alt = _number(report, "altHAE") - _number(report, "geoidSep")
        if math.isnan(alt):
            alt = _number(report, "alt")
        speed, course = _number(report, "speed"), _number(report, "track") % 360.0
        if speed < 0.0:
            speed = _NAN
        gst = self._gst
        if gst is not None and t_s - gst[0] <= GST_MAX_AGE_S:
            return GnssSample(t_s, lat, lon, alt, horizontal_accuracy_m(gst[1], gst[2]), gst[3], mode,
                              self._satellites, utc_s, speed, course)
        epx, epy = _number(report, "epx"), _number(report, "epy")
        if not (math.isnan(epx) or math.isnan(epy)):
            h_acc = horizontal_accuracy_m(epy / Z95, epx / Z95)
        else:
            h_acc = _number(report, "eph") * math.sqrt(2.0) / _R95
        v_acc = _number(report, "epv") / Z95
        return GnssSample(t_s, lat, lon, alt, h_acc, v_acc, mode, self._satellites, utc_s, speed, course)


class GpsdSource(StreamGnssSource):
    """GNSS from a gpsd: a :class:`fcd.sensors.source.SensorSource` named ``"gpsd"``.

    Parameters
    ----------
    host : str
        Where gpsd listens (default the local one).
    port : int
        Its TCP port, 1..65535 (default 2947).
    loss_timeout_s : float
        No TPV with a fix for longer than this [s], 0.2..10, and the source is
        unhealthy (``GNSS_LOSS_S``, default 1.5 s).
    clock : callable
        The samples' clock [s] (default monotonic, the daemon's).
    backoff : Backoff, optional
        Reconnection delays (default 0.25 s doubling to 2 s).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 loss_timeout_s: float = DEFAULT_LOSS_TIMEOUT_S, clock=time.monotonic,
                 backoff: Backoff | None = None) -> None:
        if not isinstance(host, str) or not host:
            raise ParameterError("host", host, "a host name or address")
        super().__init__("gpsd", TcpTransport(host, port, WATCH_REQUEST), GpsdDecoder(), loss_timeout_s, clock,
                         backoff)
