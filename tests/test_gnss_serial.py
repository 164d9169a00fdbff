"""GNSS receivers on a serial port: NMEA 0183 (pynmea2) and u-blox UBX (pyubx2), on a real pty.

The sources run unchanged on their own threads and open the pty's slave through
pyserial; the test writes what a receiver would, corrupt sentences and frames
included, then unplugs and plugs the receiver again.  The sources stamp what
arrives with a :class:`~gnss_helpers.SteppedClock` and their statuses are taken
at instants the test names, so the loss bound is checked exactly, whatever the
test machine's pace; the waits on the reader thread only guard against a hang.
"""

import io
import math
from datetime import timedelta

import pytest
from pyubx2 import GET, SET, UBXMessage, UBXReader

from fcd.messages import GnssSample
from fcd.sensors.gnss.nmea import NmeaDecoder, NmeaSource
from fcd.sensors.gnss.stream import Backoff
from fcd.sensors.gnss.ubx import UbxDecoder, UbxSource, nav_pvt_configuration
from sitl.sensors.nmea_log import DEFAULT_START_UTC, epoch_sentences, nmea_sentence
from gnss_helpers import Receiver, SteppedClock, wait_status

pytestmark = pytest.mark.e2e

#: Longest wait for the reader thread and the pty [s]: only a hang reaches it.
HANG_S = 20.0


def _fixes(n: int) -> list[GnssSample]:
    """A short walk north-east from Cali, 1 m a fix, with varying accuracy."""
    return [GnssSample(float(k), 3.3752 + k * 9e-6, -76.5335 + k * 9e-6, 980.0 + 0.5 * k, 1.0 + 0.1 * k,
                       2.0 + 0.1 * k, 3, 10 + k) for k in range(n)]


def _nmea(fix: GnssSample, k: int) -> bytes:
    return "".join(epoch_sentences(fix, DEFAULT_START_UTC + timedelta(seconds=k))).encode()


def _flip(sentence: str) -> str:
    """One payload character changed, the checksum kept: a line error."""
    return sentence[:10] + ("1" if sentence[10] != "1" else "2") + sentence[11:]


BAD_NMEA = [
    _flip(nmea_sentence("GPGGA,080009.00,0322.512000,N,07632.010000,W,1,09,0.7,980.000,M,10.0,M,,")),
    "$GPGGA,080009.00,0322.512000,N,07632.010000,W,1,09,0.7,980.000,M,10.0,M,,\r\n",  # no checksum
    nmea_sentence("GPGGA,080009.00,9922.512000,N,07632.010000,W,1,09,0.7,980.000,M,10.0,M,,"),  # lat 99 deg
    nmea_sentence("GPGGA,080009.00,0322.512000,N,07632.010000,W,1,xx,0.7,980.000,M,10.0,M,,"),
    nmea_sentence("GPGST,080009.00,1.0,1.0,1.0,0.0,-1.0,1.0,2.0"),  # a negative sigma
    "\x00\x7f garbage from a baud-rate mismatch\r\n",
    "$GPRMC,0800" + "9" * 200 + "\r\n",  # far too long
]


@pytest.mark.unit
def test_nmea_decoder_refuses_each_bad_sentence_and_reads_the_good_ones():
    d = NmeaDecoder()
    fixes = _fixes(3)
    stream = _nmea(fixes[0], 0) + "".join(BAD_NMEA).encode() + _nmea(fixes[1], 1) + b"\xff\xfe\r\n" \
        + _nmea(fixes[2], 2)
    samples = d.feed(stream, 100.0)
    assert d.errors == len(BAD_NMEA) + 1
    assert d.ignored == 3 * 3  # GSV, three per epoch (13 satellites at most here)
    assert len(samples) == 3
    for s, fix in zip(samples, fixes):
        assert (s.lat_deg, s.lon_deg) == (pytest.approx(fix.lat_deg, abs=1e-9), pytest.approx(fix.lon_deg, abs=1e-9))
        assert s.alt_amsl_m == pytest.approx(fix.alt_amsl_m, abs=1e-3) and s.satellites == fix.satellites
    # The first GGA comes before any GSA/GST: HDOP times the assumed range error; then the receiver's GST.
    assert samples[0].h_acc_m == pytest.approx(round(fixes[0].h_acc_m / 2.0, 1) * d.uere_m)
    assert samples[2].h_acc_m == pytest.approx(fixes[1].h_acc_m, abs=0.01)
    assert samples[2].v_acc_m == pytest.approx(fixes[1].v_acc_m, abs=0.01)
    assert samples[1].time_utc_s == DEFAULT_START_UTC.timestamp() + 1.0


