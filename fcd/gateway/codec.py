"""The ESC gateway wire format: typed frames, the encoder and a resynchronising stream decoder.

Pure: no I/O, no clocks. ``protocols/esc_gateway.md`` is the specification and
``protocols/esc_gateway_vectors.json`` the vectors this codec and the sketch's C
codec (``firmware/arduino/esc_gateway/gw_codec.c``) both pass.

A frame is ``A5 5A | version | type | sequence | length | payload | crc16``; integers
are little-endian and the CRC is CRC-16/CCITT-FALSE over version through payload.

Examples
--------
>>> frame = MotorCommand(sequence=7, pulse_us=(1000, 1500, 1800, 2000))
>>> wire = encode(frame)
>>> wire.hex()
'a55a01010708e803dc050807d0073235'
>>> decoder = StreamDecoder()
>>> decoder.feed(b"\\x00\\xff" + wire) == [frame]
True
>>> decoder.counters.skipped_bytes
2
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass, fields
from typing import Union

__all__ = [
    "SYNC",
    "VERSION",
    "MAX_PAYLOAD",
    "PULSE_MIN_US",
    "PULSE_MAX_US",
    "pulse_us_of_command",
    "MOTORS",
    "FrameType",
    "StatusFlags",
    "MotorCommand",
    "Arm",
    "Disarm",
    "Led",
    "Ping",
    "Telemetry",
    "Ack",
    "Frame",
    "FrameError",
    "DecoderCounters",
    "StreamDecoder",
    "crc16_ccitt_false",
    "encode",
    "decode_frame",
]

SYNC = b"\xa5\x5a"
VERSION = 1
HEADER_LEN = 6
CRC_LEN = 2
MAX_PAYLOAD = 32
MAX_FRAME = HEADER_LEN + MAX_PAYLOAD + CRC_LEN
MOTORS = 4
PULSE_MIN_US = 1000
PULSE_MAX_US = 2000


def pulse_us_of_command(command: float) -> int:
    """The pulse width [us, 1000..2000] of a thesis motor command (0..255; NaN and below 0 stop).

    The one mapping from the loop's commands to what the gateway, the telemetry and the
    flight log show as pulse widths.

    Examples
    --------
    >>> pulse_us_of_command(0.0), pulse_us_of_command(127.5), pulse_us_of_command(255.0), pulse_us_of_command(float("nan"))
    (1000, 1500, 2000, 1000)
    """
    if not math.isfinite(command) or command <= 0.0:
        return PULSE_MIN_US
    return PULSE_MIN_US + round(min(command, 255.0) * (PULSE_MAX_US - PULSE_MIN_US) / 255.0)


class FrameType(enum.IntEnum):
    """Frame types: host to gateway below 0x80, gateway to host from 0x80."""

    MOTOR = 0x01
    ARM = 0x02
    DISARM = 0x03
    LED = 0x04
    PING = 0x05
    TELEMETRY = 0x81
    ACK = 0x82


class StatusFlags(enum.IntFlag):
    """The gateway's status bits, in telemetry and acknowledgements."""

    ARMED = 0x01
    FAILSAFE = 0x02
    LED = 0x04
    WATCHDOG_RESET = 0x08


class FrameError(ValueError):
    """Bytes that are not one valid frame; ``reason`` is one of the decoder's counters' names."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


def _check_int(name: str, value: int, low: int, high: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ValueError(f"{name} = {value!r} is invalid: allowed {low}..{high}")


def _check_pulses(name: str, pulses: tuple[int, ...], low: int, high: int) -> None:
    if len(pulses) != MOTORS:
        raise ValueError(f"{name} needs {MOTORS} values, got {len(pulses)}")
    for i, p in enumerate(pulses):
        _check_int(f"{name}[{i}]", p, low, high)


@dataclass(frozen=True, slots=True)
class _Sequenced:
    """What every frame has: its sender's sequence, 0..255; subclasses check the rest in ``_check``."""

    sequence: int

    def __post_init__(self) -> None:
        _check_int("sequence", self.sequence, 0, 255)
        self._check()

    def _check(self) -> None:
        pass


