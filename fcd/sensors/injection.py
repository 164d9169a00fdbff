"""Sensors injected over MAVLink by a companion computer or an external simulator.

:class:`InjectionDecoder` is pure: one received message (a pymavlink message
object, read by field name; this module imports no pymavlink) and its arrival
time in, typed samples out.  :class:`InjectionSource` is the thin shell the
vehicle's MAVLink endpoint feeds from its I/O thread (:meth:`InjectionSource.offer`)
and the control period drains (:meth:`InjectionSource.poll`).

HIL_SENSOR -> AccelSample, GyroSample, MagSample, BaroSample
    Only what ``fields_updated`` marks: a vector needs all three of its bits
    (XACC|YACC|ZACC, ...), the barometer ABS_PRESSURE.  MAVLink's body frame is FRD,
    ours FLU: (x, y, z) -> (x, -y, -z).  The magnetometer comes in gauss
    (x 100 -> uT), the pressure in hPa.
HIL_GPS -> GnssSample
    ``fix_type`` below 2 is a sample without a fix; ``lat``, ``lon`` [degE7],
    ``alt`` [mm above MSL]; ``eph``, ``epv`` are HDOP and VDOP x 100 (the common.xml
    definition; 65535 = unknown), turned into accuracies with the assumed range
    error ``uere_m`` as for NMEA (some PX4-style simulators put an accuracy in cm
    there instead: with them prefer GPS_INPUT, whose accuracies are explicit);
    ``satellites_visible`` (255 = unknown -> 0).
GPS_INPUT -> GnssSample
    ``ignore_flags`` honoured: ALT ignored gives a NaN altitude (and at most a 2-D
    fix), HORIZONTAL_ACCURACY ignored falls back to ``hdop`` x ``uere_m`` unless
    HDOP is ignored too (then NaN), and likewise VERTICAL_ACCURACY / VDOP.  RTK and
    DGPS fix types (4..8) stay as MAVLink numbers them (>= 3: a 3-D fix).  UTC from
    ``time_week`` and ``time_week_ms`` (GPS time less :data:`GPS_UTC_LEAP_S`).
ATT_POS_MOCAP, VISION_POSITION_ESTIMATE -> PositionSample
    Local NED position -> ENU (east = y, north = x, up = -z); the attitude, a
    quaternion (w, x, y, z) NED/FRD or (roll, pitch, yaw), becomes a body-FLU-to-ENU
    quaternion through :func:`fcd.frames.thesis_euler_from_mavlink`; the covariance's
    position diagonal (when its first element is not NaN) gives the variances; a
    zero variance (pymavlink's default, all zeros) is taken as unknown, NaN.

Samples are stamped with their arrival on the source's clock: the senders' own
``time_usec`` may be boot time of another machine.  Every refused message is
counted by a one-line reason (:attr:`InjectionDecoder.refusals`, e.g.
``"HIL_GPS: position out of range"``): non-finite or impossible values, a
quaternion whose norm is not 1 +- 0.1.  Nothing raises.

Position samples and the Kalman filter
    The filter measures x, y from :class:`GnssSample` through the projection; it
    takes no local position directly, and core.py passes it only the types it
    knows.  :func:`gnss_sample_from_position` turns a PositionSample whose frame is
    the filter's (origin at home) into a GnssSample the filter can use; wiring it
    into :meth:`fcd.flight.core.FlightCore._intake` is left to the composition of
    sources (docs/sensors-gnss.md).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from datetime import datetime, timedelta, timezone

from fcd.errors import ParameterError
from fcd.frames import quaternion_from_thesis_euler, thesis_euler_from_mavlink, thesis_euler_from_quaternion
from fcd.messages import AccelSample, BaroSample, GnssSample, GyroSample, MagSample, PositionSample, SensorSample
from fcd.sensors.gnss.stream import DEFAULT_UERE_M, check_uere_m
from fcd.sensors.queue import SampleQueue
from fcd.sensors.source import SourceStatus

__all__ = ["InjectionDecoder", "InjectionSource", "MESSAGES", "GPS_UTC_LEAP_S", "DEFAULT_UERE_M",
           "INJECTION_LOSS_TIMEOUT_S", "gnss_sample_from_position"]

#: The messages this source takes.
MESSAGES = frozenset({"HIL_SENSOR", "HIL_GPS", "GPS_INPUT", "ATT_POS_MOCAP", "VISION_POSITION_ESTIMATE"})
#: GPS time is ahead of UTC by this many leap seconds (since 2017-01-01).
GPS_UTC_LEAP_S = 18
#: A kind of message seen once and silent for longer than this [s] makes the source unhealthy.
INJECTION_LOSS_TIMEOUT_S = 1.5

# HIL_SENSOR_UPDATED_FLAGS and GPS_INPUT_IGNORE_FLAGS of common.xml.
_ACC, _GYRO, _MAG, _ABS_PRESSURE = 0x007, 0x038, 0x1C0, 0x200
_IGNORE_ALT, _IGNORE_HDOP, _IGNORE_VDOP = 1, 2, 4
_IGNORE_VEL_HORIZ, _IGNORE_H_ACC, _IGNORE_V_ACC = 8, 64, 128
_GPS_EPOCH = datetime(1980, 1, 6, tzinfo=timezone.utc)
_UNIX_2000_US = 946_684_800_000_000
_QUATERNION_NORM_TOLERANCE = 0.1
_NAN = float("nan")


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def _flu(x: float, y: float, z: float, scale: float = 1.0) -> tuple[float, float, float]:
    """A body FRD vector in FLU, times ``scale``."""
    return (x * scale, -y * scale, -z * scale)


def gnss_sample_from_position(sample: PositionSample, projection) -> GnssSample:
    """The PositionSample as a 3-D GNSS fix through ``projection`` (whose home must be the sample's origin).

    ``h_acc_m`` = sqrt(var_E + var_N), ``v_acc_m`` = sqrt(var_U), NaN where unknown.

    Examples
    --------
    >>> from fcd.geodesy.projection import make_projection
    >>> p = make_projection("local")
    >>> s = PositionSample(1.0, (3.0, 4.0, 2.0), None, (1.0, 3.0, 4.0), "mocap")
    >>> g = gnss_sample_from_position(s, p)
    >>> [round(v, 6) for v in p.to_local(g.lat_deg, g.lon_deg, g.alt_amsl_m)], g.h_acc_m, g.v_acc_m
    ([3.0, 4.0, 2.0], 2.0, 2.0)
    """
    e, n, u = sample.position_enu_m
    lat, lon, alt = projection.to_geodetic(e, n, u)
    ve, vn, vu = sample.position_variance_enu_m2
    return GnssSample(sample.t_s, lat, lon, alt, math.sqrt(ve + vn), math.sqrt(vu), 3, 0)


class InjectionDecoder:
    """Injected MAVLink sensor messages -> typed samples, pure.

    Parameters
    ----------
    uere_m : float
        Assumed 1-sigma user range error [m], for accuracies from HIL_GPS's and GPS_INPUT's DOPs.

    Attributes
    ----------
    decoded : Counter
        Messages turned into samples, by message name.
    refusals : Counter
        Messages refused, by one-line reason ("HIL_SENSOR: accel not finite", ...).

    Examples
    --------
    >>> from types import SimpleNamespace as Msg
    >>> d = InjectionDecoder()
    >>> hil = Msg(get_type=lambda: "HIL_SENSOR", fields_updated=0x7, xacc=0.0, yacc=0.5, zacc=-9.8)
    >>> d.decode(hil, 2.0)
    [AccelSample(t_s=2.0, accel_flu_mps2=(0.0, -0.5, 9.8))]
    """

    def __init__(self, uere_m: float = DEFAULT_UERE_M) -> None:
        self.uere_m = check_uere_m(uere_m)
        self.decoded: Counter = Counter()
        self.refusals: Counter = Counter()
        self._decoders = {"HIL_SENSOR": self._hil_sensor, "HIL_GPS": self._hil_gps, "GPS_INPUT": self._gps_input,
                          "ATT_POS_MOCAP": self._mocap, "VISION_POSITION_ESTIMATE": self._vision}

    @property
    def errors(self) -> int:
        """Messages refused, all reasons."""
        return sum(self.refusals.values())

    def decode(self, message, t_s: float) -> list[SensorSample]:
        """The samples of one message that arrived at ``t_s``; [] for a refused or foreign one."""
        kind = message.get_type()
        decoder = self._decoders.get(kind)
        if decoder is None:
            return []
        try:
            samples, refusal = decoder(message, t_s)
        except (AttributeError, TypeError, ValueError, IndexError, OverflowError):
            samples, refusal = [], "malformed fields"
        if refusal:
            self.refusals[f"{kind}: {refusal}"] += 1
            return []
        self.decoded[kind] += 1
        return samples

    @staticmethod
    def _hil_sensor(m, t_s: float):
        updated = int(m.fields_updated)
        out: list[SensorSample] = []
        if updated & _ACC == _ACC:
            if not _finite(m.xacc, m.yacc, m.zacc):
                return [], "accel not finite"
            out.append(AccelSample(t_s, _flu(m.xacc, m.yacc, m.zacc)))
        if updated & _GYRO == _GYRO:
            if not _finite(m.xgyro, m.ygyro, m.zgyro):
                return [], "gyro not finite"
            out.append(GyroSample(t_s, _flu(m.xgyro, m.ygyro, m.zgyro)))
        if updated & _MAG == _MAG:
            if not _finite(m.xmag, m.ymag, m.zmag):
                return [], "mag not finite"
            out.append(MagSample(t_s, _flu(m.xmag, m.ymag, m.zmag, 100.0)))
        if updated & _ABS_PRESSURE:
            if not (_finite(m.abs_pressure) and m.abs_pressure > 0.0):
                return [], "pressure not positive"
            out.append(BaroSample(t_s, float(m.abs_pressure)))
        if not out:
            return [], "no complete field updated"
        return out, ""

    def _fix(self, t_s: float, fix_type: int, lat_deg: float, lon_deg: float, alt_m: float, h_acc_m: float,
             v_acc_m: float, satellites: int, utc_s: float, speed_mps: float = _NAN, course_deg: float = _NAN):
        """The GnssSample, or the refusal, of a HIL_GPS or GPS_INPUT."""
        if not 0 <= satellites <= 255:
            return [], "satellites out of range"
        if fix_type < 2:
            return [GnssSample(t_s, _NAN, _NAN, _NAN, _NAN, _NAN, 1, satellites, utc_s)], ""
        if not (_finite(lat_deg, lon_deg) and -90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
            return [], "position out of range"
        if math.isinf(alt_m) or math.isinf(h_acc_m) or math.isinf(v_acc_m) or h_acc_m < 0.0 or v_acc_m < 0.0:
            return [], "altitude or accuracy impossible"
        if not (speed_mps >= 0.0 or math.isnan(speed_mps)) or math.isinf(course_deg):
            return [], "ground speed or course impossible"
        return [GnssSample(t_s, lat_deg, lon_deg, alt_m, h_acc_m, v_acc_m, fix_type, satellites, utc_s, speed_mps,
                           course_deg % 360.0)], ""

    def _hil_gps(self, m, t_s: float):
        eph, epv = int(m.eph), int(m.epv)
        h_acc = _NAN if eph == 0xFFFF else eph / 100.0 * self.uere_m
        v_acc = _NAN if epv == 0xFFFF else epv / 100.0 * self.uere_m
        satellites = int(m.satellites_visible)
        utc_s = m.time_usec * 1e-6 if m.time_usec > _UNIX_2000_US else _NAN
        speed = _NAN if int(m.vel) == 0xFFFF else m.vel / 100.0
        course = _NAN if int(m.cog) == 0xFFFF else m.cog / 100.0
        return self._fix(t_s, int(m.fix_type), m.lat * 1e-7, m.lon * 1e-7, m.alt / 1000.0, h_acc, v_acc,
                         0 if satellites == 255 else satellites, utc_s, speed, course)

    def _gps_input(self, m, t_s: float):
        ignore = int(m.ignore_flags)
        fix_type = int(m.fix_type)
        if ignore & _IGNORE_ALT:
            alt, fix_type = _NAN, min(fix_type, 2)
        elif _finite(m.alt):
            alt = float(m.alt)
        else:
            return [], "altitude not finite"

        def accuracy(accuracy_flag: int, accuracy_m: float, dop_flag: int, dop: float) -> float:
            if not ignore & accuracy_flag:
                return float(accuracy_m)
            return _NAN if ignore & dop_flag else float(dop) * self.uere_m

        h_acc = accuracy(_IGNORE_H_ACC, m.horiz_accuracy, _IGNORE_HDOP, m.hdop)
        v_acc = accuracy(_IGNORE_V_ACC, m.vert_accuracy, _IGNORE_VDOP, m.vdop)
        utc_s = _NAN
        if m.time_week > 0:
            utc = _GPS_EPOCH + timedelta(weeks=int(m.time_week), milliseconds=int(m.time_week_ms),
                                         seconds=-GPS_UTC_LEAP_S)
            utc_s = utc.timestamp()
        speed = course = _NAN
        if not ignore & _IGNORE_VEL_HORIZ:
            if not _finite(m.vn, m.ve):
                return [], "velocity not finite"
            speed, course = math.hypot(m.vn, m.ve), math.degrees(math.atan2(m.ve, m.vn))
        return self._fix(t_s, fix_type, m.lat * 1e-7, m.lon * 1e-7, alt, h_acc, v_acc, int(m.satellites_visible),
                         utc_s, speed, course)

    @staticmethod
    def _position(m, t_s: float, source: str, euler_ned, covariance, reset_counter: int = 0):
        if not _finite(m.x, m.y, m.z):
            return [], "position not finite"
        quat = None
        if euler_ned is not None:
            if not _finite(*euler_ned):
                return [], "attitude not finite"
            quat = quaternion_from_thesis_euler(*thesis_euler_from_mavlink(*euler_ned))
        variance = (_NAN, _NAN, _NAN)
        if covariance is not None and len(covariance) >= 12 and not math.isnan(covariance[0]):
            xx, yy, zz = covariance[0], covariance[6], covariance[11]
            if not (_finite(xx, yy, zz) and min(xx, yy, zz) >= 0.0):
                return [], "covariance impossible"
            variance = tuple(float(v) if v > 0.0 else _NAN for v in (yy, xx, zz))
        return [PositionSample(t_s, (float(m.y), float(m.x), -float(m.z)), quat, variance, source,
                               int(reset_counter))], ""

    def _mocap(self, m, t_s: float):
        w, x, y, z = (float(v) for v in m.q)
        if not _finite(w, x, y, z):
            return [], "attitude not finite"
        if abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) > _QUATERNION_NORM_TOLERANCE:
            return [], "quaternion not unit"
        # eq. 4.45 on the NED/FRD quaternion gives (yaw, pitch, -roll) of the aviation angles
        yaw, pitch, minus_roll = thesis_euler_from_quaternion((x, y, z, w))
        return self._position(m, t_s, "mocap", (-minus_roll, pitch, yaw), m.covariance)

    def _vision(self, m, t_s: float):
        return self._position(m, t_s, "vision", (m.roll, m.pitch, m.yaw), m.covariance, m.reset_counter)


class InjectionSource:
    """The injected sensors as a :class:`fcd.sensors.source.SensorSource` named ``"mavlink-injection"``.

    The MAVLink endpoint calls :meth:`offer` for each message of :data:`MESSAGES`
    from its I/O thread; the message is decoded there, stamped with ``clock()``,
    and queued; :meth:`poll` on the control thread drains the queue.

    Parameters
    ----------
    loss_timeout_s : float
        A message kind seen once and silent for longer than this [s], 0.05..10,
        makes the source unhealthy, naming the kind.
    uere_m : float
        Assumed user range error [m] for accuracies from DOPs.
    clock : callable
        The samples' clock [s] (default monotonic, the daemon's).
    max_queued : int
        Samples kept for the next poll (the oldest are dropped beyond, counted in ``dropped``).
    """

    name = "mavlink-injection"

    def __init__(self, loss_timeout_s: float = INJECTION_LOSS_TIMEOUT_S, uere_m: float = DEFAULT_UERE_M,
                 clock=time.monotonic, max_queued: int = 1024) -> None:
        if not (_finite(loss_timeout_s) and 0.05 <= loss_timeout_s <= 10.0):
            raise ParameterError("loss_timeout_s", loss_timeout_s, "a number in 0.05..10 s")
        self.loss_timeout_s = float(loss_timeout_s)
        self.decoder = InjectionDecoder(uere_m)
        self.clock = clock
        self._queue = SampleQueue(max_queued)
        self._last_s: dict[str, float] = {}
        self._samples = 0

    @property
    def dropped(self) -> int:
        """Samples dropped because nobody polled."""
        return self._queue.dropped

    def start(self) -> None:
        """Nothing to open: the endpoint feeds the source."""

    def close(self) -> None:
        """Nothing to release."""

    def offer(self, message) -> None:
        """One received message (any kind; others are ignored); called from the I/O thread."""
        t_s = self.clock()
        samples = self.decoder.decode(message, t_s)
        if not samples:
            return
        self._last_s[message.get_type()] = t_s
        self._queue.put(samples)
        self._samples += len(samples)

    def poll(self, now_s: float) -> list[SensorSample]:
        """The samples that arrived since the last call, oldest first (never blocks)."""
        return self._queue.drain()

    def status(self, now_s: float) -> SourceStatus:
        """Present once anything was injected; healthy while every kind seen is fresh."""
        errors = self.decoder.errors
        last = dict(self._last_s)
        if not last:
            return SourceStatus(now_s, False, False, f"{self.name}: nothing injected yet", 0, errors)
        stale = sorted((now_s - t, kind) for kind, t in last.items() if now_s - t > self.loss_timeout_s)
        if stale:
            age_s, kind = stale[-1]
            return SourceStatus(now_s, True, False, f"{self.name}: no {kind} for {age_s:.1f} s "
                                f"(bound {self.loss_timeout_s:g} s)", self._samples, errors)
        return SourceStatus(now_s, True, True, "", self._samples, errors)
