"""The ESC gateway: its wire format (:mod:`fcd.gateway.codec`) and the serial link to it.

:mod:`fcd.gateway.codec` is pure and is what ``protocols/esc_gateway.md`` specifies;
:mod:`fcd.gateway.link` drives a serial port (a USB serial device or a pty) with it,
without blocking; :mod:`fcd.gateway.driver` is the daemon's driver on top of it (the host
state machine, reconnection, battery telemetry) and the :class:`~fcd.flight.hardware.Hardware`
that sends the motors through the gateway.
"""

from fcd.gateway.codec import (
    Ack,
    Arm,
    Disarm,
    Frame,
    FrameError,
    FrameType,
    Led,
    MotorCommand,
    Ping,
    StatusFlags,
    StreamDecoder,
    Telemetry,
    decode_frame,
    encode,
)

__all__ = [
    "Ack",
    "Arm",
    "Disarm",
    "Frame",
    "FrameError",
    "FrameType",
    "Led",
    "MotorCommand",
    "Ping",
    "StatusFlags",
    "StreamDecoder",
    "Telemetry",
    "decode_frame",
    "encode",
]