@dataclass(frozen=True, slots=True)
class MotorCommand(_Sequenced):
    """Host to gateway: the four ESC pulse widths, sent every control period.

    Parameters
    ----------
    sequence : int
        Host frame counter, 0..255, wrapping; one counter for every host frame.
    pulse_us : tuple of 4 int
        Pulse width of M1..M4 [us], each 1000..2000. Applied only while armed.
    """

    pulse_us: tuple[int, int, int, int]

    def _check(self) -> None:
        object.__setattr__(self, "pulse_us", tuple(self.pulse_us))
        _check_pulses("pulse_us", self.pulse_us, PULSE_MIN_US, PULSE_MAX_US)


@dataclass(frozen=True, slots=True)
class Arm(_Sequenced):
    """Host to gateway: arm the outputs (they stay at the minimum until the next motor frame).

    Parameters
    ----------
    sequence : int
        Host frame counter, 0..255.
    """


@dataclass(frozen=True, slots=True)
class Disarm(_Sequenced):
    """Host to gateway: every output back to the minimum pulse.

    Parameters
    ----------
    sequence : int
        Host frame counter, 0..255.
    """


@dataclass(frozen=True, slots=True)
class Led(_Sequenced):
    """Host to gateway: the LED on pin 13 on or off (the thesis's communication test).

    Parameters
    ----------
    sequence : int
        Host frame counter, 0..255.
    on : bool
        True lights the LED.
    """

    on: bool

    def _check(self) -> None:
        object.__setattr__(self, "on", bool(self.on))


@dataclass(frozen=True, slots=True)
class Ping(_Sequenced):
    """Host to gateway: ask for an acknowledgement, to measure the round trip.

    Parameters
    ----------
    sequence : int
        Host frame counter, 0..255; the acknowledgement echoes it.
    """


@dataclass(frozen=True, slots=True)
class Telemetry(_Sequenced):
    """Gateway to host, at 20 Hz: battery, status, link counters and the outputs in effect.

    Parameters
    ----------
    sequence : int
        Gateway frame counter, 0..255, over telemetry and acknowledgements.
    uptime_ms : int
        Time since the gateway's reset [ms], 0..2**32-1, wrapping.
    battery_mv : int
        Battery voltage [mV], 0..65535, from ``battery_adc`` through the divider.
    battery_adc : int
        The raw 10-bit reading of A0 against AVcc [counts], 0..1023.
    flags : StatusFlags
        Armed, failsafe, LED, watchdog reset.
    last_sequence : int
        Sequence of the last valid host frame, 0..255.
    crc_errors, header_errors, rejected_frames, dropped_frames, rx_overruns : int
        The gateway's counters since reset, 0..65535, wrapping: candidate frames
        with a bad CRC; with a bad version or length; CRC-valid frames with an
        invalid payload; host frames missing from the sequence; bytes lost to a
        full receive buffer.
    pulse_us : tuple of 4 int
        The pulse width each output drives now [us], 0..65535 (1000..2000 from
        this firmware).
    """

    uptime_ms: int
    battery_mv: int
    battery_adc: int
    flags: StatusFlags
    last_sequence: int
    crc_errors: int
    header_errors: int
    rejected_frames: int
    dropped_frames: int
    rx_overruns: int
    pulse_us: tuple[int, int, int, int]

    def _check(self) -> None:
        for name, high in (("uptime_ms", 2**32 - 1), ("battery_mv", 65535),
                           ("battery_adc", 65535), ("last_sequence", 255), ("crc_errors", 65535),
                           ("header_errors", 65535), ("rejected_frames", 65535),
                           ("dropped_frames", 65535), ("rx_overruns", 65535)):
            _check_int(name, getattr(self, name), 0, high)
        _check_int("flags", int(self.flags), 0, 255)
        object.__setattr__(self, "flags", StatusFlags(int(self.flags)))
        object.__setattr__(self, "pulse_us", tuple(self.pulse_us))
        _check_pulses("pulse_us", self.pulse_us, 0, 65535)


@dataclass(frozen=True, slots=True)
class Ack(_Sequenced):
    """Gateway to host: an arm, disarm, LED or ping frame was taken.

    Parameters
    ----------
    sequence : int
        Gateway frame counter, 0..255.
    acked_type : int
        The type of the frame taken, 0..255 (a :class:`FrameType` of the host's).
    acked_sequence : int
        Its sequence, 0..255.
    flags : StatusFlags
        The gateway's status after the frame took effect.
    """

    acked_type: int
    acked_sequence: int
    flags: StatusFlags

    def _check(self) -> None:
        _check_int("acked_type", int(self.acked_type), 0, 255)
        _check_int("acked_sequence", self.acked_sequence, 0, 255)
        _check_int("flags", int(self.flags), 0, 255)
        object.__setattr__(self, "flags", StatusFlags(int(self.flags)))


