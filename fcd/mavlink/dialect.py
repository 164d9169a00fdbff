"""The MAVLink dialect fcd speaks: ArduPilot's (a superset of common), MAVLink 2 framing.

pymavlink picks the framing at import from ``$MAVLINK20``; it is set here before
the dialect module is imported so that every encoder fcd creates writes MAVLink 2.
"""

from __future__ import annotations

import os
import struct

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

__all__ = ["mavlink", "encoder", "NED_FROM_ENU", "ComponentMetadataMessage"]


def _crc_extra(name: str, fields: list[tuple[str, str, int]]) -> int:
    """MAVLink's CRC_EXTRA of a message: the CRC-16/MCRF4XX of its name and wire-ordered fields, folded to a byte."""
    from pymavlink.generator.mavcrc import x25crc

    crc = x25crc((name + " ").encode())
    for kind, field, array_length in fields:
        crc.accumulate_str(kind + " ")
        crc.accumulate_str(field + " ")
        if array_length:
            crc.accumulate([array_length])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


class ComponentMetadataMessage(mavlink.MAVLink_message):
    """COMPONENT_METADATA (397, common.xml): where the component's general metadata file is, and its CRC.

    ArduPilot's dialect in pymavlink does not carry it (nor the older
    COMPONENT_INFORMATION); MAVSDK and QGroundControl request it with
    MAV_CMD_REQUEST_MESSAGE.  Laid out as pymavlink's generated classes, and known to
    every parser made from this module's ``mavlink``.
    """

    id = 397
    msgname = "COMPONENT_METADATA"
    fieldnames = ["time_boot_ms", "file_crc", "uri"]
    ordered_fieldnames = ["time_boot_ms", "file_crc", "uri"]
    fieldtypes = ["uint32_t", "uint32_t", "char"]
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {}
    fieldunits_by_name: dict = {"time_boot_ms": "ms"}
    native_format = bytearray(b"<IIc")
    orders = [0, 1, 2]
    lengths = [1, 1, 1]
    array_lengths = [0, 0, 100]
    crc_extra = _crc_extra("COMPONENT_METADATA", [("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0),
                                                  ("char", "uri", 100)])
    unpacker = struct.Struct("<II100s")
    instance_field = None
    instance_offset = -1

    def __init__(self, time_boot_ms: int, file_crc: int, uri: bytes | str) -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field, self._instance_offset = self.instance_field, self.instance_offset
        self.time_boot_ms, self.file_crc = time_boot_ms, file_crc
        self._uri_raw = uri.encode() if isinstance(uri, str) else uri
        self.uri = self._uri_raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(self.time_boot_ms, self.file_crc, self._uri_raw),
                          force_mavlink1=force_mavlink1)


mavlink.mavlink_map[ComponentMetadataMessage.id] = ComponentMetadataMessage


def encoder(system_id: int = 1, component_id: int = 1) -> "mavlink.MAVLink":
    """A MAVLink 2 encoder that packs messages without writing them anywhere."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def NED_FROM_ENU(x_east: float, y_north: float, z_up: float) -> tuple[float, float, float]:
    """(north, east, down) of an ENU vector."""
    return y_north, x_east, -z_up
