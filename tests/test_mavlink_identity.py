"""Honest identity: every MAV_CMD of the common and ardupilotmega dialects is answered, the unimplemented at once.

A sweep against ``fcd run --sitl --lockstep`` with pymavlink: each command as
COMMAND_LONG and as COMMAND_INT (pymavlink's enums do not say which are meant
for COMMAND_INT only, so every one goes both ways), all parameters 0, on a
disarmed vehicle on the ground.  The bound is in simulated time, read from
ATTITUDE's time_boot_ms (streamed every 20 ms, the bound's granularity); a
hang is caught by the wall-clock :data:`REPLY_S`.
"""

from __future__ import annotations

import time

import pytest

from fcd.mavlink.telemetry import CAPABILITIES
from mavlink_helpers import VehicleProcess, mavutil
from pymavlink.dialects.v20 import ardupilotmega

pytestmark = pytest.mark.e2e

M = mavutil.mavlink
#: How long a reply may take on the wall clock [s]: only a hang takes that long.
REPLY_S = 30.0
#: The issue's bound on an answer, in simulated time [ms], plus one ATTITUDE period of granularity.
ANSWER_BOUND_MS = 100 + 20
#: The commands fcd implements (fcd.mavlink.command_server); every other one must be UNSUPPORTED.
IMPLEMENTED = {M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
               M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_MISSION_START,
               M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_DO_REPOSITION,
               M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_CONDITION_YAW, M.MAV_CMD_DO_MOTOR_TEST,
               M.MAV_CMD_PREFLIGHT_CALIBRATION, M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
               M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL,
               M.MAV_CMD_DO_ORBIT, M.MAV_CMD_ACCELCAL_VEHICLE_POS, M.MAV_CMD_DO_START_MAG_CAL,
               M.MAV_CMD_DO_ACCEPT_MAG_CAL, M.MAV_CMD_DO_CANCEL_MAG_CAL,
               M.MAV_CMD_DO_FENCE_ENABLE}


def _every_command() -> list[int]:
    return sorted(number for number, entry in ardupilotmega.enums["MAV_CMD"].items()
                  if not entry.name.endswith("ENUM_END"))


def _answer(vehicle, command: int, clock: list[int]):
    """Wait for ``command``'s COMMAND_ACK; ``clock`` holds the latest ATTITUDE time_boot_ms seen [ms]."""
    deadline = time.monotonic() + REPLY_S
    while time.monotonic() < deadline:
        m = vehicle.client.recv_match(type=["ATTITUDE", "COMMAND_ACK"], blocking=True, timeout=0.5)
        if m is None:
            continue
        if m.get_type() == "ATTITUDE":
            clock[0] = max(clock[0], m.time_boot_ms)
        elif m.command == command:
            return m
    return None


def test_every_command_is_answered_within_100_ms_of_simulated_time_the_unimplemented_unsupported(tmp_path):
    """The vehicle's clock paced at real time, as on a vehicle: in lockstep the plant runs several times faster
    than the I/O loop is scheduled, so a 20 ms stall of a loaded machine read as 200 ms of simulated time
    (NAV_TAKEOFF at 210 ms in one fresh-clone run), a delay no vehicle would see."""
    commands = _every_command()
    assert len(commands) > 150  # the whole of both dialects
    with VehicleProcess(tmp_path, params={"FS_GCS_ENABLE": 0}, pacing=()) as vehicle:
        assert vehicle.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20_000) == 0
        clock = [0]
        late, wrong, delays = {}, {}, {}
        for command in commands:
            for kind in ("COMMAND_LONG", "COMMAND_INT"):
                vehicle.drain()
                clock[0] = vehicle.recv("ATTITUDE", timeout=REPLY_S).time_boot_ms  # now, in simulated time
                sent_ms = clock[0]
                if kind == "COMMAND_LONG":
                    vehicle.mav.command_long_send(1, 1, command, 0, 0, 0, 0, 0, 0, 0, 0)
                else:
                    vehicle.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 0,
                                                 0, 0, 0, 0, 0, 0, 0)
                ack = _answer(vehicle, command, clock)
                assert ack is not None, f"{kind} {command} ({ardupilotmega.enums['MAV_CMD'][command].name}): no ACK"
                delays[(kind, command)] = clock[0] - sent_ms
                if clock[0] - sent_ms > ANSWER_BOUND_MS:
                    late[(kind, command)] = clock[0] - sent_ms
                if command not in IMPLEMENTED and ack.result != M.MAV_RESULT_UNSUPPORTED:
                    wrong[(kind, command)] = ack.result
        assert not wrong, wrong
        worst = max(delays.values())
        print(f"{len(delays)} commands answered, the slowest in {worst} ms of simulated time")
        assert not late, late


def test_autopilot_version_claims_exactly_what_is_implemented(tmp_path):
    claimed = {M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT, M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
               M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
               M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
               M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT, M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
               M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST, M.MAV_PROTOCOL_CAPABILITY_FTP,
               M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY}
    with VehicleProcess(tmp_path) as vehicle:
        assert vehicle.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        version = vehicle.recv("AUTOPILOT_VERSION", timeout=REPLY_S)
        assert version.capabilities == CAPABILITIES == sum(claimed)
        # What is claimed is there (fence and rally lists served: empty ones), what is not is really absent: a
        # list of every type refused, FTP writes refused, attitude targets ignored; FTP reads are served.
        for mission_type in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
            vehicle.mav.mission_request_list_send(1, 1, mission_type)
            assert vehicle.recv("MISSION_COUNT", lambda m: m.mission_type == mission_type, REPLY_S).count == 0
        vehicle.mav.mission_count_send(1, 1, 2, M.MAV_MISSION_TYPE_ALL)
        assert vehicle.recv("MISSION_ACK", lambda m: m.mission_type == M.MAV_MISSION_TYPE_ALL,
                            REPLY_S).type == M.MAV_MISSION_UNSUPPORTED
        vehicle.mav.file_transfer_protocol_send(0, 1, 1, bytes([0, 0, 0, 3, 0, 0, 0, 0]) + bytes(243))  # list /
        reply = vehicle.recv("FILE_TRANSFER_PROTOCOL", timeout=REPLY_S)
        assert reply is not None and reply.payload[3] == 128  # ACK
        vehicle.mav.file_transfer_protocol_send(0, 1, 1, bytes([1, 0, 0, 6, 1, 0, 0, 0, 0, 0, 0, 0]) + b"x"
                                                + bytes(238))  # create "x"
        reply = vehicle.recv("FILE_TRANSFER_PROTOCOL", timeout=REPLY_S)
        assert reply is not None and (reply.payload[3], reply.payload[12]) == (129, 9)  # NAK FileProtected
