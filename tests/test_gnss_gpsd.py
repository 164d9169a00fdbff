"""GNSS through gpsd: the JSON decoder, and a real gpsd (gpsfake) replaying an NMEA log of a SITL flight.

gpsfake (Debian package gpsd-clients, with gpsd) starts its own gpsd on a free
port and feeds it the log through a pty, as a receiver would; the source under
test is the daemon's :class:`GpsdSource` on its own thread, unchanged.  gpsfake
and gpsd run on the wall clock, but the source stamps what arrives with a
:class:`~gnss_helpers.SteppedClock` and is judged at instants the test names:
the replay is collected until gpsd has reported the log's last epoch, and the
loss bound is checked exactly, so no stall of the test machine, mid-replay or
after it, changes an outcome.
"""

import dataclasses
import json
import math
import shutil
import subprocess
import time

import pytest
from gnss_helpers import SteppedClock, wait_status

from fcd.geodesy.projection import THESIS_HOME, make_projection
from fcd.sensors.gnss.gpsd import GST_MAX_AGE_S, GpsdDecoder, GpsdSource
from fcd.sensors.gnss.stream import Backoff, FixWatch, horizontal_accuracy_m
from sitl.loopback import free_tcp_port, stop_process
from sitl.sensors.nmea_log import flight_nmea_log

pytestmark = pytest.mark.unit

# gpsfake feeds one sentence per CYCLE_S: four per epoch, so 5 fixes a second.
CYCLE_S = 0.05
# NMEA's six decimals of a minute (1.9 mm) and gpsd's nine decimals of a degree.
PROJECTION_TOLERANCE_M = 0.005


def _line(report: dict) -> bytes:
    return (json.dumps(report) + "\n").encode()


def test_tpv_fields_map_to_a_sample_with_msl_altitude_and_one_sigma_accuracy():
    d = GpsdDecoder()
    d.feed(_line({"class": "SKY", "satellites": [{"PRN": 1, "used": True}, {"PRN": 2, "used": False},
                                                 {"PRN": 3, "used": True}]}), 1.0)
    [s] = d.feed(_line({"class": "TPV", "mode": 3, "time": "2026-12-16T08:00:01.500Z", "lat": -33.5, "lon": 151.25,
                        "altHAE": 100.0, "geoidSep": 22.5, "epx": 1.96, "epy": 3.92, "epv": 9.8}), 2.0)
    assert (s.t_s, s.lat_deg, s.lon_deg, s.fix_type, s.satellites) == (2.0, -33.5, 151.25, 3, 2)
    assert s.alt_amsl_m == pytest.approx(77.5)  # altHAE - geoidSep without altMSL
    assert s.h_acc_m == pytest.approx(math.hypot(1.0, 2.0))
    assert s.v_acc_m == pytest.approx(5.0)
    assert s.time_utc_s == pytest.approx(1797408001.5)
    [old] = d.feed(_line({"class": "TPV", "mode": 2, "lat": 1.0, "lon": 2.0, "alt": 50.0, "eph": 2.4477}), 3.0)
    assert old.alt_amsl_m == 50.0 and old.fix_type == 2  # gpsd before 3.20: alt is MSL
    assert old.h_acc_m == pytest.approx(math.sqrt(2.0))  # eph as a 95 % circle
    assert math.isnan(old.v_acc_m) and math.isnan(old.time_utc_s)
    assert d.errors == 0


def test_a_receiver_gst_gives_the_accuracy_while_fresh():
    d = GpsdDecoder()
    d.feed(_line({"class": "GST", "lat": 0.6, "lon": 0.8, "alt": 1.5}), 10.0)
    tpv = {"class": "TPV", "mode": 3, "lat": 1.0, "lon": 2.0, "altMSL": 5.0, "eph": 20.0, "epv": 30.0}
    [fresh] = d.feed(_line(tpv), 10.0 + GST_MAX_AGE_S)
    [stale] = d.feed(_line(tpv), 10.1 + GST_MAX_AGE_S)
    assert (fresh.h_acc_m, fresh.v_acc_m) == (pytest.approx(1.0), 1.5)
    assert stale.h_acc_m == pytest.approx(20.0 * math.sqrt(2.0) / 2.4477)


