"""Turns protocols/esc_gateway_vectors.json into a C header for host_tests.c.

    python3 vectors_to_c.py VECTORS.json OUT.h

The JSON's field names are the C struct's (gw_codec.h), so each valid frame
becomes a designated initialiser of gw_frame_t.
"""

import json
import sys

TYPES = {"motor": "GW_TYPE_MOTOR", "arm": "GW_TYPE_ARM", "disarm": "GW_TYPE_DISARM",
         "led": "GW_TYPE_LED", "ping": "GW_TYPE_PING", "telemetry": "GW_TYPE_TELEMETRY",
         "ack": "GW_TYPE_ACK"}
MAX_STREAM_FRAMES = 8


def c_string(text):
    return json.dumps(text)


def c_value(value):
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, list):
        return "{" + ", ".join(c_value(v) for v in value) + "}"
    return f"{value}u"


def c_frame(fields):
    kind = fields["type"]
    members = [f".{name} = {c_value(value)}" for name, value in fields.items()
               if name not in ("type", "sequence")]
    union = f", .u.{kind} = {{{', '.join(members)}}}" if members else ""
    return f"{{.type = {TYPES[kind]}, .sequence = {fields['sequence']}u{union}}}"


def main(source, target):
    document = json.load(open(source))
    lines = ["/* Generated from protocols/esc_gateway_vectors.json by vectors_to_c.py. */",
             f"#define GW_CRC_CHECK_INPUT {c_string(document['crc']['input_hex'])}",
             f"#define GW_CRC_CHECK {document['crc']['check']}u",
             f"#define GW_MAX_STREAM_FRAMES {MAX_STREAM_FRAMES}",
             "typedef struct { const char *name; const char *hex; gw_frame_t frame; } valid_vector_t;",
             "typedef struct { const char *name; const char *hex; const char *frames[GW_MAX_STREAM_FRAMES];",
             "                 unsigned n_frames; unsigned crc_errors, header_errors, rejected_frames;",
             "                 unsigned long skipped_bytes; unsigned pending_bytes; } stream_vector_t;",
             "static const valid_vector_t VALID[] = {"]
    for v in document["frames"]:
        lines.append(f"    {{{c_string(v['name'])}, {c_string(v['hex'])}, {c_frame(v['fields'])}}},")
    lines.append("};")
    lines.append("static const stream_vector_t STREAMS[] = {")
    for s in document["streams"]:
        if len(s["frames"]) > MAX_STREAM_FRAMES:
            raise SystemExit(f"{s['name']}: more than {MAX_STREAM_FRAMES} frames")
        frames = ", ".join(c_string(f) for f in s["frames"]) or "0"
        c = s["counters"]
        lines.append(f"    {{{c_string(s['name'])}, {c_string(s['hex'])}, {{{frames}}}, {len(s['frames'])}u, "
                     f"{c['crc_errors']}u, {c['header_errors']}u, {c['rejected_frames']}u, "
                     f"{c['skipped_bytes']}ul, {s['pending_bytes']}u}},")
    lines.append("};")
    open(target, "w").write("\n".join(lines) + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit("usage: vectors_to_c.py VECTORS.json OUT.h")
    main(sys.argv[1], sys.argv[2])
