"""The loop-jitter benchmark's flood is what it claims: half well-formed frames, half that a parser must drop."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from bench.mavlink_flood import frame_mix  # noqa: E402

pytestmark = pytest.mark.unit


def test_the_flood_mixes_valid_and_invalid_frames_one_to_one():
    valid = invalid = 0
    for datagram in frame_mix(seed=3):
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        messages = [m for m in (parser.parse_buffer(datagram) or [])  # pymavlink names an unknown id UNKNOWN_<id>
                    if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN_")]
        if messages:
            assert len(messages) == 1
            valid += 1
        else:
            invalid += 1
    assert valid == invalid == 4
