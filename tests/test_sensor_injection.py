"""Sensors injected over MAVLink: the decoder on real pymavlink messages, and a pymavlink client
sending to the vehicle's endpoint over UDP."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest
from daemon_helpers import ready_vehicle
from mavlink_helpers import free_udp_port, mavutil

from fcd.daemon.runtime import Daemon, Pacing
from fcd.frames import quaternion_from_thesis_euler, thesis_euler_from_quaternion
from fcd.geodesy.projection import make_projection
from fcd.mavlink.dialect import mavlink
from fcd.mavlink.endpoint import VehicleEndpoint
from fcd.messages import AccelSample, BaroSample, GnssSample, GyroSample, MagSample, PositionSample
from fcd.models.rigid_body import rotation_body_to_world
from fcd.sensors.injection import GPS_UTC_LEAP_S, InjectionDecoder, InjectionSource, gnss_sample_from_position

pytestmark = pytest.mark.unit

NAN = float("nan")
ALL_FIELDS = 0x1FFF
ZERO21 = [0.0] * 21


def _hil_sensor(fields_updated=ALL_FIELDS, accel=(0.1, 0.2, -9.8)):
    return mavlink.MAVLink_hil_sensor_message(1, *accel, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 900.0, 0.0, 0.0, 20.0,
                                              fields_updated)


def _gps_input(ignore_flags=0, lat=33752000, fix_type=3):
    return mavlink.MAVLink_gps_input_message(1, 0, ignore_flags, 3_600_000, 2450, fix_type, lat, -765335000, 980.5,
                                             0.8, 1.2, 0.0, 0.0, 0.0, 0.1, 1.5, 2.5, 13)


def _mocap(q=(1.0, 0.0, 0.0, 0.0), covariance=None):
    return mavlink.MAVLink_att_pos_mocap_message(1, q, 1.0, 2.0, -3.0, covariance or [NAN] + [0.0] * 20)


def _vision(yaw=0.3):
    covariance = list(ZERO21)
    covariance[0], covariance[6], covariance[11] = 0.01, 0.04, 0.09
    return mavlink.MAVLink_vision_position_estimate_message(1, 4.0, 5.0, -1.0, 0.1, -0.2, yaw, covariance, 2)


def _forward_enu(quat_xyzw):
    """Where the body's forward axis points in ENU."""
    psi, theta, phi = thesis_euler_from_quaternion(quat_xyzw)
    r = np.array(rotation_body_to_world(-phi, theta, psi)).reshape(3, 3)
    return r @ np.array([1.0, 0.0, 0.0])


def test_hil_sensor_gives_flu_samples_for_the_fields_it_updated():
    d = InjectionDecoder()
    accel, gyro, mag, baro = d.decode(_hil_sensor(), 1.0)
    assert accel == AccelSample(1.0, (0.1, -0.2, 9.8))
    assert gyro == GyroSample(1.0, (0.01, -0.02, -0.03))
    assert mag.field_flu_ut == (pytest.approx(20.0), 0.0, pytest.approx(-40.0)) and isinstance(mag, MagSample)
    assert baro == BaroSample(1.0, pytest.approx(900.0))
    only = d.decode(_hil_sensor(fields_updated=0x7 | 0x200 | 0x18), 2.0)  # gyro x missing: no gyro sample
    assert [type(s) for s in only] == [AccelSample, BaroSample]
    assert d.decode(_hil_sensor(accel=(NAN, 0.0, -9.8)), 3.0) == []
    assert d.decode(_hil_sensor(fields_updated=0x3), 4.0) == []
    assert d.refusals == {"HIL_SENSOR: accel not finite": 1, "HIL_SENSOR: no complete field updated": 1}


def test_hil_gps_and_gps_input_give_fixes_honouring_ignore_flags():
    d = InjectionDecoder(uere_m=2.5)
    [hil] = d.decode(mavlink.MAVLink_hil_gps_message(0, 3, 33752000, -765335000, 980250, 120, 65535, 0, 0, 0, 0, 0,
                                                     11), 1.0)
    assert (hil.lat_deg, hil.lon_deg, hil.alt_amsl_m) == (pytest.approx(3.3752), pytest.approx(-76.5335), 980.25)
    assert hil.h_acc_m == pytest.approx(1.2 * 2.5) and math.isnan(hil.v_acc_m) and hil.satellites == 11
    [full] = d.decode(_gps_input(), 2.0)
    assert (full.alt_amsl_m, full.h_acc_m, full.v_acc_m, full.fix_type) == (980.5, 1.5, 2.5, 3)
    gps_s = (2450 * 7 * 86400 + 3600) - GPS_UTC_LEAP_S + 315964800  # GPS epoch 1980-01-06 in UNIX time
    assert full.time_utc_s == pytest.approx(gps_s)
    # ALT and HORIZONTAL_ACCURACY ignored: no altitude (a 2-D fix), HDOP x UERE instead.
    [partial] = d.decode(_gps_input(ignore_flags=1 | 64), 3.0)
    assert math.isnan(partial.alt_amsl_m) and partial.fix_type == 2 and partial.h_acc_m == pytest.approx(2.0)
    [blind] = d.decode(_gps_input(ignore_flags=2 | 64 | 4 | 128), 4.0)
    assert math.isnan(blind.h_acc_m) and math.isnan(blind.v_acc_m)
    [nofix] = d.decode(_gps_input(fix_type=1), 5.0)
    assert nofix.fix_type == 1 and math.isnan(nofix.lat_deg)
    assert d.decode(_gps_input(lat=950000000), 6.0) == []
    assert d.refusals == {"GPS_INPUT: position out of range": 1}