@pytest.mark.unit
def test_nmea_no_fix_and_midnight():
    d = NmeaDecoder()
    d.feed(nmea_sentence("GPRMC,235959.50,A,0322.5,N,07632.0,W,0.0,0.0,161226,,,A").encode(), 1.0)
    [nofix, after] = d.feed((nmea_sentence("GPGGA,235959.50,,,,,0,00,99.99,,,,,,")
                             + nmea_sentence("GPGGA,000000.50,0322.5,N,07632.0,W,1,05,1.0,900.0,M,,M,,")).encode(), 1.5)
    assert nofix.fix_type == 1 and math.isnan(nofix.lat_deg)
    assert after.fix_type == 3 and after.time_utc_s - nofix.time_utc_s == pytest.approx(1.0)
    [dead_reckoning] = d.feed(nmea_sentence("GPGGA,000001.50,0322.5,N,07632.0,W,6,05,1.0,900.0,M,,M,,").encode(), 2.0)
    assert dead_reckoning.fix_type == 1 and d.errors == 0


def test_nmea_receiver_on_a_pty_counts_corrupt_sentences_detects_loss_and_comes_back(tmp_path):
    receiver = Receiver(tmp_path / "ttyGNSS")
    clock = SteppedClock(100.0)
    source = NmeaSource(str(receiver.link), 9600, clock=clock, backoff=Backoff(0.05, 0.2))
    bound_s = source.loss_timeout_s
    source.start()
    try:
        status, _ = wait_status(source, lambda s: s.present, HANG_S, clock)
        assert not status.healthy and status.reason == "nmea: no fix yet"
        fixes = _fixes(6)
        for k, fix in enumerate(fixes):
            receiver.write(_nmea(fix, k) + BAD_NMEA[k % len(BAD_NMEA)].encode())
        status, samples = wait_status(source, lambda s: s.samples == len(fixes) and s.errors == len(fixes), HANG_S,
                                      clock)
        assert status.healthy and status.reason == ""
        assert [round(s.lat_deg, 9) for s in samples] == [round(f.lat_deg, 9) for f in fixes]
        assert {s.t_s for s in samples} == {clock.t_s}  # stamped on arrival, on the source's clock
        # The loss is reported by the first status after the bound, and not before.
        assert source.status(clock.t_s + bound_s).healthy
        status = source.status(clock.t_s + bound_s + 0.01)
        assert not status.healthy and status.present
        assert status.reason == f"nmea: no fix for 1.5 s (bound {bound_s:g} s)"
        assert source.poll(clock.t_s) == []

        receiver.unplug()
        status, _ = wait_status(source, lambda s: not s.present, HANG_S, clock)
        assert str(receiver.link) in status.reason
        receiver.plug()
        wait_status(source, lambda s: s.present, HANG_S, clock)
        clock.t_s += 10.0
        receiver.write(_nmea(fixes[0], 10))
        status, samples = wait_status(source, lambda s: s.healthy, HANG_S, clock)
        assert len(samples) == 1 and source.connections == 2 and status.errors == len(fixes)
    finally:
        source.close()
        receiver.unplug()


def _pvt(fix: GnssSample, second: int, fix_type: int = 3, fix_ok: int = 1) -> bytes:
    return UBXMessage("NAV", "NAV-PVT", GET, year=2026, month=12, day=16, hour=8, min=0, second=second, nano=0,
                      validDate=1, validTime=1, fixType=fix_type, gnssFixOk=fix_ok, numSV=fix.satellites,
                      lat=fix.lat_deg, lon=fix.lon_deg, hMSL=round(fix.alt_amsl_m * 1000),
                      hAcc=round(fix.h_acc_m * 1000), vAcc=round(fix.v_acc_m * 1000)).serialize()


def _corrupt(frame: bytes, index: int) -> bytes:
    bad = bytearray(frame)
    bad[index] ^= 0x5A
    return bytes(bad)


def _bad_ubx() -> list[bytes]:
    pvt = _pvt(_fixes(1)[0], 0)
    return [
        _corrupt(pvt, 30),                   # a payload byte: checksum error
        _corrupt(pvt, len(pvt) - 1),         # the checksum itself
        pvt[:4] + b"\xff\xff" + pvt[6:],     # an impossible length
        b"\xb5\x62\x01\x07\x04\x00\x01\x02\x03\x04" + b"\x00\x00",  # NAV-PVT of 4 bytes, bad checksum too
    ]


