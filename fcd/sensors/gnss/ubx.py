"""GNSS straight from a u-blox receiver speaking UBX, parsed with pyubx2.

:class:`UbxDecoder` is pure: it finds UBX frames in a byte stream (sync 0xB5 0x62,
class, id, little-endian length, payload, Fletcher checksum), checks each frame's
checksum, and decodes UBX-NAV-PVT (class 0x01, id 0x07), the receiver's one
navigation solution per epoch, with pyubx2 into a :class:`fcd.messages.GnssSample`:

* ``fixType`` 2 -> 2-D, 3 (3-D) and 4 (GNSS + dead reckoning) -> 3-D; 0 (none),
  1 (dead reckoning only), 5 (time only), ``gnssFixOK`` 0 or ``invalidLlh`` 1 ->
  ``fix_type`` 1 (no fix) with NaN position, as u-blox's interface description
  says a fix is valid only with gnssFixOK;
* ``lat``, ``lon`` [deg], ``hMSL`` [mm] -> ``alt_amsl_m``;
* ``hAcc`` [mm] -> ``h_acc_m`` (u-blox's horizontal accuracy estimate, the quantity
  :class:`fcd.messages.GnssSample` means), ``vAcc`` [mm] -> ``v_acc_m``;
* ``numSV`` -> ``satellites``; the UTC date and time (with ``nano``) when
  ``validDate`` and ``validTime`` -> ``time_utc_s``.

Other UBX messages with a good checksum (NAV-SAT, ACK, MON, ...) are ignored and
counted in ``ignored``; bytes outside frames (the NMEA a receiver sends on the same
port by default) are skipped and counted in ``skipped_bytes``.  Refused and counted
in ``errors``: a frame with a wrong checksum, a length beyond
:data:`MAX_PAYLOAD_BYTES`, a NAV-PVT of the wrong length or that pyubx2 cannot
parse, or impossible coordinates.  After a refused frame the decoder searches for
the next sync from the byte after the bad frame's sync, so a corrupt length cannot
swallow good frames behind it.

:class:`UbxSource` reads a serial port on its own thread
(:class:`fcd.sensors.gnss.stream.StreamGnssSource`): unhealthy after
``GNSS_LOSS_S`` (1.5 s) without a fix, reopening the port with backoff when the
receiver vanishes.  The receiver must output NAV-PVT on that port: configured once
and saved (docs/sensors-gnss.md), or at every open with ``configure_rate_hz``, which
sends :func:`nav_pvt_configuration` (RAM only: nothing is written to the receiver's
flash, and a receiver that lost power is configured again when the port reopens).

Examples
--------
>>> from pyubx2 import GET, UBXMessage
>>> pvt = UBXMessage("NAV", "NAV-PVT", GET, fixType=3, gnssFixOk=1, numSV=12, lat=3.3752, lon=-76.5335,
...                  hMSL=980250, hAcc=1200, vAcc=2100).serialize()
>>> d = UbxDecoder()
>>> [s] = d.feed(b"$GPTXT,junk*00\\r\\n" + pvt, 7.0)
>>> s.lat_deg, s.lon_deg, s.alt_amsl_m, s.h_acc_m, s.v_acc_m, s.fix_type, s.satellites
(3.3752, -76.5335, 980.25, 1.2, 2.1, 3, 12)
>>> bad = bytearray(pvt); bad[20] ^= 0xFF
>>> d.feed(bytes(bad), 8.0), d.errors
([], 1)
"""

from __future__ import annotations

import math
import time
from datetime import datetime, timezone

from pyubx2 import SET, SET_LAYER_RAM, TXN_NONE, UBXMessage, UBXReader
from pyubx2.exceptions import UBXMessageError, UBXParseError, UBXTypeError
from pyubx2.ubxhelpers import calc_checksum

from fcd.errors import ParameterError
from fcd.messages import GnssSample
from fcd.sensors.gnss.stream import DEFAULT_LOSS_TIMEOUT_S, Backoff, SerialTransport, StreamGnssSource

__all__ = ["UbxDecoder", "UbxSource", "MAX_PAYLOAD_BYTES", "NAV_PVT", "nav_pvt_configuration"]

_SYNC = b"\xb5\x62"
#: (class, id) of UBX-NAV-PVT.
NAV_PVT = (0x01, 0x07)
_NAV_PVT_LENGTH = 92
#: Longer payloads are taken as a corrupt length field (the largest common message, MON-VER, is a few hundred).
MAX_PAYLOAD_BYTES = 2048
_NAN = float("nan")


def nav_pvt_configuration(rate_hz: float) -> bytes:
    """The UBX frames that make a u-blox receiver send NAV-PVT at ``rate_hz`` on UART1 and USB, in RAM.

    For generation 9 and 10 receivers a CFG-VALSET (``CFG_MSGOUT_UBX_NAV_PVT_UART1``,
    ``..._USB``, ``CFG_RATE_MEAS``); for generation 8 and older the legacy CFG-MSG
    and CFG-RATE.  A receiver acknowledges what it knows and refuses the rest with
    ACK-NAK, so one sequence serves both.

    Parameters
    ----------
    rate_hz : float
        Solutions per second, 0.25..25 (a measurement period of 40..4000 ms).

    Examples
    --------
    >>> import io
    >>> frames = nav_pvt_configuration(5.0)
    >>> [(m.identity, getattr(m, "measRate", None)) for _, m in UBXReader(io.BytesIO(frames), msgmode=SET)]
    [('CFG-VALSET', None), ('CFG-MSG', None), ('CFG-RATE', 200)]
    """
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or not 0.25 <= rate_hz <= 25.0:
        raise ParameterError("rate_hz", rate_hz, "a number in 0.25..25 Hz")
    period_ms = int(round(1000.0 / rate_hz))
    valset = UBXMessage.config_set(SET_LAYER_RAM, TXN_NONE, [("CFG_MSGOUT_UBX_NAV_PVT_UART1", 1),
                                                             ("CFG_MSGOUT_UBX_NAV_PVT_USB", 1),
                                                             ("CFG_RATE_MEAS", period_ms)])
    legacy_msg = UBXMessage("CFG", "CFG-MSG", SET, msgClass=NAV_PVT[0], msgID=NAV_PVT[1], rateUART1=1, rateUSB=1)
    legacy_rate = UBXMessage("CFG", "CFG-RATE", SET, measRate=period_ms, navRate=1, timeRef=0)
    return valset.serialize() + legacy_msg.serialize() + legacy_rate.serialize()


