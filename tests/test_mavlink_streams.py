"""Streams, requests and commands: the pure schedule, then QGroundControl's connect sequence and a flight."""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import time

import pytest

from fcd.mavlink.streams import DEFAULT_RATES_HZ, MESSAGE_IDS, STREAM_GROUPS, StreamSchedule
from fcd.mavlink.dialect import mavlink
from fcd.mavlink.telemetry import CAPABILITIES, flight_sw_version
from mavlink_helpers import VehicleProcess, free_udp_port, mavutil

pytestmark = pytest.mark.e2e

M = mavutil.mavlink


@pytest.mark.unit
def test_the_schedule_keeps_default_rates_and_obeys_requests():
    s = StreamSchedule()
    assert s.interval_us(MESSAGE_IDS["ATTITUDE"]) == 100_000
    assert s.set_interval(MESSAGE_IDS["ATTITUDE"], 250_000) and s.interval_us(30) == 250_000
    assert s.set_interval(30, -1) and s.interval_us(30) == -1 and not s.due("ATTITUDE", 1.0)
    assert s.set_interval(30, 0) and s.interval_us(30) == 100_000
    assert s.set_interval(30, 1) and s.interval_us(30) == 20_000  # capped at the loop's 50 Hz
    assert not s.set_interval(9999, 1000) and not s.set_interval(math.nan, 1000)
    assert s.set_group(2, 5.0, True)
    for name in STREAM_GROUPS[2]:
        assert s.interval_s[name] == pytest.approx(0.2)
    assert s.set_group(10, 4.0, False) and math.isinf(s.interval_s["ATTITUDE"])
    assert not s.set_group(99, 1.0, True)


@pytest.mark.unit
def test_a_stream_is_sent_at_its_rate_by_a_50_hz_loop():
    """The schedule on given times, no clock: 10 Hz from a 50 Hz loop is one send every fifth tick."""
    s = StreamSchedule()
    sent = [i for i in range(500) if s.due("ATTITUDE", i * 0.02)]  # 10 s
    assert len(sent) == 100 and set(b - a for a, b in zip(sent, sent[1:])) == {5}


@pytest.mark.unit
def test_capabilities_are_honest():
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_FTP,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY):
        assert CAPABILITIES & bit
    for bit in (M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                M.MAV_PROTOCOL_CAPABILITY_TERRAIN, M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET):
        assert not CAPABILITIES & bit
    assert flight_sw_version("1.2.3") == 0x010203FF


# -- against the daemon ------------------------------------------------------------------------


#: How long an answer is waited for [s]: only a hang takes this long, a loaded machine does not.
ANSWER_S = 30.0
#: How long something that must not come is watched for [s] (a slow machine can only make this check weaker).
SILENCE_S = 1.5


def _ack(vehicle, command, *params):
    """COMMAND_LONG; the COMMAND_ACK (checked to be addressed to us, from the autopilot).

    Everything the vehicle sent before the ACK is read past: after this, what arrives was sent after the
    command was handled, which makes an ACKed command the barrier for a request that has no ACK.
    """
    params = list(params) + [0.0] * (7 - len(params))
    vehicle.mav.command_long_send(1, 1, command, 0, *params)
    ack = vehicle.recv("COMMAND_ACK", lambda m: m.command == command, ANSWER_S)
    assert ack is not None, f"no ack for {command}"
    assert (ack.target_system, ack.target_component) == (255, 0)
    assert (ack.get_srcSystem(), ack.get_srcComponent()) == (1, 1)
    return ack.result


