"""Fuzzing the endpoint: random bytes and random well-formed messages of every common.xml type (hypothesis).

One daemon serves the whole module: the properties throw traffic at a udpin
link and check after each batch that the vehicle still answers; the last test
flies a mission on the same daemon.  The GCS failsafe is off, since random
HEARTBEATs of type GCS would arm its clock while lockstep runs ahead.
"""

from __future__ import annotations

import os
import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fcd.mavlink.mission_protocol import ITEM_RETRY_S
from mavlink_helpers import VehicleProcess, free_udp_port, mavutil

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common  # noqa: E402

pytestmark = pytest.mark.e2e

M = mavutil.mavlink
#: How long a reply may take [s]: only a hung daemon takes that long.
REPLY_S = 30.0
_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
           "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
           "uint64_t": (0, 2**64 - 1)}
#: Every common.xml message the dialect can build (ids from the common dialect).
COMMON = sorted(common.mavlink_map)


def _field(kind: str, length: int, name: str):
    if kind == "char":
        return st.binary(max_size=length)
    if kind in ("float", "double"):
        value = st.floats(width=32 if kind == "float" else 64, allow_nan=True, allow_infinity=True)
    elif name == "target_system":
        value = st.sampled_from([0, 1, 1, 1, 42])  # mostly for us, so that the servers see them
    elif name == "target_component":
        value = st.sampled_from([0, 1, 1, 190])
    else:
        lo, hi = _RANGES[kind]
        value = st.integers(lo, hi)
    return st.lists(value, min_size=length, max_size=length) if length else value


@st.composite
def messages(draw):
    cls = M.mavlink_map[draw(st.sampled_from(COMMON))]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    values = [draw(_field(kind, lengths[name], name)) for name, kind in zip(cls.fieldnames, cls.fieldtypes)]
    return cls(*values)


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    state = tmp_path_factory.mktemp("fuzz")
    port = free_udp_port()
    with VehicleProcess(state, extra_links=[f"udpin:127.0.0.1:{port}"], params={"FS_GCS_ENABLE": 0}) as v:
        v.fuzz_port = port
        v.fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            yield v
        finally:
            v.fuzz.close()


def _still_answers(vehicle) -> bool:
    """The daemon is running and still accepts a command (REQUEST_MESSAGE for AUTOPILOT_VERSION)."""
    return vehicle.process.poll() is None and \
        vehicle.command(M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(chunks=st.lists(st.binary(min_size=1, max_size=300), min_size=20, max_size=80))
def test_random_bytes_are_dropped(vehicle, chunks):
    for chunk in chunks:
        vehicle.fuzz.sendto(b"\xfd" + chunk if chunk[0] & 1 else chunk, ("127.0.0.1", vehicle.fuzz_port))
    assert _still_answers(vehicle), "the daemon died or stopped answering:\n" + vehicle.log_tail()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow, HealthCheck.data_too_large])
@given(batch=st.lists(messages(), min_size=10, max_size=40))
def test_random_well_formed_messages_never_crash_it(vehicle, batch):
    mav = M.MAVLink(None, srcSystem=250, srcComponent=190)
    for message in batch:
        try:
            packet = message.pack(mav)
        except Exception:  # a value the message cannot carry: not a frame anyone could send
            continue
        vehicle.fuzz.sendto(packet, ("127.0.0.1", vehicle.fuzz_port))
    assert _still_answers(vehicle), "the daemon died or stopped answering:\n" + vehicle.log_tail()


def _fuzz_handled(vehicle, timeout_s: float = REPLY_S) -> None:
    """Wait until the daemon has taken in every datagram sent on the fuzz link so far.

    A link reads its socket in order: a command sent after the fuzz on the same socket is
    answered only once everything before it was routed.
    """
    fuzz = vehicle.fuzz
    fuzz.setblocking(False)
    try:
        while True:  # what the vehicle sent the fuzz's address so far: room for the answer
            fuzz.recv(65535)
    except BlockingIOError:
        pass
    marker = M.MAVLink(None, srcSystem=251, srcComponent=190)  # a system id the fuzz never used
    fuzz.sendto(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
                .pack(marker), ("127.0.0.1", vehicle.fuzz_port))
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    fuzz.settimeout(0.5)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            data = fuzz.recv(65535)
        except socket.timeout:
            continue
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "COMMAND_ACK" and m.target_system == 251:
                return
    raise AssertionError("the fuzz link's marker command was never answered:\n" + vehicle.log_tail())


def test_after_the_fuzz_it_still_flies_a_mission(vehicle):
    _fuzz_handled(vehicle)  # no fuzz datagram still queued can undo what follows
    # whatever the fuzz did (a mode, a motor test, a stray upload), take the vehicle back to the ground state
    vehicle.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    here = vehicle.recv("GLOBAL_POSITION_INT", timeout=REPLY_S)
    lat, lon = here.lat, here.lon
    items = [(0, 16, lat, lon, 0.0), (6, 22, 0, 0, 5.0), (6, 16, lat + 300, lon, 5.0), (6, 16, lat + 300, lon + 300, 5.0)]
    # A stray MISSION_COUNT of the fuzz from another system id holds the one upload at a time until it
    # times out (ITEM_RETRY_S x ITEM_RETRIES of silence): until then ours is DENIED, as it should be.
    deadline = time.monotonic() + REPLY_S
    while True:
        vehicle.drain()
        vehicle.mav.mission_count_send(1, 1, len(items), 0)
        while (m := vehicle.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], timeout=REPLY_S)).get_type() != "MISSION_ACK":
            frame, command, x, y, z = items[m.seq]
            vehicle.mav.mission_item_int_send(1, 1, m.seq, frame, command, 0, 1, 0, 0, 0, 0, x, y, z, 0)
        if m.type != M.MAV_MISSION_DENIED or time.monotonic() > deadline:
            break
        time.sleep(ITEM_RETRY_S)
    assert m.type == M.MAV_MISSION_ACCEPTED, m
    assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == 0
    vehicle.arm_when_ready()
    assert vehicle.command(M.MAV_CMD_MISSION_START, 1) == 0
    assert vehicle.recv("MISSION_ITEM_REACHED", lambda m: m.seq == 3, 120.0) is not None
    here = vehicle.recv("GLOBAL_POSITION_INT", timeout=REPLY_S)
    assert abs(here.lat - (lat + 300)) < 60 and abs(here.lon - (lon + 300)) < 60


def test_the_fuzz_found_no_failing_handler(vehicle):
    vehicle.stop()
    log = (vehicle.state_dir / "stderr.log").read_text()
    assert "handler errors 0" in log and "Traceback" not in log, log[-3000:]
