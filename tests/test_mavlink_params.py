"""The parameter protocol: the wire table on its own, then a real daemon served to pymavlink."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from fcd.mavlink.params_protocol import ParamRefusal, ParamTable, ParamType, float32
from fcd.parameter_table import vehicle_parameters, vehicle_table
from mavlink_helpers import VehicleProcess, mavutil

pytestmark = pytest.mark.unit

#: How long a reply may take [s]: only a hung daemon takes that long.
REPLY_S = 30.0
TOOL_NAMES = ("FRAME_CLASS", "FRAME_TYPE", "PILOT_TKOFF_ALT", "WPNAV_SPEED", "RTL_ALT", "FS_GCS_ENABLE",
              "FS_GCS_TIMEOUT", "SYSID_THISMAV")


@pytest.fixture(scope="module")
def wire():
    return ParamTable(vehicle_table(), system_id=7)


def test_indices_are_stable_unique_and_names_fit_sixteen_characters(wire):
    again = ParamTable(vehicle_table(), system_id=7)
    assert [e.name for e in wire.entries] == [e.name for e in again.entries]
    names = [e.name for e in wire.entries]
    assert len(set(names)) == len(names) == len(wire)
    assert all(0 < len(n) <= 16 for n in names)
    for i, name in enumerate(names):
        assert wire.index_of(name) == i


def test_the_names_ground_tools_read_are_present_in_their_units(wire):
    values = vehicle_parameters().values()
    shown = {v.name: v for v in wire.values(values)}
    assert set(TOOL_NAMES) <= set(shown)
    assert shown["FRAME_CLASS"].value == 1.0  # a quadrotor: QGroundControl shows a configured frame
    assert shown["FRAME_TYPE"].value == 1.0  # ArduCopter's X
    assert shown["RTL_ALT"].value == values["RTL_ALT"] * 100  # cm
    assert shown["WPNAV_SPEED"].value == pytest.approx(values["WP_SPEED"] * 100)  # cm/s
    assert shown["PILOT_TKOFF_ALT"].value == values["TKOFF_ALT"] * 100
    assert shown["SYSID_THISMAV"].value == 7.0
    assert shown["FS_GCS_TIMEOUT"].value == values["FS_GCS_TIMEOUT"]


def test_integers_travel_as_the_float_of_their_value_with_an_integer_type(wire):
    values = vehicle_parameters().values()
    for value in wire.values(values):
        entry = wire.entries[value.index]
        if entry.internal is not None and vehicle_table()[entry.internal].kind is int:
            assert value.param_type in (ParamType.INT8, ParamType.INT16, ParamType.INT32)
            assert value.value.is_integer()
        elif entry.internal is not None:
            assert value.param_type == ParamType.REAL32
            assert value.value == float32(value.value)
    assert wire.value(wire.index_of("LOOP_RATE_HZ"), values).param_type == ParamType.INT16  # 50..400


def test_sets_decode_through_the_aliases(wire):
    assert wire.decode_set("WPNAV_SPEED", 250.0) == ("WP_SPEED", 2.5)
    assert wire.decode_set("RTL_ALT", 2000.0) == ("RTL_ALT", 20.0)
    assert wire.decode_set("WP_SPEED", float32(1.1)) == ("WP_SPEED", 1.1)
    assert wire.decode_set("FS_GCS_ENABLE", 5.0) == ("FS_GCS_ENABLE", 2)
    assert wire.decode_set("FS_GCS_ENABLE", 0.0) == ("FS_GCS_ENABLE", 0)
    assert wire.decode_set("ARMING_CHECK", 0.0) == ("ARMING_CHECK", 0)


@pytest.mark.parametrize("name, value, words", [
    ("NO_SUCH_PARAM", 1.0, "no such parameter"),
    ("FRAME_CLASS", 2.0, "read-only"),
    ("SYSID_THISMAV", 3.0, "links.sysid"),
    ("FRAME_TYPE", 0.0, "vehicle.frame"),
    ("ARMING_CHECK", 0.5, "integer"),
    ("WP_SPEED", math.nan, "finite"),
    ("FS_GCS_ENABLE", 3.0, "one of 0, 1, 5"),
    ("RTL_ALT", 40000.0, "allowed 0..30000 cm"),
    ("WP_SPEED", 50.0, "allowed 0.1..20 m/s"),
])
def test_impossible_sets_are_refused_with_a_reason(wire, name, value, words):
    with pytest.raises(ParamRefusal, match=words):
        wire.decode_set(name, value)


# -- against the daemon ------------------------------------------------------------------------


def _names_in_a_fresh_process():
    # This process's table may hold names that tests declared (the registry's docstring example).
    script = ("from fcd.parameter_table import vehicle_table; from fcd.mavlink.params_protocol import ParamTable; "
              "print(' '.join(e.name for e in ParamTable(vehicle_table()).entries))")
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True).stdout.split()


def _download(vehicle, silence_s=3.0, rounds=5):
    """A full download as QGroundControl does it: the list, then re-requests of missing indices after silence."""
    vehicle.mav.param_request_list_send(1, 1)
    seen, count = {}, None
    for _ in range(rounds):
        while count is None or len(seen) < count:
            m = vehicle.recv("PARAM_VALUE", timeout=silence_s)
            if m is None:
                break
            count = m.param_count
            seen[m.param_index] = m
        if count is not None and len(seen) == count:
            return seen
        for index in sorted(set(range(count or 0)) - set(seen)):  # UDP may lose a few
            vehicle.mav.param_request_read_send(1, 1, b"", index)
    raise AssertionError(f"parameter download stalled at {len(seen)} of {count}")


def _read(vehicle, name=None, index=-1, timeout_s=REPLY_S):
    vehicle.mav.param_request_read_send(1, 1, (name or "").encode(), index)
    return vehicle.recv("PARAM_VALUE", lambda m: name is None or m.param_id == name, timeout_s)


def _set(vehicle, name, value, kind=mavutil.mavlink.MAV_PARAM_TYPE_REAL32, texts=None):
    """PARAM_SET; returns the echo, and puts the STATUSTEXTs heard meanwhile into ``texts``."""
    vehicle.mav.param_set_send(1, 1, name.encode(), value, kind)
    texts = [] if texts is None else texts

    def echo(m):
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
            return False
        return m.param_id == name

    return vehicle.recv(["PARAM_VALUE", "STATUSTEXT"], echo, REPLY_S)


@pytest.mark.e2e
def test_a_ground_station_lists_reads_and_sets_parameters(tmp_path):
    with VehicleProcess(tmp_path) as vehicle:
        listed = _download(vehicle)
        names = _names_in_a_fresh_process()
        assert sorted(listed) == list(range(len(names)))
        assert [listed[i].param_id for i in range(len(names))] == names
        assert _download(vehicle).keys() == listed.keys()  # the same set, the same indices, again

        by_index = _read(vehicle, index=names.index("WPNAV_SPEED"))
        assert by_index.param_id == "WPNAV_SPEED" and by_index.param_index == names.index("WPNAV_SPEED")
        by_name = _read(vehicle, "FRAME_CLASS")
        assert by_name.param_value == 1.0 and by_name.param_type == mavutil.mavlink.MAV_PARAM_TYPE_INT8

        echo = _set(vehicle, "WPNAV_SPEED", 250.0)
        assert echo.param_value == 250.0
        assert _read(vehicle, "WP_SPEED").param_value == 2.5
        echo = _set(vehicle, "ARMING_CHECK", 0.0, mavutil.mavlink.MAV_PARAM_TYPE_INT8)
        assert echo.param_value == 0.0 and echo.param_type == mavutil.mavlink.MAV_PARAM_TYPE_INT8

        texts = []
        echo = _set(vehicle, "RTL_ALT", 1e6, texts=texts)  # 10 km: out of range
        assert echo.param_value == 1500.0  # the old value
        assert any("RTL_ALT" in text and "0..30000 cm" in text for text in texts), texts
        echo = _set(vehicle, "FRAME_CLASS", 2.0, texts=texts)
        assert echo.param_value == 1.0 and "this vehicle is a quadrotor" in "".join(texts)
        assert _read(vehicle, "NO_SUCH_PARAM", timeout_s=5.0) is None

    stored = json.loads((tmp_path / "params.json").read_text())
    assert "WP_SPEED" in json.dumps(stored) and "ARMING_CHECK" in json.dumps(stored)
    with VehicleProcess(tmp_path) as vehicle:  # kept across a restart
        assert _read(vehicle, "WPNAV_SPEED").param_value == 250.0


@pytest.mark.e2e
def test_mavlink_ftp_opens_the_parameter_file_at_once(tmp_path):
    with VehicleProcess(tmp_path) as vehicle:
        # OpenFileRO "@PARAM/param.pck", as MAVProxy asks first (tests/test_ftp.py reads it through)
        path = b"@PARAM/param.pck"
        payload = (5).to_bytes(2, "little") + bytes([0, 4, len(path), 0, 0, 0]) + bytes(4) + path
        vehicle.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
        reply = vehicle.recv("FILE_TRANSFER_PROTOCOL", timeout=REPLY_S)
        assert reply is not None
        data = bytes(reply.payload)
        assert int.from_bytes(data[0:2], "little") == 6  # seq + 1
        assert data[3] == 128 and data[4] == 4 and data[5] == 4  # ACK of OpenFileRO, 4 bytes
        assert int.from_bytes(data[12:16], "little") > 6  # the file's size: more than its header


@pytest.mark.e2e
def test_every_declaring_module_is_in_the_table_whoever_imports_first():
    """The wire table must not depend on which modules a process happened to import."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parent.parent
    modules = sorted(str(p.relative_to(root).with_suffix("")).replace("/", ".") for p in (root / "fcd").rglob("*.py")
                     if "\ndeclare(" in p.read_text() or "\n    declare(" in p.read_text())
    script = ("from fcd.parameter_table import vehicle_table; from fcd.params.registry import declared; "
              "a = sorted(vehicle_table()); import importlib; "
              f"[importlib.import_module(m) for m in {modules!r}]; b = sorted(declared()); print(a == b)")
    assert subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True).stdout.strip() == "True"