def test_qgroundcontrols_connect_sequence_and_the_streams(tmp_path):
    with VehicleProcess(tmp_path) as vehicle:
        assert _ack(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
        version = vehicle.recv("AUTOPILOT_VERSION", timeout=ANSWER_S)
        assert version.capabilities == CAPABILITIES and version.flight_sw_version & 0xFF == 255
        assert _ack(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 435) == M.MAV_RESULT_UNSUPPORTED  # AVAILABLE_MODES
        assert _ack(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 395) == M.MAV_RESULT_UNSUPPORTED  # COMPONENT_INFORMATION
        assert _ack(vehicle, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == M.MAV_RESULT_ACCEPTED
        assert vehicle.recv("AUTOPILOT_VERSION", timeout=ANSWER_S) is not None
        assert _ack(vehicle, M.MAV_CMD_GET_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
        home = vehicle.recv("HOME_POSITION", timeout=ANSWER_S)
        assert home is not None and home.latitude != 0
        assert _ack(vehicle, 31999) == M.MAV_RESULT_UNSUPPORTED

        # every default stream comes unasked (their rates: the schedule's tests above, on given times), but
        # FENCE_STATUS, which goes only while the fence is enabled (FENCE_ENABLE 0 here), as ArduPilot's
        vehicle.drain()
        missing, deadline = set(DEFAULT_RATES_HZ) - {"FENCE_STATUS"}, time.monotonic() + ANSWER_S
        while missing and time.monotonic() < deadline:
            m = vehicle.client.recv_match(blocking=True, timeout=0.5)
            if m is not None:
                missing.discard(m.get_type())
        assert not missing, f"not streamed within {ANSWER_S} s: {sorted(missing)}"

        sys_status = vehicle.recv("SYS_STATUS", timeout=ANSWER_S)
        gps = M.MAV_SYS_STATUS_SENSOR_GPS
        assert sys_status.onboard_control_sensors_present & gps and sys_status.onboard_control_sensors_health & gps
        assert vehicle.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health
                            & M.MAV_SYS_STATUS_PREARM_CHECK, ANSWER_S) is not None
        assert vehicle.recv("EXTENDED_SYS_STATE", timeout=ANSWER_S).landed_state == M.MAV_LANDED_STATE_ON_GROUND

        # stop a stream, bring it back: after the ACK, no ATTITUDE (those sent before it were read past)
        assert _ack(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1) == M.MAV_RESULT_ACCEPTED
        assert vehicle.recv("ATTITUDE", timeout=SILENCE_S) is None
        assert _ack(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 0) == M.MAV_RESULT_ACCEPTED
        assert vehicle.recv("ATTITUDE", timeout=ANSWER_S) is not None
        assert _ack(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == M.MAV_RESULT_UNSUPPORTED
        # QGC's REQUEST_DATA_STREAM has no answer: an ACKed command after it is the barrier (handled in order)
        vehicle.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 0, 0)
        assert _ack(vehicle, 31999) == M.MAV_RESULT_UNSUPPORTED
        assert vehicle.recv("ATTITUDE", timeout=SILENCE_S) is None
        vehicle.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 10, 1)
        assert vehicle.recv("ATTITUDE", timeout=ANSWER_S) is not None

        vehicle.mav.timesync_send(0, 123456789)
        sync = vehicle.recv("TIMESYNC", lambda m: m.ts1 == 123456789, ANSWER_S)
        assert sync is not None and sync.tc1 != 0


def test_commands_fly_the_vehicle_and_bad_input_is_refused(tmp_path):
    # In lockstep an armed vehicle left on the ground disarms after DISARM_DELAY simulated seconds, a second or two
    # of wall clock: at its longest, the take-off below still finds it armed on a loaded machine.  The motor test
    # at the end runs its longest, 30 simulated seconds, for the wall-clock stream to catch it.
    params = {"DISARM_DELAY": 127.0, "MOT_TEST_MAX_S": 30.0}
    with VehicleProcess(tmp_path, params=params) as vehicle:
        # for another system: not acted on, no answer
        vehicle.mav.command_long_send(42, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
        assert vehicle.recv("COMMAND_ACK", timeout=SILENCE_S) is None

        assert _ack(vehicle, M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED  # Guided
        vehicle.arm_when_ready()
        assert _ack(vehicle, M.MAV_CMD_DO_MOTOR_TEST, 1, 0, 20, 2) == M.MAV_RESULT_FAILED  # armed, as ArduCopter
        assert _ack(vehicle, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0) == M.MAV_RESULT_ACCEPTED  # TKOFF_ALT
        up = vehicle.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2000, 60.0)
        assert up is not None
        assert vehicle.recv("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR,
                            30.0) is not None
        assert _ack(vehicle, M.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0) == M.MAV_RESULT_ACCEPTED
        assert _ack(vehicle, M.MAV_CMD_DO_CHANGE_SPEED, 1, 99.0) == M.MAV_RESULT_DENIED
        assert _ack(vehicle, M.MAV_CMD_CONDITION_YAW, 90, 30, 1, 0) == M.MAV_RESULT_ACCEPTED
        assert vehicle.recv("VFR_HUD", lambda m: abs(m.heading - 90) <= 5, 60.0) is not None

        # up 2 m as QGC's "change altitude" does
        vehicle.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_OFFSET_NED, 0b110111111000,
                                                       0, 0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert vehicle.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4000, 60.0) is not None
        # reposition as MAVSDK's goto_location does (COMMAND_INT, relative altitude)
        here = vehicle.recv("GLOBAL_POSITION_INT", timeout=ANSWER_S)
        vehicle.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                     -1, 0, 0, math.nan, here.lat + 100, here.lon, 4.5)
        ack = vehicle.recv("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_REPOSITION, ANSWER_S)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert vehicle.recv("GLOBAL_POSITION_INT", lambda m: m.lat > here.lat + 80, 60.0) is not None
        vehicle.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111000111,
                                                        0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)  # velocity only
        assert vehicle.recv("STATUSTEXT", lambda m: "only position targets" in m.text, ANSWER_S) is not None

        assert _ack(vehicle, M.MAV_CMD_NAV_LOITER_UNLIM) == M.MAV_RESULT_ACCEPTED
        assert vehicle.recv("HEARTBEAT", lambda m: m.custom_mode == 5, ANSWER_S) is not None
        assert _ack(vehicle, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
        assert vehicle.recv("HEARTBEAT", lambda m: m.custom_mode == 6, ANSWER_S) is not None
        assert vehicle.recv("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 120.0)
        # lockstep runs the test's 30 simulated seconds faster than real time: watch the outputs at the loop's rate
        assert _ack(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, 36, 20_000) == M.MAV_RESULT_ACCEPTED
        assert _ack(vehicle, M.MAV_CMD_DO_MOTOR_TEST, 2, 0, 20, 30) == M.MAV_RESULT_ACCEPTED  # B: M4, rear-right
        assert vehicle.recv("SERVO_OUTPUT_RAW", lambda m: m.servo4_raw > 1050 and m.servo1_raw == 1000, ANSWER_S)


def test_garbage_and_broken_frames_are_dropped_and_the_vehicle_still_answers(tmp_path):
    tcp = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpin:127.0.0.1:{tcp}"]) as vehicle:
        good = mavutil.mavlink.MAVLink(None, srcSystem=255)
        ping = good.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(good)
        rng = __import__("random").Random(5)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(300):
                s.sendto(os.urandom(rng.randint(1, 280)), ("127.0.0.1", tcp))
                broken = bytearray(ping)
                broken[rng.randrange(len(broken))] ^= 0xFF  # a bad CRC, a wrong length, a wrong id...
                s.sendto(bytes(broken[:rng.randint(1, len(broken))]), ("127.0.0.1", tcp))
            s.sendto(ping, ("127.0.0.1", tcp))
        assert _ack(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
        assert vehicle.recv("HEARTBEAT", timeout=ANSWER_S) is not None


@pytest.mark.unit
def test_the_hosts_own_battery_is_a_second_instance(tmp_path):
    from fcd.mavlink.telemetry import host_battery

    assert host_battery(tmp_path / "none") is None
    (tmp_path / "AC").mkdir()
    (tmp_path / "AC" / "type").write_text("Mains\n")
    assert host_battery(tmp_path) is None
    battery = tmp_path / "BAT0"
    battery.mkdir()
    (battery / "type").write_text("Battery\n")
    (battery / "voltage_now").write_text("3987000\n")
    (battery / "capacity").write_text("76\n")
    message = host_battery(tmp_path)
    assert message.id == 1 and message.voltages[0] == 3987 and message.battery_remaining == 76


def test_a_replay_of_qgroundcontrols_connect_sequence(tmp_path):
    """QGC's InitialConnectStateMachine order, with a lossy link: every answer arrives or is re-requested."""
    with VehicleProcess(tmp_path) as vehicle:
        vehicle.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert _ack(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
        assert vehicle.recv("AUTOPILOT_VERSION", timeout=ANSWER_S).capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert _ack(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 435) == M.MAV_RESULT_UNSUPPORTED
        assert _ack(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 397) == M.MAV_RESULT_ACCEPTED  # COMPONENT_METADATA
        assert vehicle.recv("COMPONENT_METADATA", timeout=ANSWER_S).uri.startswith("mftp://")
        # parameters, dropping every seventh PARAM_VALUE as a bad radio would, then re-requesting by index
        vehicle.drain()
        vehicle.mav.param_request_list_send(1, 1)
        seen, count, received = {}, None, 0
        deadline = time.monotonic() + 120.0
        while count is None or len(seen) < count:
            assert time.monotonic() < deadline, f"{len(seen)} of {count} parameters"
            m = vehicle.recv("PARAM_VALUE", timeout=3.0)  # QGC's silence before it asks again
            if m is None and count is None:
                vehicle.mav.param_request_list_send(1, 1)
            elif m is None:
                for index in sorted(set(range(count)) - set(seen)):
                    vehicle.mav.param_request_read_send(1, 1, b"", index)
            if m is None:
                continue
            received += 1
            count = m.param_count
            if received % 7 and m.param_index not in seen:
                seen[m.param_index] = m.param_id
            elif received % 7 == 0 and received > count:
                seen[m.param_index] = m.param_id  # the re-requested ones are not dropped
        assert {"FRAME_CLASS", "FRAME_TYPE", "PILOT_TKOFF_ALT", "WPNAV_SPEED", "RTL_ALT", "SYSID_THISMAV"} \
            <= set(seen.values())
        vehicle.mav.mission_request_list_send(1, 1, 0)
        assert vehicle.recv("MISSION_COUNT", timeout=ANSWER_S).count == 1  # home only
        vehicle.mav.mission_request_int_send(1, 1, 0, 0)
        assert vehicle.recv("MISSION_ITEM_INT", timeout=ANSWER_S).seq == 0
        vehicle.mav.mission_ack_send(1, 1, 0, 0)
        for stream, rate in ((M.MAV_DATA_STREAM_EXTENDED_STATUS, 2), (M.MAV_DATA_STREAM_POSITION, 3),
                             (M.MAV_DATA_STREAM_EXTRA1, 10), (M.MAV_DATA_STREAM_EXTRA2, 10),
                             (M.MAV_DATA_STREAM_EXTRA3, 3)):
            vehicle.mav.request_data_stream_send(1, 1, stream, rate, 1)
        for kind in ("SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "BATTERY_STATUS"):
            assert vehicle.recv(kind, timeout=ANSWER_S) is not None, kind


def test_rc_override_is_pilot_input(tmp_path):
    """RC_CHANNELS_OVERRIDE channels 1..4 (roll, pitch, throttle, yaw) fly Altitude Hold, as a transmitter would."""
    # These sticks come at 20 Hz of wall clock, which lockstep would outrun: the vehicle runs at real time, the RC
    # timeout at its longest, so only a 10 s stall here is a lost pilot, and no failsafe may come (looked for in the
    # STATUSTEXTs).  The climb and the hold are judged in the vehicle's time (GLOBAL_POSITION_INT's), the sticks
    # sent for as long as that takes.
    params = {"FS_GCS_ENABLE": 0, "FS_RC_TIMEOUT": 10.0, "DISARM_DELAY": 127.0}
    with VehicleProcess(tmp_path, pacing=("--speedup", "1"), params=params) as vehicle:
        texts = []

        def sticks(throttle_us, until=lambda m: False, seconds=ANSWER_S):
            """Sticks at 20 Hz or more until a GLOBAL_POSITION_INT satisfies ``until`` (returned), None after
            ``seconds``."""
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                vehicle.mav.rc_channels_override_send(1, 1, 1500, 1500, throttle_us, 1500, 0, 0, 0, 0)
                m = vehicle.client.recv_match(type=["GLOBAL_POSITION_INT", "STATUSTEXT"], blocking=True, timeout=0.05)
                if m is not None and m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
                elif m is not None and until(m):
                    return m
            return None

        sticks(1000, seconds=0.3)
        assert _ack(vehicle, M.MAV_CMD_DO_SET_MODE, 1, 2) == M.MAV_RESULT_ACCEPTED  # Altitude Hold
        deadline = time.monotonic() + 60
        while _ack(vehicle, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) != M.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < deadline, "never ready to arm"
            sticks(1000, seconds=0.2)
        up = sticks(2000, lambda m: m.relative_alt > 1500)  # full throttle: climb at PILOT_CLIMB_MAX
        assert up is not None, "no climb to 1.5 m at full throttle"
        # mid stick: the climb brakes (how far it overshoots depends on how soon the stick arrives, in lockstep a
        # matter of the machine), then the altitude holds over 3 s of the vehicle's time
        settled = sticks(1500, lambda m: abs(m.vz) < 20)
        assert settled is not None and settled.relative_alt >= up.relative_alt - 300, (up, settled)
        held = sticks(1500, lambda m: m.time_boot_ms >= settled.time_boot_ms + 3000)
        assert held is not None and abs(held.relative_alt - settled.relative_alt) < 300, (settled, held)
        # closed: down at PILOT_CLIMB_MAX to the ground
        assert sticks(1000, lambda m: m.relative_alt < 300) is not None, "no descent at low throttle"
        assert vehicle.recv("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND,
                            ANSWER_S) is not None
        assert not [text for text in texts if "failsafe" in text], texts


@pytest.mark.scenario
def test_gps_raw_int_is_the_receivers_fix_not_the_estimate():
    from daemon_helpers import ready_vehicle
    from fcd.mavlink.telemetry import gps_raw_int

    core, _ = ready_vehicle(noise="thesis-phone")  # the receiver's error makes its fix differ from the estimate
    out, fix = core.last, core.last.gnss
    message = gps_raw_int(out, core.status(), core.projection)
    assert (message.lat, message.lon) == (round(fix.lat_deg * 1e7), round(fix.lon_deg * 1e7))
    assert message.alt == round(fix.alt_amsl_m * 1000) and message.satellites_visible == fix.satellites
    assert message.fix_type == fix.fix_type == 3 and message.eph == int(fix.h_acc_m * 100)
    stale = dataclasses.replace(out, t_s=fix.t_s + 10.0)
    assert gps_raw_int(stale, core.status(), core.projection).fix_type == mavlink.GPS_FIX_TYPE_NO_FIX
