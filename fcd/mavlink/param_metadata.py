"""Parameter documentation where ground stations look, in the wire's names and units.

The same facts (each declared parameter's :class:`fcd.params.registry.Parameter`,
seen through the wire table :class:`fcd.mavlink.params_protocol.ParamTable`) in the
two layouts the tools read:

* :func:`pdef_json`: ArduPilot's ``apm.pdef.json``, laid out as ArduPilot's generator
  (``Tools/autotest/param_metadata/jsonemit.py``) writes it: ``{"json": {"version": 0},
  GROUP: {NAME: fields}}`` where the fields are those of its ``@`` tags, every value a
  string as it copies them from the source (``DisplayName``, ``Description``, ``User``,
  ``Units``, ``Range`` ``{"low", "high"}``, ``Increment``, ``Values`` and ``Bitmask``
  ``{"0": meaning}``, ``RebootRequired`` and ``ReadOnly`` ``"True"``).  ArduPilot
  documents no defaults, so neither does this file; the group is the vehicle, ``fcd``.
* :func:`component_parameters`: MAVLink's component metadata of type
  COMP_METADATA_TYPE_PARAMETER (``component_metadata/parameter.schema.json``), which
  QGroundControl (``CompInfoParam``, which takes version 1 only) and MAVSDK's
  component_metadata plugin read over MAVLink FTP, with defaults; and
  :func:`component_general`, the COMP_METADATA_TYPE_GENERAL file that points to it
  (``general.schema.json``).  :mod:`fcd.mavlink.ftp_server` serves both under
  :data:`COMPONENT_DIR`; COMPONENT_METADATA names the general one.

Pure: JSON text in, nothing sent.
"""

from __future__ import annotations

import json
import re

from fcd.mavlink.ftp_protocol import crc32
from fcd.mavlink.params_protocol import ParamTable, ParamType, WireParam, float32

__all__ = ["pdef_json", "component_parameters", "component_general", "COMPONENT_DIR", "GENERAL_URI",
           "PARAMETER_FILE", "COMP_METADATA_TYPE_PARAMETER", "component_files", "encoded"]

#: The FTP folder of the component metadata files.
COMPONENT_DIR = "@COMPONENT"
#: The parameter metadata's file name there.
PARAMETER_FILE = "parameter.json"
#: COMPONENT_METADATA's uri: the general metadata (:func:`component_files`) over MAVLink FTP.
GENERAL_URI = f"mftp://{COMPONENT_DIR}/general.json"
#: MAVLink's COMP_METADATA_TYPE of parameter metadata.
COMP_METADATA_TYPE_PARAMETER = 1
#: What the pdef file calls the vehicle's group.
VEHICLE_GROUP = "fcd"

_COMPONENT_TYPES = {ParamType.INT8: "Int8", ParamType.INT16: "Int16", ParamType.INT32: "Int32",
                    ParamType.REAL32: "Float"}


def _text(value: float) -> str:
    """A number as ArduPilot's sources write it: '100', '0.5', '1e-06'."""
    value = float(value)
    return str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)


def _wire_values(table: ParamTable, entry: WireParam) -> list[tuple[int, str]]:
    return sorted((int(entry.to_wire(value)), meaning) for value, meaning in table.table[entry.internal].values)


