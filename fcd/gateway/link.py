"""The serial link to the ESC gateway: frames out without blocking, decoded frames in.

A thin shell around :mod:`fcd.gateway.codec` and a pyserial port (a USB serial
device such as ``/dev/ttyACM0``, or a pty such as the simulated gateway's). Nothing
here waits: :meth:`GatewayLink.poll` returns whatever has arrived, and a frame the
port cannot take at once waits in a small backlog that the next call flushes.
The daemon's I/O thread calls it; timeouts and reconnection are the daemon's.

Examples
--------
::

    with GatewayLink("/dev/ttyACM0") as link:
        link.arm()
        link.send_motor((1000, 1000, 1000, 1000))   # every control period
        for frame in link.poll():                   # Telemetry and Ack frames
            ...
"""

from __future__ import annotations

import errno
import os
import time
from typing import Callable, Optional, Sequence

import serial

from fcd.gateway.codec import (Ack, Arm, DecoderCounters, Disarm, Frame, Led, MotorCommand, Ping,
                               StreamDecoder, Telemetry, encode)

__all__ = ["DEFAULT_BAUDRATE", "GatewayLink"]

#: The gateway's UART rate (protocols/esc_gateway.md).
DEFAULT_BAUDRATE = 115200


class GatewayLink:
    """One open serial port to the gateway.

    Parameters
    ----------
    device : str
        Path of the serial device or pty.
    baudrate : int
        Line rate [baud]; the gateway speaks 115200. A pty ignores it.
    max_backlog_bytes : int
        Bytes allowed to wait for the port, 16..4096 (default 64: four motor
        frames, 5.6 ms of line time). A motor frame that would go beyond it is
        dropped and counted in :attr:`motor_frames_dropped`, because a late motor
        command is worse than a missing one; other frames always queue.
    clock : callable
        Monotonic time [s] for :attr:`last_frame_s`; ``time.monotonic`` by default.

    Raises
    ------
    serial.SerialException
        When the device cannot be opened, or is already open elsewhere.

    Notes
    -----
    Every method may raise ``serial.SerialException`` when the device fails or
    disappears (a USB unplug, the simulated gateway exiting); the link is then
    unusable, and the caller opens a new one when the device is back.
    """

    def __init__(self, device: str, baudrate: int = DEFAULT_BAUDRATE, max_backlog_bytes: int = 64,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not 16 <= max_backlog_bytes <= 4096:
            raise ValueError(f"max_backlog_bytes = {max_backlog_bytes!r} is invalid: allowed 16..4096")
        self._serial = serial.Serial(device, baudrate, timeout=0, write_timeout=0, exclusive=True)
        self._decoder = StreamDecoder()
        self._backlog = bytearray()
        self._max_backlog = max_backlog_bytes
        self._sequence = 0
        self._clock = clock
        self._last_gateway_sequence: Optional[int] = None
        self.device = device
        #: Motor frames not sent because the port was not taking bytes.
        self.motor_frames_dropped = 0
        #: Gateway frames missing from its sequence, as seen here.
        self.gateway_frames_dropped = 0
        #: The newest telemetry, or None before the first.
        self.last_telemetry: Optional[Telemetry] = None
        #: Monotonic time [s] of the last valid frame from the gateway, or None.
        self.last_frame_s: Optional[float] = None

    @property
    def counters(self) -> DecoderCounters:
        """What the decoder threw away from the gateway's stream (CRC, header, rejected, skipped)."""
        return self._decoder.counters

    @property
    def backlog_bytes(self) -> int:
        """Bytes waiting for the port."""
        return len(self._backlog)

    def _next_sequence(self) -> int:
        sequence = self._sequence
        self._sequence = (sequence + 1) % 256
        return sequence

    def _flush(self) -> None:
        # pyserial's own write spins on EAGAIN even with write_timeout=0; the port's
        # descriptor is non-blocking, so write to it directly.
        while self._backlog:
            try:
                written = os.write(self._serial.fileno(), self._backlog)
            except BlockingIOError:
                return
            except OSError as error:
                if error.errno == errno.EINTR:
                    continue
                raise serial.SerialException(f"{self.device}: write failed: {error}") from error
            del self._backlog[:written]

    def _send(self, frame: Frame) -> int:
        self._backlog += encode(frame)
        self._flush()
        return frame.sequence

    def send_motor(self, pulse_us: Sequence[int]) -> Optional[int]:
        """Queue a motor frame and write what the port takes.

        Parameters
        ----------
        pulse_us : sequence of 4 int
            Pulse widths of M1..M4 [us], each 1000..2000.

        Returns
        -------
        int or None
            The frame's sequence, 0..255, or None when it was dropped because the
            backlog was full.
        """
        self._flush()
        frame = MotorCommand(self._sequence, tuple(pulse_us))  # checks the range first
        if len(self._backlog) + 16 > self._max_backlog:
            self.motor_frames_dropped += 1
            return None
        self._next_sequence()
        return self._send(frame)

    def arm(self) -> int:
        """Send an arm frame; returns its sequence, which the gateway's Ack echoes."""
        return self._send(Arm(self._next_sequence()))

    def disarm(self) -> int:
        """Send a disarm frame; returns its sequence."""
        return self._send(Disarm(self._next_sequence()))

    def set_led(self, on: bool) -> int:
        """Send an LED frame (pin 13 on or off); returns its sequence."""
        return self._send(Led(self._next_sequence(), on))

    def ping(self) -> int:
        """Send a ping; returns its sequence, for matching the Ack's ``acked_sequence``."""
        return self._send(Ping(self._next_sequence()))

    def poll(self) -> list[Frame]:
        """Flush the backlog and return every frame that has arrived, without waiting.

        Returns
        -------
        list of Frame
            :class:`~fcd.gateway.codec.Telemetry` and :class:`~fcd.gateway.codec.Ack`
            frames in arrival order (any valid frame, in fact: the gateway sends
            only these two).
        """
        self._flush()
        data = self._serial.read(4096)
        if not data:
            return []
        frames = self._decoder.feed(data)
        if frames:
            self.last_frame_s = self._clock()
        for frame in frames:
            if isinstance(frame, (Telemetry, Ack)):
                if self._last_gateway_sequence is not None:
                    self.gateway_frames_dropped += (frame.sequence - self._last_gateway_sequence - 1) % 256
                self._last_gateway_sequence = frame.sequence
            if isinstance(frame, Telemetry):
                self.last_telemetry = frame
        return frames

    def fileno(self) -> int:
        """The port's descriptor, for select() or an event loop's reader."""
        return self._serial.fileno()

    def close(self) -> None:
        """Close the port (what is still in the backlog is lost)."""
        self._serial.close()

    def __enter__(self) -> "GatewayLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