def test_no_fix_is_a_sample_without_position_and_bad_reports_are_counted_not_raised():
    d = GpsdDecoder()
    [nofix] = d.feed(_line({"class": "TPV", "mode": 1}), 1.0)
    assert nofix.fix_type == 1 and math.isnan(nofix.lat_deg)
    bad = [b"{not json\n", b"[1, 2]\n", _line({"class": "TPV"}), _line({"class": "TPV", "mode": "3"}),
           _line({"class": "TPV", "mode": 3, "lat": 91.0, "lon": 0.0}),
           _line({"class": "TPV", "mode": 3, "lat": "1.0", "lon": 0.0}), b"\xff\xfe\n"]
    assert d.feed(b"".join(bad), 2.0) == []
    assert d.errors == len(bad)
    # Other classes are read and ignored; a report split across reads is joined.
    line = _line({"class": "TPV", "mode": 3, "lat": 1.0, "lon": 2.0, "altMSL": 3.0})
    assert d.feed(_line({"class": "DEVICE"}) + line[:10], 3.0) == []
    [s] = d.feed(line[10:], 3.5)
    assert (s.lat_deg, s.t_s) == (1.0, 3.5) and d.errors == len(bad)


def test_the_loss_rule_on_an_explicit_clock():
    watch = FixWatch(1.5)
    assert watch.reason(0.0) == "no fix yet"
    watch.seen(10.0, 1)  # a sample without a fix is no fix
    assert watch.reason(10.0) == "no fix yet"
    watch.seen(10.0, 3)
    watch.seen(9.0, 3)  # one that arrived out of order does not age the last fix
    watch.seen(11.0, 1)
    assert watch.last_fix_s == 10.0
    # Healthy up to the bound, lost from the first instant after it.
    assert watch.reason(11.5) == ""
    assert watch.reason(11.5 + 1e-9) == "no fix for 1.5 s (bound 1.5 s)"
    watch.seen(12.0, 2)  # a 2-D fix counts
    assert watch.reason(13.5) == "" and watch.reason(14.0) == "no fix for 2.0 s (bound 1.5 s)"


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory):
    log = flight_nmea_log(duration_s=30.0, noise="gnss-module", seed=3)
    path = tmp_path_factory.mktemp("gpsfake") / "flight.nmea"
    path.write_text(log.text)
    return log, path