def pdef_json(table: ParamTable) -> dict:
    """``apm.pdef.json`` of ``table`` (module docstring).

    Examples
    --------
    >>> from fcd.parameter_table import vehicle_table
    >>> pdef = pdef_json(ParamTable(vehicle_table()))
    >>> pdef["json"], pdef["fcd"]["WPNAV_SPEED"]["Units"], pdef["fcd"]["WPNAV_SPEED"]["Range"]
    ({'version': 0}, 'cm/s', {'high': '2000', 'low': '10'})
    >>> pdef["fcd"]["FS_GCS_ENABLE"]["Values"]
    {'0': 'Off', '1': 'RTL', '5': 'Land'}
    """
    group = {}
    for entry in table.entries:
        if entry.internal is None:
            group[entry.name] = {"DisplayName": entry.name.replace("_", " ").title(), "Description": entry.read_only,
                                 "User": "Advanced", "ReadOnly": "True"}
            continue
        p = table.table[entry.internal]
        fields = {"DisplayName": p.title, "Description": p.description, "User": p.user}
        if entry.unit:
            fields["Units"] = entry.unit
        values = _wire_values(table, entry)
        if values:
            fields["Values"] = {str(v): meaning for v, meaning in values}
        elif p.bitmask:
            fields["Bitmask"] = {str(bit): meaning for bit, meaning in p.bitmask}
        else:
            low, high = table.wire_range(entry)
            fields["Range"] = {"high": _text(high), "low": _text(low)}
        if p.increment is not None:
            fields["Increment"] = _text(entry.to_wire(p.increment) - entry.to_wire(0.0))
        if p.group == "restart":
            fields["RebootRequired"] = "True"
        if entry.read_only:
            fields["ReadOnly"] = "True"
        group[entry.name] = fields
    return {"json": {"version": 0}, VEHICLE_GROUP: group}


def component_parameters(table: ParamTable) -> dict:
    """The COMP_METADATA_TYPE_PARAMETER document of ``table`` (module docstring).

    Examples
    --------
    >>> from fcd.parameter_table import vehicle_table
    >>> doc = component_parameters(ParamTable(vehicle_table()))
    >>> doc["version"], [p for p in doc["parameters"] if p["name"] == "RTL_ALT"][0]["default"]
    (1, 1500.0)
    """
    parameters = []
    for entry in table.entries:
        item = {"name": entry.name, "type": _COMPONENT_TYPES[entry.param_type]}
        if entry.internal is None:
            item.update(shortDesc=entry.name, longDesc=entry.read_only, default=float(entry.constant),
                        category="Advanced")
            parameters.append(item)
            continue
        p = table.table[entry.internal]
        item.update(shortDesc=p.title, longDesc=p.description, units=entry.unit,
                    default=float32(float(entry.to_wire(p.default))), category=p.user,
                    group=entry.name.split("_")[0], rebootRequired=p.group == "restart")
        low, high = table.wire_range(entry)
        item["min"], item["max"] = low, high
        if p.increment is not None:
            item["increment"] = float(entry.to_wire(p.increment) - entry.to_wire(0.0))
        values = _wire_values(table, entry)
        if values:
            item["values"] = [{"value": v, "description": meaning} for v, meaning in values]
        if p.bitmask:
            item["bitmask"] = [{"index": bit, "description": meaning} for bit, meaning in p.bitmask]
        parameters.append(item)
    return {"version": 1, "parameters": parameters}


def _release(version: str) -> str:
    """``version`` as general.schema.json's major.minor.patch: '0.1.0.dev3' -> '0.1.0'."""
    numbers = re.findall(r"\d+", version)[:3]
    return ".".join(numbers + ["0"] * (3 - len(numbers)))


def component_general(parameter_file: bytes, version: str) -> dict:
    """The COMP_METADATA_TYPE_GENERAL document pointing to ``parameter_file`` (its bytes, for the CRC).

    Examples
    --------
    >>> component_general(b"{}", "0.1.0")["metadataTypes"][0]["uri"]
    'mftp://@COMPONENT/parameter.json'
    """
    return {"version": 1, "vendorName": "fcd", "modelName": "fcd", "firmwareVersion": _release(version),
            "metadataTypes": [{"type": COMP_METADATA_TYPE_PARAMETER,
                               "uri": f"mftp://{COMPONENT_DIR}/{PARAMETER_FILE}",
                               "fileCrc": crc32(parameter_file)}]}


def component_files(table: ParamTable, version: str) -> dict[str, bytes]:
    """The files of :data:`COMPONENT_DIR` by name: the general metadata and the parameters' it points to."""
    parameters = encoded(component_parameters(table))
    return {"general.json": encoded(component_general(parameters, version)), PARAMETER_FILE: parameters}


def encoded(document: dict) -> bytes:
    """A metadata document as a file: JSON with sorted keys indented by 2, as ArduPilot's generator writes it."""
    return (json.dumps(document, indent=2, sort_keys=True) + "\n").encode()
