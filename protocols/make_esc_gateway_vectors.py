"""Writes esc_gateway_vectors.json: the ESC gateway's shared test vectors.

Deliberately independent of both codecs: frames are packed here with struct and
checked with the standard library's CRC-CCITT (binascii.crc_hqx with 0xFFFF is
CRC-16/CCITT-FALSE), and every stream's expected counters are written by hand
from the decoding rules of esc_gateway.md, not computed. The vectors are part of
the protocol: change them only together with esc_gateway.md.

    python3 protocols/make_esc_gateway_vectors.py
"""

import binascii
import json
import pathlib
import struct

HERE = pathlib.Path(__file__).resolve().parent
TYPES = {"motor": 0x01, "arm": 0x02, "disarm": 0x03, "led": 0x04, "ping": 0x05,
         "telemetry": 0x81, "ack": 0x82}


def frame_bytes(kind, sequence, payload, version=1, length=None):
    body = bytes((version, kind, sequence, len(payload) if length is None else length)) + payload
    return b"\xa5\x5a" + body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))


def payload_of(fields):
    kind = fields["type"]
    if kind == "motor":
        return struct.pack("<4H", *fields["pulse_us"])
    if kind == "led":
        return bytes((int(fields["on"]),))
    if kind == "telemetry":
        return struct.pack("<IHHBBHHHHH4H", fields["uptime_ms"], fields["battery_mv"],
                           fields["battery_adc"], fields["flags"], fields["last_sequence"],
                           fields["crc_errors"], fields["header_errors"], fields["rejected_frames"],
                           fields["dropped_frames"], fields["rx_overruns"], *fields["pulse_us"])
    if kind == "ack":
        return bytes((fields["acked_type"], fields["acked_sequence"], fields["flags"]))
    return b""


def wire(fields):
    return frame_bytes(TYPES[fields["type"]], fields["sequence"], payload_of(fields))


def telemetry(sequence, **changes):
    fields = dict(type="telemetry", sequence=sequence, uptime_ms=123456, battery_mv=12000,
                  battery_adc=614, flags=0x05, last_sequence=7, crc_errors=1, header_errors=2,
                  rejected_frames=3, dropped_frames=4, rx_overruns=5, pulse_us=[1000, 1500, 1800, 2000])
    fields.update(changes)
    return fields


VALID = [
    ("motor, all outputs at the minimum", dict(type="motor", sequence=0, pulse_us=[1000] * 4)),
    ("motor, mixed pulses", dict(type="motor", sequence=7, pulse_us=[1000, 1500, 1800, 2000])),
    ("motor, all at the maximum, last sequence before the wrap",
     dict(type="motor", sequence=255, pulse_us=[2000] * 4)),
    ("motor, a pulse whose bytes hold the first sync byte",
     dict(type="motor", sequence=90, pulse_us=[1445, 1445, 1000, 1000])),
    ("arm", dict(type="arm", sequence=1)),
    ("disarm", dict(type="disarm", sequence=2)),
    ("led on", dict(type="led", sequence=3, on=True)),
    ("led off", dict(type="led", sequence=4, on=False)),
    ("ping", dict(type="ping", sequence=5)),
    ("telemetry", telemetry(9)),
    ("telemetry, every field at its maximum",
     telemetry(255, uptime_ms=2**32 - 1, battery_mv=65535, battery_adc=1023, flags=0x0F,
               last_sequence=255, crc_errors=65535, header_errors=65535, rejected_frames=65535,
               dropped_frames=65535, rx_overruns=65535, pulse_us=[2000] * 4)),
    ("telemetry, sync bytes inside the payload", telemetry(0x5A, uptime_ms=0x5AA55AA5, flags=0x02)),
    ("ack of an arm", dict(type="ack", sequence=10, acked_type=2, acked_sequence=1, flags=0x01)),
]

MOTOR7 = wire(dict(type="motor", sequence=7, pulse_us=[1000, 1500, 1800, 2000]))
MOTOR8 = wire(dict(type="motor", sequence=8, pulse_us=[1100, 1200, 1300, 1400]))
PING5 = wire(dict(type="ping", sequence=5))
ARM1 = wire(dict(type="arm", sequence=1))
ARM2 = wire(dict(type="arm", sequence=2))


def flip(data, index, mask=0x01):
    out = bytearray(data)
    out[index] ^= mask
    return bytes(out)


def crc_fails(stream):
    """The stream, once checked that the candidate frame at its start really fails its CRC."""
    candidate = stream
    length = candidate[5]
    body = candidate[2:6 + length]
    assert binascii.crc_hqx(body, 0xFFFF) != struct.unpack("<H", candidate[6 + length:8 + length])[0]
    return stream