def _gpsfake(port: int, path) -> subprocess.Popen:
    gpsfake = shutil.which("gpsfake")
    assert gpsfake, "gpsfake missing: install the Debian packages gpsd and gpsd-clients (make toolchain)"
    # -1: the log once; gpsd stays up (silent) after it until gpsfake is stopped.
    return subprocess.Popen([gpsfake, "-1", "-q", "-P", str(port), "-c", str(CYCLE_S), "-W", "120", str(path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _samples_until_utc(source, utc_s: float, timeout_s: float) -> list:
    """Poll ``source`` until it delivered a sample of the epoch at ``utc_s`` [s, UNIX]; every sample polled."""
    deadline = time.monotonic() + timeout_s
    samples = []
    while not any(s.time_utc_s >= utc_s - 0.005 for s in samples):  # a NaN time compares False
        assert time.monotonic() < deadline, f"gpsd never reported the epoch at {utc_s} in {timeout_s} s"
        samples += source.poll(source.clock())
        time.sleep(0.02)
    return samples


@pytest.mark.e2e
def test_gpsd_through_gpsfake_positions_loss_and_recovery(flight_log):
    log, path = flight_log
    port = free_tcp_port()
    clock = SteppedClock(100.0)
    source = GpsdSource(port=port, clock=clock, backoff=Backoff(0.1, 0.5))
    bound_s = source.loss_timeout_s
    source.start()
    fakes = []
    try:
        # No gpsd yet: absent, with the reason, and nothing delivered.
        status, samples = wait_status(source, lambda s: "refused" in s.reason, 30.0, clock)
        assert not status.present and not status.healthy and samples == []

        fakes.append(_gpsfake(port, path))
        status, samples = wait_status(source, lambda s: s.healthy, 30.0, clock)
        # Collect until gpsd has reported the log's last epoch; then the stream is silent.
        samples += _samples_until_utc(source, log.utc[-1].timestamp(), 120.0)
        fixes = [s for s in samples if s.fix_type >= 2]
        assert {s.t_s for s in fixes} == {clock.t_s}  # stamped on arrival, on the source's clock
        # The loss is reported by the first status after the bound, and not before.
        assert source.status(clock.t_s + bound_s).healthy
        status = source.status(clock.t_s + bound_s + 0.01)
        assert not status.healthy and status.present
        assert status.reason == f"gpsd: no fix for 1.5 s (bound {bound_s:g} s)"

        # Every fix matches the log's epoch of the same UTC, within the projection's rounding.
        projection = make_projection("local", THESIS_HOME)
        epochs = {round(u.timestamp(), 2): i for i, u in enumerate(log.utc)}
        matched = 0
        timed = [s for s in fixes if s.fix_type == 3 and not math.isnan(s.time_utc_s)]
        first_utc_s = timed[0].time_utc_s
        for fix in timed:  # gpsd may report a fix before it has the epoch's time: those are left out
            i = epochs[round(fix.time_utc_s, 2)]
            expected = log.samples[i]
            first_epoch = fix.time_utc_s == first_utc_s
            if math.isnan(fix.alt_amsl_m):  # in gpsd's first epoch, a TPV may come before the epoch's GGA
                assert first_epoch, fix
                fix = dataclasses.replace(fix, alt_amsl_m=expected.alt_amsl_m)
            e1, n1, _ = projection.to_local(fix.lat_deg, fix.lon_deg, fix.alt_amsl_m)
            e0, n0, _ = projection.to_local(expected.lat_deg, expected.lon_deg, expected.alt_amsl_m)
            assert math.hypot(e1 - e0, n1 - n0) < PROJECTION_TOLERANCE_M
            assert fix.alt_amsl_m == pytest.approx(expected.alt_amsl_m, abs=0.002)
            if not first_epoch:  # the first epoch's TPVs came before gpsd's first SKY and GST
                # gpsd counts the satellites GSA lists as used, which has room for 12.
                assert fix.satellites == min(expected.satellites, 12)
                # The accuracy is the receiver's GST (this epoch's or the one before), 1 cm per axis.
                near = [horizontal_accuracy_m(*(round(log.samples[j].h_acc_m / math.sqrt(2.0), 2),) * 2)
                        for j in (i - 1, i) if j >= 0]
                assert min(abs(fix.h_acc_m - h) for h in near) < 1e-6
                assert fix.v_acc_m == pytest.approx(min(abs(log.samples[j].v_acc_m - fix.v_acc_m) for j in (i - 1, i))
                                                    + fix.v_acc_m, abs=0.006)
            matched += 1
        # gpsd identifies the device on its first sentences: a few epochs may go before it reports.
        assert matched >= len(log.samples) - 6
        assert status.errors == 0, source.decoder.last_refused  # what gpsd sent that was refused

        # gpsd goes away: absent; a new gpsd on the same port: back by itself.
        stop_process(fakes.pop(), 5.0)
        status, _ = wait_status(source, lambda s: not s.present, 30.0, clock)
        assert not status.healthy
        clock.t_s += 10.0  # healthy again only by a new fix
        fakes.append(_gpsfake(port, path))
        status, samples = wait_status(source, lambda s: s.healthy, 30.0, clock)
        assert status.present and status.reason == "" and source.connections == 2
        assert any(s.fix_type >= 2 for s in samples)
    finally:
        source.close()
        for fake in fakes:
            stop_process(fake, 5.0)
