"""The receiver's ground speed and course: from every GNSS source to GPS_RAW_INT.

A u-blox NAV-PVT carries gSpeed and headMot, an NMEA RMC its speed over ground
and true course, a gpsd TPV speed and track, MAVLink's GPS_INPUT vn and ve and
HIL_GPS vel and cog; the SITL receiver reports the plant's velocity with its
profile's noise.  GPS_RAW_INT carries them (vel, cog), as ArduPilot's does, so
that ground stations and pymavlink's log tools (mavflighttime.py) see how fast the
vehicle moves.
"""

from __future__ import annotations

import dataclasses
import json
import math
from datetime import timedelta

import pytest
from pyubx2 import GET, UBXMessage

from fcd.mavlink.dialect import mavlink
from fcd.mavlink.telemetry import gps_raw_int
from fcd.messages import GnssSample
from fcd.sensors.gnss.gpsd import GpsdDecoder
from fcd.sensors.gnss.nmea import NmeaDecoder
from fcd.sensors.gnss.ubx import UbxDecoder
from fcd.sensors.injection import InjectionDecoder
from sitl.sensors.nmea_log import DEFAULT_START_UTC, epoch_sentences

pytestmark = pytest.mark.unit

#: 3 m/s east, 4 m/s north: 5 m/s on a course of 36.87 deg.
EAST_MPS, NORTH_MPS = 3.0, 4.0
SPEED_MPS, COURSE_DEG = 5.0, math.degrees(math.atan2(3.0, 4.0))
FIX = GnssSample(0.0, 3.3752, -76.5335, 980.0, 1.5, 2.5, 3, 12)


def test_nmea_rmc_gives_the_ground_speed_and_course_of_the_next_gga():
    d = NmeaDecoder()
    text = "".join(epoch_sentences(FIX, DEFAULT_START_UTC, velocity_en_mps=(EAST_MPS, NORTH_MPS)))
    [s] = d.feed(text.encode(), 10.0)
    assert s.ground_speed_mps == pytest.approx(SPEED_MPS, abs=1e-3)  # three decimals of a knot
    assert s.course_deg == pytest.approx(COURSE_DEG, abs=0.01)
    later = "".join(epoch_sentences(FIX, DEFAULT_START_UTC + timedelta(seconds=5))).split("\r\n")
    gga = next(line for line in later if line.startswith("$GPGGA")) + "\r\n"
    [stale] = d.feed(gga.encode(), 15.0)  # the RMC is 5 s old: it no longer applies
    assert math.isnan(stale.ground_speed_mps) and math.isnan(stale.course_deg)


def test_ubx_nav_pvt_gives_gspeed_and_headmot():
    pvt = UBXMessage("NAV", "NAV-PVT", GET, year=2026, month=12, day=16, hour=8, min=0, second=0, nano=0,
                     validDate=1, validTime=1, fixType=3, gnssFixOk=1, numSV=12, lat=FIX.lat_deg, lon=FIX.lon_deg,
                     hMSL=980000, hAcc=1500, vAcc=2500, velN=4000, velE=3000, gSpeed=5000,
                     headMot=COURSE_DEG).serialize()
    [s] = UbxDecoder().feed(pvt, 1.0)
    assert (s.ground_speed_mps, s.course_deg) == (pytest.approx(SPEED_MPS), pytest.approx(COURSE_DEG, abs=1e-4))


def test_gpsd_tpv_gives_speed_and_track():
    report = {"class": "TPV", "mode": 3, "lat": 1.0, "lon": 2.0, "altMSL": 5.0, "eph": 2.0, "epv": 3.0,
              "speed": SPEED_MPS, "track": COURSE_DEG}
    [s] = GpsdDecoder().feed((json.dumps(report) + "\n").encode(), 1.0)
    assert (s.ground_speed_mps, s.course_deg) == (pytest.approx(SPEED_MPS), pytest.approx(COURSE_DEG))
    [unknown] = GpsdDecoder().feed((json.dumps({**report, "speed": None, "track": None}) + "\n").encode(), 1.0)
    assert math.isnan(unknown.ground_speed_mps) and math.isnan(unknown.course_deg)