# (name, stream bytes, expected frames, crc_errors, header_errors, rejected_frames, skipped_bytes, pending)
FALSE_HEADER = bytes.fromhex("a55a01050020")  # a ping header claiming 32 payload bytes
STREAMS = [
    ("two frames back to back", MOTOR7 + PING5, [MOTOR7, PING5], 0, 0, 0, 0, 0),
    ("garbage before a frame", bytes.fromhex("001122ff") + MOTOR7, [MOTOR7], 0, 0, 0, 4, 0),
    ("first sync bytes in the garbage", bytes.fromhex("00a500a5") + ARM1, [ARM1], 0, 0, 0, 4, 0),
    ("a run of first sync bytes", bytes.fromhex("a5a5a5a5") + PING5, [PING5], 0, 0, 0, 4, 0),
    ("sync pair with a bad version", bytes.fromhex("a55a07") + PING5, [PING5], 0, 1, 0, 3, 0),
    ("frame of version 2 with a correct CRC",
     frame_bytes(0x05, 5, b"", version=2) + ARM1, [ARM1], 0, 1, 0, 8, 0),
    ("length over 32", bytes.fromhex("a55a01010021") + MOTOR7, [MOTOR7], 0, 1, 0, 6, 0),
    ("CRC error: a payload bit flipped", flip(MOTOR7, 6) + PING5, [PING5], 1, 0, 0, 16, 0),
    ("CRC error: a CRC bit flipped", flip(ARM1, 7) + ARM2, [ARM2], 1, 0, 0, 8, 0),
    ("CRC error: the type changed", flip(MOTOR7, 3, 0x03) + PING5, [PING5], 1, 0, 0, 16, 0),
    ("CRC error: the sequence changed", flip(MOTOR7, 4, 0x80) + PING5, [PING5], 1, 0, 0, 16, 0),
    ("CRC error: the length shortened", crc_fails(flip(MOTOR7, 5, 0x0C) + PING5),
     [PING5], 1, 0, 0, 16, 0),
    ("cut frame, then a whole one", crc_fails(MOTOR7[:10] + MOTOR8),
     [MOTOR8], 1, 0, 0, 10, 0),
    ("frames inside a failed candidate are recovered",
     crc_fails(FALSE_HEADER + PING5 + MOTOR7 + MOTOR8),
     [PING5, MOTOR7, MOTOR8], 1, 0, 0, 6, 0),
    ("unknown type with a correct CRC", frame_bytes(0x06, 5, b"") + PING5, [PING5], 0, 0, 1, 0, 0),
    ("gateway type 0x80 with a correct CRC", frame_bytes(0x80, 5, b"") + PING5, [PING5], 0, 0, 1, 0, 0),
    ("arm with a payload", frame_bytes(0x02, 1, b"\x00") + ARM2, [ARM2], 0, 0, 1, 0, 0),
    ("motor with 6 bytes", frame_bytes(0x01, 7, struct.pack("<3H", 1000, 1000, 1000)) + PING5,
     [PING5], 0, 0, 1, 0, 0),
    ("pulse below 1000 us", frame_bytes(0x01, 7, struct.pack("<4H", 1000, 999, 1000, 1000)) + PING5,
     [PING5], 0, 0, 1, 0, 0),
    ("pulse above 2000 us", frame_bytes(0x01, 7, struct.pack("<4H", 1000, 1000, 1000, 2001)) + PING5,
     [PING5], 0, 0, 1, 0, 0),
    ("led value 2", frame_bytes(0x04, 3, b"\x02") + PING5, [PING5], 0, 0, 1, 0, 0),
    ("telemetry one byte short", frame_bytes(0x81, 9, payload_of(telemetry(9))[:-1]) + PING5,
     [PING5], 0, 0, 1, 0, 0),
    ("ack one byte long", frame_bytes(0x82, 10, b"\x02\x01\x01\x00") + PING5, [PING5], 0, 0, 1, 0, 0),
    ("a cut frame at the end stays pending", PING5 + ARM1[:5], [PING5], 0, 0, 0, 0, 5),
    ("garbage, every corruption and a frame between each",
     b"\x00" + PING5 + flip(ARM1, 6) + MOTOR7 + bytes.fromhex("a55a09") + ARM2
     + frame_bytes(0x04, 3, b"\x07") + MOTOR8,
     [PING5, MOTOR7, ARM2, MOTOR8], 1, 1, 1, 1 + 8 + 3, 0),
]


def main():
    document = {
        "protocol": "esc_gateway",
        "version": 1,
        "specification": "protocols/esc_gateway.md",
        "crc": {"name": "CRC-16/CCITT-FALSE", "input_hex": b"123456789".hex(), "check": 0x29B1},
        "frames": [{"name": name, "fields": fields, "hex": wire(fields).hex()} for name, fields in VALID],
        "streams": [
            {"name": name, "hex": data.hex(), "frames": [f.hex() for f in frames],
             "counters": {"crc_errors": crc, "header_errors": header, "rejected_frames": rejected,
                          "skipped_bytes": skipped},
             "pending_bytes": pending}
            for name, data, frames, crc, header, rejected, skipped, pending in STREAMS
        ],
    }
    (HERE / "esc_gateway_vectors.json").write_text(json.dumps(document, indent=1) + "\n")


if __name__ == "__main__":
    main()