Frame = Union[MotorCommand, Arm, Disarm, Led, Ping, Telemetry, Ack]

_TELEMETRY = struct.Struct("<IHHBBHHHHH4H")
_MOTOR = struct.Struct("<4H")
_ACK = struct.Struct("<BBB")


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF, no reflection, no final xor.

    Parameters
    ----------
    data : bytes
        The bytes to check.
    crc : int
        The running value, 0..65535; 0xFFFF starts a new frame.

    Returns
    -------
    int
        The CRC, 0..65535.

    Examples
    --------
    >>> hex(crc16_ccitt_false(b"123456789"))
    '0x29b1'
    """
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def _payload(frame: Frame) -> tuple[FrameType, bytes]:
    if isinstance(frame, MotorCommand):
        return FrameType.MOTOR, _MOTOR.pack(*frame.pulse_us)
    if isinstance(frame, Arm):
        return FrameType.ARM, b""
    if isinstance(frame, Disarm):
        return FrameType.DISARM, b""
    if isinstance(frame, Led):
        return FrameType.LED, bytes((int(frame.on),))
    if isinstance(frame, Ping):
        return FrameType.PING, b""
    if isinstance(frame, Telemetry):
        return FrameType.TELEMETRY, _TELEMETRY.pack(
            frame.uptime_ms, frame.battery_mv, frame.battery_adc, int(frame.flags),
            frame.last_sequence, frame.crc_errors, frame.header_errors, frame.rejected_frames,
            frame.dropped_frames, frame.rx_overruns, *frame.pulse_us)
    if isinstance(frame, Ack):
        return FrameType.ACK, _ACK.pack(int(frame.acked_type), frame.acked_sequence, int(frame.flags))
    raise TypeError(f"not a gateway frame: {frame!r}")


def encode(frame: Frame) -> bytes:
    """The wire bytes of one frame.

    Parameters
    ----------
    frame : Frame
        Any frame dataclass of this module; its fields were checked when it was made.

    Returns
    -------
    bytes
        8 + payload length bytes, 8..40.
    """
    kind, payload = _payload(frame)
    body = bytes((VERSION, kind, frame.sequence, len(payload))) + payload
    return SYNC + body + crc16_ccitt_false(body).to_bytes(2, "little")


def _parse_payload(kind: int, sequence: int, payload: bytes) -> Frame:
    """The frame a CRC-valid payload stands for; FrameError('rejected_frames') if invalid."""
    def reject(detail: str) -> FrameError:
        return FrameError("rejected_frames", detail)

    try:
        kind = FrameType(kind)
    except ValueError:
        raise reject(f"unknown frame type 0x{kind:02x}") from None
    expected = {FrameType.MOTOR: _MOTOR.size, FrameType.LED: 1, FrameType.TELEMETRY: _TELEMETRY.size,
                FrameType.ACK: _ACK.size}.get(kind, 0)
    if len(payload) != expected:
        raise reject(f"{kind.name} payload of {len(payload)} bytes, expected {expected}")
    try:
        if kind is FrameType.MOTOR:
            return MotorCommand(sequence, _MOTOR.unpack(payload))
        if kind is FrameType.LED:
            if payload[0] > 1:
                raise ValueError(f"LED value {payload[0]}, allowed 0..1")
            return Led(sequence, bool(payload[0]))
        if kind is FrameType.TELEMETRY:
            v = _TELEMETRY.unpack(payload)
            return Telemetry(sequence, *v[:10], pulse_us=v[10:])
        if kind is FrameType.ACK:
            return Ack(sequence, *_ACK.unpack(payload))
    except ValueError as error:
        raise reject(str(error)) from None
    return {FrameType.ARM: Arm, FrameType.DISARM: Disarm, FrameType.PING: Ping}[kind](sequence)


def decode_frame(data: bytes) -> Frame:
    """Decode exactly one frame.

    Parameters
    ----------
    data : bytes
        The whole frame, sync to CRC, nothing more.

    Returns
    -------
    Frame

    Raises
    ------
    FrameError
        With ``reason`` ``"skipped_bytes"`` (no sync, or not exactly one frame),
        ``"header_errors"``, ``"crc_errors"`` or ``"rejected_frames"``.
    """
    if data[:2] != SYNC:
        raise FrameError("skipped_bytes", "no sync bytes")
    if len(data) < HEADER_LEN + CRC_LEN:
        raise FrameError("skipped_bytes", f"{len(data)} bytes, shorter than any frame")
    if data[2] != VERSION:
        raise FrameError("header_errors", f"version {data[2]}, expected {VERSION}")
    length = data[5]
    if length > MAX_PAYLOAD:
        raise FrameError("header_errors", f"payload length {length} over {MAX_PAYLOAD}")
    if len(data) != HEADER_LEN + length + CRC_LEN:
        raise FrameError("skipped_bytes", f"{len(data)} bytes for a payload of {length}")
    end = HEADER_LEN + length
    if crc16_ccitt_false(data[2:end]) != int.from_bytes(data[end:end + 2], "little"):
        raise FrameError("crc_errors", "CRC mismatch")
    return _parse_payload(data[3], data[4], bytes(data[HEADER_LEN:end]))


@dataclass(slots=True)
class DecoderCounters:
    """What a :class:`StreamDecoder` threw away, since it was made.

    Parameters
    ----------
    crc_errors : int
        Candidate frames whose CRC did not match.
    header_errors : int
        Candidates after the sync bytes with a version other than 1 or a length over 32.
    rejected_frames : int
        CRC-valid frames with an unknown type, a wrong length for their type or a
        value out of range.
    skipped_bytes : int
        Input bytes that were not part of any CRC-valid frame.
    """

    crc_errors: int = 0
    header_errors: int = 0
    rejected_frames: int = 0
    skipped_bytes: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


class StreamDecoder:
    """Incremental decoder: feed it bytes as they arrive, get whole frames back.

    A candidate that fails (bad version, length or CRC) gives up only its first
    byte, and the search for the next sync resumes inside the bytes already
    buffered, so a frame right after garbage or a cut frame is never lost. The
    algorithm and its counters are the C codec's, byte for byte.

    Examples
    --------
    >>> decoder = StreamDecoder()
    >>> wire = encode(Ping(sequence=3))
    >>> decoder.feed(wire[:5]), decoder.feed(wire[5:])
    ([], [Ping(sequence=3)])
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self.counters = DecoderCounters()

    @property
    def pending_bytes(self) -> int:
        """Bytes held while waiting for the rest of a candidate frame, 0..39."""
        return len(self._buffer)

    def feed(self, data: bytes) -> list[Frame]:
        """Take received bytes; return the frames they completed, in order.

        Parameters
        ----------
        data : bytes
            Any number of bytes, from any point of the stream.

        Returns
        -------
        list of Frame
        """
        frames: list[Frame] = []
        buffer = self._buffer
        buffer += data
        counters = self.counters
        start = 0
        n = len(buffer)
        while start < n:
            if buffer[start] != 0xA5:
                next_sync = buffer.find(b"\xa5", start + 1)
                skipped = (next_sync if next_sync >= 0 else n) - start
                counters.skipped_bytes += skipped
                start += skipped
                continue
            if n - start < 2:
                break
            if buffer[start + 1] != 0x5A:
                counters.skipped_bytes += 1
                start += 1
                continue
            if n - start < 3:
                break
            if buffer[start + 2] != VERSION:
                counters.header_errors += 1
                counters.skipped_bytes += 1
                start += 1
                continue
            if n - start < HEADER_LEN:
                break
            length = buffer[start + 5]
            if length > MAX_PAYLOAD:
                counters.header_errors += 1
                counters.skipped_bytes += 1
                start += 1
                continue
            end = start + HEADER_LEN + length
            if n < end + CRC_LEN:
                break
            crc = crc16_ccitt_false(buffer[start + 2:end])
            if crc != buffer[end] | (buffer[end + 1] << 8):
                counters.crc_errors += 1
                counters.skipped_bytes += 1
                start += 1
                continue
            try:
                frames.append(_parse_payload(buffer[start + 3], buffer[start + 4],
                                             bytes(buffer[start + HEADER_LEN:end])))
            except FrameError:
                counters.rejected_frames += 1
            start = end + CRC_LEN
        del buffer[:start]
        return frames
