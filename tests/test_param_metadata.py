"""Parameter documentation where ground stations look (issue 17, item 6).

``fcd params-metadata`` writes ArduPilot's ``apm.pdef.json`` layout as its generator does;
the vehicle serves MAVLink's component metadata (COMPONENT_METADATA, then the general and
the parameter files over MAVLink FTP), which MAVSDK's component_metadata plugin fetches
from ``fcd run --sitl`` and which has the shape QGroundControl's CompInfoParam reads.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys

import pytest

from fcd.errors import ParameterError
from fcd.mavlink.dialect import ComponentMetadataMessage
from fcd.mavlink.ftp_protocol import crc32
from fcd.mavlink.param_metadata import GENERAL_URI, component_files, component_parameters, pdef_json
from fcd.mavlink.params_protocol import ParamRefusal, ParamTable
from fcd.parameter_table import vehicle_parameters, vehicle_table
from fcd.params.registry import Parameter, declare, declared
from mavlink_helpers import VehicleProcess, free_udp_port, mavsdk_autopilot, mavutil

pytestmark = pytest.mark.unit

M = mavutil.mavlink
#: The fields ArduPilot's generator writes from a parameter's @ tags (Tools/autotest/param_metadata).
PDEF_FIELDS = {"DisplayName", "Description", "User", "Units", "Range", "Increment", "Values", "Bitmask",
               "RebootRequired", "ReadOnly", "Volatile", "Calibration"}
#: component_metadata/parameter.schema.json: a parameter's properties (additionalProperties false) and types.
COMPONENT_FIELDS = {"name": str, "type": str, "shortDesc": str, "longDesc": str, "units": str, "default": float,
                    "decimalPlaces": int, "min": float, "max": float, "increment": float, "rebootRequired": bool,
                    "group": str, "category": str, "volatile": bool, "values": list, "bitmask": list}
COMPONENT_TYPES = {"Uint8", "Int8", "Uint16", "Int16", "Uint32", "Int32", "Float"}


def _vehicle_table() -> ParamTable:
    """The vehicle's wire table: without the examples the registry's doctests declare in a test process."""
    return ParamTable({name: p for name, p in vehicle_table().items() if not name.startswith("DOC_")})


@pytest.fixture(scope="module")
def wire():
    return _vehicle_table()


def test_pdef_is_laid_out_as_ardupilots_generator_writes_it(wire):
    pdef = pdef_json(wire)
    assert set(pdef) == {"json", "fcd"} and pdef["json"] == {"version": 0}
    group = pdef["fcd"]
    assert list(group) == [e.name for e in wire.entries]
    for name, fields in group.items():
        assert set(fields) <= PDEF_FIELDS, name
        assert {"DisplayName", "Description", "User"} <= set(fields), name
        assert fields["User"] in ("Standard", "Advanced") and fields["DisplayName"] != name, name
        for key, value in fields.items():  # the generator copies every value as text
            if key in ("Range", "Values", "Bitmask"):
                assert all(isinstance(k, str) and isinstance(v, str) for k, v in value.items()), name
            else:
                assert isinstance(value, str), (name, key)
        if "Range" in fields:
            assert set(fields["Range"]) == {"low", "high"}
            assert float(fields["Range"]["low"]) <= float(fields["Range"]["high"])
    # ArduCopter's names and units on the wire, values as the wire carries them
    assert group["WPNAV_SPEED"]["Units"] == "cm/s" and group["WPNAV_SPEED"]["Range"] == {"low": "10", "high": "2000"}
    assert group["FS_GCS_ENABLE"]["Values"] == {"0": "Off", "1": "RTL", "5": "Land"}
    assert group["FRAME_TYPE"]["Values"] == {"0": "Plus", "1": "X"} and group["FRAME_TYPE"]["ReadOnly"] == "True"
    assert group["LOOP_RATE_HZ"]["RebootRequired"] == "True" and group["VEH_MASS"]["User"] == "Advanced"
    assert group["SYSID_THISMAV"]["ReadOnly"] == "True"
    assert not any("Default" in fields for fields in group.values())  # ArduPilot documents none


def test_component_parameters_have_the_shape_qgroundcontrol_reads(wire):
    doc = component_parameters(wire)
    assert set(doc) == {"version", "parameters"} and doc["version"] == 1  # CompInfoParam takes version 1 only
    names = [p["name"] for p in doc["parameters"]]
    assert names == [e.name for e in wire.entries] and len(set(names)) == len(names)
    for p in doc["parameters"]:
        assert {"name", "type"} <= set(p) <= set(COMPONENT_FIELDS), p["name"]
        for key, value in p.items():
            kind = COMPONENT_FIELDS[key]
            assert isinstance(value, kind) or (kind is float and type(value) is int), (p["name"], key)
        assert p["type"] in COMPONENT_TYPES
        assert all(set(v) == {"value", "description"} for v in p.get("values", []))
        assert all(set(b) == {"index", "description"} for b in p.get("bitmask", []))
        if "min" in p:
            assert p["min"] <= p["default"] <= p["max"], p["name"]
    by_name = {p["name"]: p for p in doc["parameters"]}
    assert by_name["RTL_ALT"]["default"] == 1500.0 and by_name["RTL_ALT"]["units"] == "cm"
    assert by_name["FS_GCS_ENABLE"]["values"][-1] == {"value": 5, "description": "Land"}
    assert by_name["LOOP_RATE_HZ"]["rebootRequired"] is True and by_name["ANGLE_MAX"]["rebootRequired"] is False


def test_general_metadata_points_at_the_parameters_with_their_crc(wire):
    files = component_files(wire, "0.1.0")
    general = json.loads(files["general.json"])
    assert general["version"] == 1 and general["firmwareVersion"] == "0.1.0"
    [entry] = general["metadataTypes"]
    assert entry == {"type": 1, "uri": "mftp://@COMPONENT/parameter.json", "fileCrc": crc32(files["parameter.json"])}


def test_documented_values_and_bits_are_enforced():
    # (made directly, not declared: the table stays the vehicle's)
    action = Parameter("DOC_TEST_ACTION", int, 0, "", 0, 4, "Test.", values=((0, "Off"), (1, "RTL"), (4, "Brake")))
    kinds = Parameter("DOC_TEST_KINDS", int, 3, "", 0, 15, "Test bits.", bitmask=((0, "Altitude"), (1, "Circle")))
    assert action.check(4) == 4 and kinds.check(2) == 2
    with pytest.raises(ParameterError, match=r"one of 0 \(Off\), 1 \(RTL\), 4 \(Brake\)"):
        action.check(3)
    with pytest.raises(ParameterError, match=r"a sum of the bits 1 \(Altitude\), 2 \(Circle\)"):
        kinds.check(4)
    with pytest.raises(ValueError, match="outside"):  # refused before it is kept
        declare("DOC_TEST_BAD", int, 0, "", 0, 2, "Bad.", values={0: "Off", 3: "Nowhere"})
    assert "DOC_TEST_BAD" not in declared()
    with pytest.raises(ParameterError, match="FS_GCS_ENABLE"):
        vehicle_parameters().set("FS_GCS_ENABLE", 3)
    # a PARAM_SET is refused with the reason the STATUSTEXT carries
    wire = ParamTable({"DOC_TEST_ACTION": action, "DOC_TEST_KINDS": kinds})
    assert wire.decode_set("DOC_TEST_ACTION", 4.0) == ("DOC_TEST_ACTION", 4)
    with pytest.raises(ParamRefusal, match=r"DOC_TEST_ACTION 3 refused: allowed one of 0 \(Off\)"):
        wire.decode_set("DOC_TEST_ACTION", 3.0)
    with pytest.raises(ParamRefusal, match="DOC_TEST_KINDS 8 refused: allowed a sum of the bits"):
        wire.decode_set("DOC_TEST_KINDS", 8.0)


@pytest.mark.e2e
def test_the_command_writes_both_layouts(tmp_path):
    pdef, component = tmp_path / "apm.pdef.json", tmp_path / "parameter.json"
    for fmt, path in (("pdef", pdef), ("component", component)):
        subprocess.run([sys.executable, "-m", "fcd", "params-metadata", "--format", fmt, "--out", str(path)],
                       check=True)
    wire = _vehicle_table()
    assert json.loads(pdef.read_text()) == pdef_json(wire)
    assert json.loads(component.read_text()) == component_parameters(wire)
    assert pdef.read_text().startswith('{\n  "fcd": {')  # indent 2, keys sorted, as ArduPilot writes it


@pytest.mark.e2e
def test_component_metadata_message_over_pymavlink(tmp_path):
    with VehicleProcess(tmp_path) as vehicle:
        vehicle.drain()
        vehicle.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, ComponentMetadataMessage.id, 0, 0, 0, 0, 0,
                                      0)
        ack = vehicle.recv("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE)
        message = vehicle.recv("COMPONENT_METADATA")
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert message.uri == GENERAL_URI
    assert message.file_crc == crc32(component_files(_vehicle_table(), _version())["general.json"])


def _version() -> str:
    from fcd import __version__

    return __version__


async def _mavsdk_parameter_metadata(port: int) -> str:
    from mavsdk.asyncio.plugins.component_metadata import ComponentMetadataAsync
    from mavsdk.plugins.component_metadata.component_metadata import MetadataType

    async with mavsdk_autopilot(port) as system:
        metadata = ComponentMetadataAsync(system)
        updates = metadata.subscribe_metadata_available()
        waiting = asyncio.ensure_future(updates.__anext__())
        await metadata.request_autopilot_component()
        while True:
            update = await waiting
            if update.type == MetadataType.PARAMETER:
                return update.json_metadata
            assert update.type != MetadataType.ALL_COMPLETED, "all completed without parameter metadata"
            waiting = asyncio.ensure_future(updates.__anext__())


@pytest.mark.e2e
def test_mavsdk_reads_fcds_parameter_documentation(tmp_path):
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"]):
        text = asyncio.run(asyncio.wait_for(_mavsdk_parameter_metadata(port), 120))
    assert json.loads(text) == component_parameters(_vehicle_table())