class UbxDecoder:
    """UBX bytes -> :class:`GnssSample` from NAV-PVT, pure (no port, no clock).

    Attributes
    ----------
    errors : int
        Frames refused (bad checksum, impossible length, unparsable or impossible NAV-PVT).
    ignored : int
        Good frames of other messages.
    skipped_bytes : int
        Bytes outside UBX frames (NMEA, noise).
    """

    def __init__(self) -> None:
        self.errors = 0
        self.ignored = 0
        self.skipped_bytes = 0
        self._buffer = bytearray()

    def reset(self) -> None:
        """Forget a partial frame (the port was reopened)."""
        self._buffer.clear()

    def feed(self, data: bytes, t_s: float) -> list[GnssSample]:
        """The samples of the NAV-PVT frames completed by ``data``, stamped ``t_s``."""
        buf = self._buffer
        buf += data
        out = []
        start = 0
        while True:
            sync = buf.find(_SYNC, start)
            if sync < 0:
                keep = 1 if buf[-1:] == _SYNC[:1] else 0  # half a sync at the end waits for its second byte
                self.skipped_bytes += len(buf) - start - keep
                start = len(buf) - keep
                break
            self.skipped_bytes += sync - start
            start = sync
            if len(buf) - start < 6:
                break
            length = buf[start + 4] | (buf[start + 5] << 8)
            if length > MAX_PAYLOAD_BYTES:
                self.errors += 1
                start += 1
                continue
            end = start + 6 + length + 2
            if len(buf) < end:
                break
            frame = bytes(buf[start:end])
            if calc_checksum(frame[2:-2]) != frame[-2:]:
                self.errors += 1
                start += 1
                continue
            if (frame[2], frame[3]) == NAV_PVT:
                sample = self._nav_pvt(frame, t_s)
                if sample is None:
                    self.errors += 1
                else:
                    out.append(sample)
            else:
                self.ignored += 1
            start = end
        del buf[:start]
        return out

    @staticmethod
    def _nav_pvt(frame: bytes, t_s: float) -> GnssSample | None:
        if len(frame) != 6 + _NAV_PVT_LENGTH + 2:
            return None
        try:
            m = UBXReader.parse(frame)
        except (UBXParseError, UBXMessageError, UBXTypeError, ValueError):
            return None
        utc_s = _NAN
        if m.validDate and m.validTime:
            try:
                utc_s = datetime(m.year, m.month, m.day, m.hour, m.min, min(m.second, 59),
                                 tzinfo=timezone.utc).timestamp() + m.nano * 1e-9
            except ValueError:
                utc_s = _NAN
        satellites = int(m.numSV)
        if not (m.gnssFixOk and m.fixType in (2, 3, 4)) or getattr(m, "invalidLlh", 0):
            return GnssSample(t_s, _NAN, _NAN, _NAN, _NAN, _NAN, 1, satellites, utc_s)
        lat, lon = float(m.lat), float(m.lon)
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return None
        alt_m = m.hMSL / 1000.0
        h_acc_m, v_acc_m = m.hAcc / 1000.0, m.vAcc / 1000.0
        if not all(math.isfinite(v) for v in (alt_m, h_acc_m, v_acc_m)):
            return None
        speed_mps, course_deg = m.gSpeed / 1000.0, float(m.headMot) % 360.0
        return GnssSample(t_s, lat, lon, alt_m, h_acc_m, v_acc_m, 2 if m.fixType == 2 else 3, satellites, utc_s,
                          speed_mps if speed_mps >= 0.0 else _NAN, course_deg)


class UbxSource(StreamGnssSource):
    """GNSS from a u-blox receiver's UBX output on a serial port: a SensorSource named ``"ubx"``.

    Parameters
    ----------
    port : str
        The serial device ("/dev/ttyAMA0", "/dev/serial0", "/dev/ttyACM0" for USB).
    baud : int
        Line rate [bit/s], 1200..4000000 (u-blox M8 ships at 9600, M9 and M10 at 38400;
        over USB it does not matter).
    loss_timeout_s : float
        No fix for longer than this [s], 0.2..10, and the source is unhealthy
        (``GNSS_LOSS_S``, default 1.5 s).
    clock : callable
        The samples' clock [s] (default monotonic, the daemon's).
    backoff : Backoff, optional
        Delays between attempts to reopen the port (default 0.25 s doubling to 2 s).
    configure_rate_hz : float, optional
        Send :func:`nav_pvt_configuration` at this rate (0.25..25 Hz) at every
        open; None (default) leaves the receiver as it is.
    """

    def __init__(self, port: str, baud: int = 38400, loss_timeout_s: float = DEFAULT_LOSS_TIMEOUT_S,
                 clock=time.monotonic, backoff: Backoff | None = None,
                 configure_rate_hz: float | None = None) -> None:
        greeting = b"" if configure_rate_hz is None else nav_pvt_configuration(configure_rate_hz)
        super().__init__("ubx", SerialTransport(port, baud, greeting), UbxDecoder(), loss_timeout_s, clock,
                         backoff)
