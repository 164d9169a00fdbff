"""The Python gateway codec: every shared vector, and hypothesis on arbitrary streams."""

import json
import pathlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcd.gateway.codec import (MAX_FRAME, Ack, Arm, Disarm, FrameError, Led, MotorCommand, Ping,
                               StatusFlags, StreamDecoder, Telemetry, crc16_ccitt_false, decode_frame,
                               encode)

pytestmark = pytest.mark.unit

VECTORS = json.loads((pathlib.Path(__file__).resolve().parent.parent
                      / "protocols" / "esc_gateway_vectors.json").read_text())
KINDS = {"motor": MotorCommand, "arm": Arm, "disarm": Disarm, "led": Led, "ping": Ping,
         "telemetry": Telemetry, "ack": Ack}


def frame_of(fields):
    fields = dict(fields)
    kind = KINDS[fields.pop("type")]
    return kind(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})


def test_crc_check_value():
    crc = VECTORS["crc"]
    assert crc16_ccitt_false(bytes.fromhex(crc["input_hex"])) == crc["check"] == 0x29B1


@pytest.mark.parametrize("vector", VECTORS["frames"], ids=lambda v: v["name"])
def test_valid_frames_encode_and_decode_as_the_vectors_say(vector):
    frame = frame_of(vector["fields"])
    assert encode(frame).hex() == vector["hex"]
    assert decode_frame(bytes.fromhex(vector["hex"])) == frame


def feed_in_chunks(data, sizes):
    decoder, frames, start = StreamDecoder(), [], 0
    for size in sizes:
        frames += decoder.feed(data[start:start + size])
        start += size
    frames += decoder.feed(data[start:])
    return decoder, frames


@pytest.mark.parametrize("vector", VECTORS["streams"], ids=lambda v: v["name"])
@pytest.mark.parametrize("chunking", ["whole", "bytewise", "sevens"])
def test_streams_decode_to_the_vectors_frames_and_counters(vector, chunking):
    data = bytes.fromhex(vector["hex"])
    sizes = {"whole": [len(data)], "bytewise": [1] * len(data), "sevens": [7] * (len(data) // 7)}[chunking]
    decoder, frames = feed_in_chunks(data, sizes)
    assert [encode(f).hex() for f in frames] == vector["frames"]
    assert decoder.counters.as_dict() == vector["counters"]
    assert decoder.pending_bytes == vector["pending_bytes"]


@pytest.mark.parametrize("data, reason", [
    (bytes.fromhex("a55a020500000000"), "header_errors"),
    (bytes.fromhex("a55a01050021") + bytes(34), "header_errors"),
    (encode(Ping(1))[:-1] + b"\x00", "crc_errors"),
    (encode(Ping(1)) + b"\x00", "skipped_bytes"),
    (b"\x00" + encode(Ping(1)), "skipped_bytes"),
])
def test_decode_frame_names_what_is_wrong(data, reason):
    with pytest.raises(FrameError) as error:
        decode_frame(data)
    assert error.value.reason == reason


@pytest.mark.parametrize("make", [
    lambda: MotorCommand(0, (1000, 1000, 1000, 2001)),
    lambda: MotorCommand(0, (999, 1000, 1000, 1000)),
    lambda: MotorCommand(0, (1000, 1000, 1000)),
    lambda: MotorCommand(256, (1000,) * 4),
    lambda: Arm(-1),
    lambda: Telemetry(0, 2**32, 0, 0, 0, 0, 0, 0, 0, 0, 0, (1000,) * 4),
    lambda: Ack(0, 2, 1, 256),
])
def test_frames_out_of_range_cannot_be_made(make):
    with pytest.raises(ValueError):
        make()


sequences = st.integers(0, 255)
pulses = st.tuples(*[st.integers(1000, 2000)] * 4)
u16 = st.integers(0, 65535)
frames = st.one_of(
    st.builds(MotorCommand, sequences, pulses),
    st.builds(Arm, sequences), st.builds(Disarm, sequences), st.builds(Ping, sequences),
    st.builds(Led, sequences, st.booleans()),
    st.builds(Telemetry, sequences, st.integers(0, 2**32 - 1), u16, u16, st.integers(0, 255), sequences,
              u16, u16, u16, u16, u16, st.tuples(u16, u16, u16, u16)),
    st.builds(Ack, sequences, st.integers(0, 255), sequences, st.integers(0, 255)),
)
# Garbage rich in the bytes that start false candidates.
garbage = st.lists(st.one_of(st.sampled_from([0xA5, 0x5A, 0x01]), st.integers(0, 255)),
                   max_size=120).map(bytes)


@settings(max_examples=300)
@given(frames)
def test_every_valid_frame_round_trips(frame):
    assert decode_frame(encode(frame)) == frame
    assert StreamDecoder().feed(encode(frame)) == [frame]


@settings(max_examples=300)
@given(st.binary(max_size=400), st.lists(st.integers(1, 50), max_size=20))
def test_any_bytes_in_any_chunks_decode_alike_and_every_byte_is_accounted_for(data, sizes):
    whole, whole_frames = feed_in_chunks(data, [len(data)])
    chunked, chunked_frames = feed_in_chunks(data, sizes)
    assert whole_frames == chunked_frames
    assert whole.counters == chunked.counters and whole.pending_bytes == chunked.pending_bytes
    assert whole.pending_bytes < MAX_FRAME
    if whole.counters.rejected_frames == 0:
        in_frames = sum(len(encode(f)) for f in whole_frames)
        assert whole.counters.skipped_bytes + in_frames + whole.pending_bytes == len(data)


@settings(max_examples=300)
@given(st.lists(st.tuples(garbage, frames), min_size=1, max_size=6), st.lists(st.integers(1, 64), max_size=30))
def test_the_decoder_resynchronises_after_any_garbage(segments, sizes):
    """40 bytes of anything but 0xA5 close whatever candidate the garbage opened."""
    stream = b"".join(g + bytes(MAX_FRAME) + encode(f) for g, f in segments)
    _, decoded = feed_in_chunks(stream, sizes)
    planted = iter(decoded)
    assert all(any(got == f for got in planted) for _, f in segments), (segments, decoded)


def test_status_flags_decode_as_flags():
    frame = decode_frame(encode(Ack(0, 2, 1, StatusFlags.ARMED | StatusFlags.LED)))
    assert frame.flags == StatusFlags.ARMED | StatusFlags.LED