@pytest.mark.unit
def test_ubx_decoder_refuses_bad_frames_skips_nmea_and_ignores_other_messages():
    d = UbxDecoder()
    fixes = _fixes(3)
    sat = UBXMessage("NAV", "NAV-SAT", GET, iTOW=0, version=1, numSvs=0).serialize()
    nmea = nmea_sentence("GPTXT,01,01,02,u-blox").encode()
    stream = _pvt(fixes[0], 0) + b"".join(_bad_ubx()) + nmea + sat + _pvt(fixes[1], 1) + _pvt(fixes[2], 2)
    samples = []
    for i in range(0, len(stream), 7):  # as a port delivers it: in small pieces
        samples += d.feed(stream[i:i + 7], 50.0)
    assert d.errors == len(_bad_ubx()) and d.ignored == 1 and d.skipped_bytes >= len(nmea)
    assert len(samples) == 3
    for s, fix in zip(samples, fixes):
        assert (s.lat_deg, s.lon_deg, s.alt_amsl_m) == (pytest.approx(fix.lat_deg, abs=1e-7),
                                                        pytest.approx(fix.lon_deg, abs=1e-7),
                                                        pytest.approx(fix.alt_amsl_m, abs=1e-3))
        assert (s.h_acc_m, s.v_acc_m, s.satellites, s.fix_type) == (pytest.approx(fix.h_acc_m, abs=1e-3),
                                                                   pytest.approx(fix.v_acc_m, abs=1e-3),
                                                                   fix.satellites, 3)
    assert samples[1].time_utc_s == DEFAULT_START_UTC.timestamp() + 1.0
    [dr, invalid, two_d] = d.feed(_pvt(fixes[0], 3, fix_type=1) + _pvt(fixes[0], 4, fix_ok=0)
                                  + _pvt(fixes[0], 5, fix_type=2), 51.0)
    assert (dr.fix_type, invalid.fix_type, two_d.fix_type) == (1, 1, 2)
    assert math.isnan(dr.lat_deg) and math.isnan(invalid.lat_deg)


def test_ubx_receiver_on_a_pty_counts_corrupt_frames_detects_loss_and_comes_back(tmp_path):
    receiver = Receiver(tmp_path / "ttyUBX")
    clock = SteppedClock(100.0)
    source = UbxSource(str(receiver.link), 38400, clock=clock, backoff=Backoff(0.05, 0.2))
    bound_s = source.loss_timeout_s
    source.start()
    try:
        wait_status(source, lambda s: s.present, HANG_S, clock)
        fixes = _fixes(4)
        bad = _bad_ubx()
        for k, fix in enumerate(fixes):
            receiver.write(_pvt(fix, k) + bad[k])
        status, samples = wait_status(source, lambda s: s.samples == len(fixes) and s.errors == len(bad), HANG_S,
                                      clock)
        assert status.healthy and [s.satellites for s in samples] == [f.satellites for f in fixes]
        assert source.status(clock.t_s + bound_s).healthy
        status = source.status(clock.t_s + bound_s + 0.01)
        assert not status.healthy and status.reason.startswith("ubx: no fix for")

        receiver.unplug()
        wait_status(source, lambda s: not s.present, HANG_S, clock)
        receiver.plug()
        wait_status(source, lambda s: s.present, HANG_S, clock)
        clock.t_s += 10.0
        receiver.write(_pvt(fixes[0], 10))
        wait_status(source, lambda s: s.healthy, HANG_S, clock)
        assert source.connections == 2
    finally:
        source.close()
        receiver.unplug()


def test_ubx_source_configures_the_receiver_at_every_open(tmp_path):
    receiver = Receiver(tmp_path / "ttyUBX")
    source = UbxSource(str(receiver.link), 115200, backoff=Backoff(0.05, 0.2), configure_rate_hz=10.0)
    expected = nav_pvt_configuration(10.0)
    source.start()
    try:
        for opening in range(2):
            wait_status(source, lambda s: s.present, HANG_S)
            sent = receiver.read(len(expected), HANG_S)
            assert sent == expected, f"opening {opening}"
            messages = [m for _, m in UBXReader(io.BytesIO(sent), msgmode=SET)]
            assert [m.identity for m in messages] == ["CFG-VALSET", "CFG-MSG", "CFG-RATE"]
            assert messages[0].CFG_MSGOUT_UBX_NAV_PVT_UART1 == 1 and messages[0].CFG_RATE_MEAS == 100
            receiver.unplug()
            wait_status(source, lambda s: not s.present, HANG_S)
            receiver.plug()
    finally:
        source.close()
        receiver.unplug()


def test_a_missing_port_is_a_status_not_an_error(tmp_path):
    source = NmeaSource(str(tmp_path / "nothing"), 9600, backoff=Backoff(0.05, 0.1))
    source.start()
    try:
        status, samples = wait_status(source, lambda s: "nothing" in s.reason, HANG_S)
        assert not status.present and not status.healthy and samples == []
    finally:
        source.close()