def test_gps_input_and_hil_gps_give_the_velocity_unless_it_is_flagged_unknown():
    d = InjectionDecoder()
    gps_input = mavlink.MAVLink_gps_input_message(1, 0, 0, 3_600_000, 2450, 3, 33752000, -765335000, 980.5, 0.8, 1.2,
                                                  NORTH_MPS, EAST_MPS, 0.0, 0.1, 1.5, 2.5, 13)
    [s] = d.decode(gps_input, 1.0)
    assert (s.ground_speed_mps, s.course_deg) == (pytest.approx(SPEED_MPS), pytest.approx(COURSE_DEG))
    gps_input.ignore_flags = 8  # GPS_INPUT_IGNORE_FLAG_VEL_HORIZ
    [blind] = d.decode(gps_input, 2.0)
    assert math.isnan(blind.ground_speed_mps) and math.isnan(blind.course_deg)
    hil = mavlink.MAVLink_hil_gps_message(0, 3, 33752000, -765335000, 980250, 120, 65535, 500, 400, 300, 0,
                                          round(COURSE_DEG * 100), 11)
    [s] = d.decode(hil, 3.0)
    assert (s.ground_speed_mps, s.course_deg) == (pytest.approx(SPEED_MPS), pytest.approx(COURSE_DEG, abs=0.01))
    hil.vel, hil.cog = 65535, 65535
    [unknown] = d.decode(hil, 4.0)
    assert math.isnan(unknown.ground_speed_mps) and math.isnan(unknown.course_deg)


@pytest.mark.scenario
@pytest.mark.parametrize("noise, sigma_mps", [("ideal", 0.0), ("gnss-module", 0.1)])
def test_the_sitl_receiver_reports_the_plants_velocity_with_its_profiles_noise(noise, sigma_mps):
    from daemon_helpers import fly, ready_vehicle, truth_position

    core, hw = ready_vehicle(noise=noise)
    assert core.set_mode("guided").ok and core.arm().ok and core.takeoff(5.0).ok
    fly(core, hw, 8.0)
    start = truth_position(hw)
    assert core.go_to_local((start[0] + 30.0, start[1] + 40.0, start[2])).ok  # north-east, at WP_SPEED
    errors, last_fix_s = [], core.last.gnss.t_s  # only fixes taken from here on
    for _ in range(int(round(8.0 / core.period_s))):
        out = fly(core, hw, core.period_s)
        fix = out.gnss
        v = hw.simulation.plant.thesis_state()[[1, 3]]
        if fix is None or fix.t_s == last_fix_s:
            continue
        last_fix_s = fix.t_s
        if math.hypot(*v) > 0.5:  # a new fix, under way
            errors.append((fix.ground_speed_mps - math.hypot(*v),
                           (fix.course_deg - math.degrees(math.atan2(*v)) + 180.0) % 360.0 - 180.0))
    assert len(errors) >= 5
    speed = math.hypot(*hw.simulation.plant.thesis_state()[[1, 3]])
    assert speed > 0.8  # flying north-east at WP_SPEED
    # The fix is up to one period older than the truth it is compared with: 0.02 m/s, 1 deg.
    assert max(abs(e[0]) for e in errors) <= 4 * sigma_mps + 0.02
    assert max(abs(e[1]) for e in errors) <= math.degrees(4 * sigma_mps / speed) + 1.0


@pytest.mark.scenario
def test_gps_raw_int_carries_the_receivers_speed_and_course_or_says_unknown():
    from daemon_helpers import ready_vehicle

    core, _ = ready_vehicle()
    out = core.last
    moving = GnssSample(out.t_s, 3.3752, -76.5335, 980.0, 1.5, 2.5, 3, 12, ground_speed_mps=SPEED_MPS,
                        course_deg=COURSE_DEG)
    m = gps_raw_int(dataclasses.replace(out, gnss=moving), None, None)
    assert (m.vel, m.cog) == (500, round(COURSE_DEG * 100))
    unknown = GnssSample(out.t_s, 3.3752, -76.5335, 980.0, 1.5, 2.5, 3, 12)
    m = gps_raw_int(dataclasses.replace(out, gnss=unknown), None, None)
    assert (m.vel, m.cog) == (65535, 65535)