def test_mocap_and_vision_positions_in_enu_with_attitude_and_variance():
    d = InjectionDecoder()
    [mocap] = d.decode(_mocap(), 1.0)
    assert isinstance(mocap, PositionSample) and mocap.source == "mocap"
    assert mocap.position_enu_m == (2.0, 1.0, 3.0)  # north 1, east 2, down -3
    assert all(math.isnan(v) for v in mocap.position_variance_enu_m2)
    assert _forward_enu(mocap.quat_xyzw) == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)  # yaw 0: nose North
    [vision] = d.decode(_vision(), 2.0)
    assert vision.position_enu_m == (5.0, 4.0, 1.0) and vision.reset_counter == 2
    assert vision.position_variance_enu_m2 == pytest.approx((0.04, 0.01, 0.09))
    assert vision.quat_xyzw == pytest.approx(quaternion_from_thesis_euler(math.pi / 2 - 0.3, 0.2, -0.1))
    [east] = d.decode(_vision(yaw=math.pi / 2), 3.0)
    assert _forward_enu(east.quat_xyzw)[:2] == pytest.approx([math.cos(0.2), 0.0], abs=1e-9)  # nose East, pitched
    # A zero quaternion and an all-NaN position are refused; a zero covariance means "unknown".
    assert d.decode(_mocap(q=(0.0, 0.0, 0.0, 0.0)), 4.0) == []
    assert d.decode(mavlink.MAVLink_vision_position_estimate_message(1, NAN, 0, 0, 0, 0, 0, ZERO21, 0), 5.0) == []
    [unknown] = d.decode(_mocap(covariance=ZERO21), 6.0)
    assert all(math.isnan(v) for v in unknown.position_variance_enu_m2)
    assert d.refusals == {"ATT_POS_MOCAP: quaternion not unit": 1, "VISION_POSITION_ESTIMATE: position not finite": 1}
    projection = make_projection("local")
    fix = gnss_sample_from_position(vision, projection)
    assert projection.to_local(fix.lat_deg, fix.lon_deg, fix.alt_amsl_m) == pytest.approx((5.0, 4.0, 1.0), abs=1e-6)
    assert (fix.h_acc_m, fix.v_acc_m) == (pytest.approx(math.sqrt(0.05)), pytest.approx(0.3))


def test_the_source_reports_a_silent_kind():
    source = InjectionSource(loss_timeout_s=0.5, clock=lambda: 10.0)
    assert not source.status(10.0).present
    source.offer(_hil_sensor())
    source.offer(_gps_input())
    assert source.status(10.5).healthy
    status = source.status(10.6)
    assert status.present and not status.healthy and status.reason.startswith("mavlink-injection: no ")
    assert status.samples == 5 and len(source.poll(10.6)) == 5 and source.poll(10.6) == []


@pytest.mark.e2e
async def test_a_pymavlink_client_injects_through_the_vehicle_endpoint():
    core, hardware = ready_vehicle(settle_s=0.1)
    daemon = Daemon(core, hardware, Pacing(lockstep=True))
    # Stamped on a clock that stands still, and judged at that instant: a stall of this machine
    # between the sends and the status cannot age a kind past the loss bound.
    arrival_s = 100.0
    source = InjectionSource(clock=lambda: arrival_s)
    port = free_udp_port()
    endpoint = VehicleEndpoint(daemon, [f"udpin:127.0.0.1:{port}"], sensor_injection=source)
    runner = asyncio.ensure_future(endpoint.run())
    client = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=200, source_component=1)
    try:
        while not endpoint.links:
            await asyncio.sleep(0.01)
        mav = client.mav
        mav.hil_sensor_send(1, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 900.0, 0.0, 0.0, 20.0, ALL_FIELDS)
        mav.hil_gps_send(0, 3, 33752000, -765335000, 980250, 120, 65535, 0, 0, 0, 0, 0, 11)
        mav.gps_input_send(1, 0, 1 | 64, 3_600_000, 2450, 3, 33752000, -765335000, 0.0, 0.8, 1.2, 0, 0, 0, 0, 0, 0, 9)
        mav.att_pos_mocap_send(1, (1.0, 0.0, 0.0, 0.0), 1.0, 2.0, -3.0, [NAN] + [0.0] * 20)
        mav.vision_position_estimate_send(1, 4.0, 5.0, -1.0, 0.1, -0.2, 0.3, ZERO21, 0)
        mav.att_pos_mocap_send(1, (0.0, 0.0, 0.0, 0.0), 1.0, 2.0, -3.0)  # refused
        samples = []
        deadline = time.monotonic() + 30.0
        while len(samples) < 8 and time.monotonic() < deadline:
            samples += source.poll(arrival_s)
            await asyncio.sleep(0.01)
        kinds = [type(s) for s in samples]
        assert kinds == [AccelSample, GyroSample, MagSample, BaroSample, GnssSample, GnssSample, PositionSample,
                         PositionSample]
        assert samples[5].fix_type == 2 and math.isnan(samples[5].alt_amsl_m) and samples[5].satellites == 9
        assert samples[6].position_enu_m == (2.0, 1.0, 3.0) and samples[7].source == "vision"
        deadline = time.monotonic() + 30.0  # the refused message was sent last
        while not source.decoder.errors and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        status = source.status(arrival_s)
        assert status.healthy and status.errors == 1 and status.samples == 8
        assert not source.status(arrival_s + source.loss_timeout_s + 0.01).healthy
        assert source.decoder.refusals == {"ATT_POS_MOCAP: quaternion not unit": 1}
        assert endpoint.handler_errors == 0
    finally:
        runner.cancel()
        await asyncio.gather(runner, return_exceptions=True)
        client.close()
