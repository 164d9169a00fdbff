"""What the three GNSS sources share: one reader thread, one queue, one loss watch, one reconnection.

A GNSS source is a byte stream (gpsd's TCP socket, a receiver's serial port) and a
pure decoder that turns bytes into :class:`fcd.messages.GnssSample`.  This module is
the thin threaded shell around the decoders of :mod:`fcd.sensors.gnss.gpsd`,
:mod:`fcd.sensors.gnss.nmea` and :mod:`fcd.sensors.gnss.ubx`:

Reader thread
    :class:`StreamGnssSource` opens its :class:`Transport` on its own daemon thread,
    reads whatever arrives (each read waits at most ``READ_TIMEOUT_S``, so a
    :meth:`~StreamGnssSource.close` is noticed within that), hands the bytes to the
    decoder with the arrival time on the source's clock, and appends the samples to
    a bounded deque.  :meth:`~StreamGnssSource.poll` only drains that deque: it
    never blocks and never raises.
Reconnection
    A device that cannot be opened, or a stream that ends or fails, closes the
    connection and retries after a :class:`Backoff` delay (0.25 s doubling up to
    2 s, reset by a successful open), for ever, so gpsd restarting or a receiver
    re-plugged comes back by itself.  Each new connection starts the decoder afresh
    (a partial line or frame of the old one is dropped); its error count carries on.
Loss
    :class:`FixWatch` is the pure loss rule: the source is healthy only while the
    last sample with a fix (``fix_type`` >= 2) is at most ``loss_timeout_s`` old
    (parameter ``GNSS_LOSS_S``, default :data:`DEFAULT_LOSS_TIMEOUT_S` = 1.5 s: a
    1 Hz receiver may miss half a period of jitter and no more).  A status taken
    ``loss_timeout_s`` after the last fix already reports the loss, so the loss is
    detected at most ``loss_timeout_s`` after the last fix arrived, in whatever
    clock the caller's ``now_s`` and the samples share (monotonic by default).
Accuracy
    :attr:`GnssSample.h_acc_m` is the horizontal accuracy as a u-blox receiver and
    Android report it and as :class:`fcd.estimation.kalman.KalmanConfig` reads it:
    a radius of about 68 % (the DRMS, sqrt(sigma_N^2 + sigma_E^2)); ``v_acc_m`` is
    the vertical 1-sigma.  :func:`horizontal_accuracy_m` makes it from per-axis
    sigmas; each decoder says how it gets those from its protocol.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from typing import Callable, Protocol

from fcd.errors import ParameterError
from fcd.messages import GnssSample
from fcd.params.registry import declare
from fcd.sensors.queue import SampleQueue
from fcd.sensors.source import SourceStatus

__all__ = ["DEFAULT_LOSS_TIMEOUT_S", "READ_TIMEOUT_S", "MIN_FIX_TYPE", "GnssDecoder", "Transport", "Connection",
           "TcpTransport", "SerialTransport", "Backoff", "FixWatch", "LineDecoder", "StreamGnssSource", "horizontal_accuracy_m",
           "check_loss_timeout_s", "DEFAULT_UERE_M", "check_uere_m"]

log = logging.getLogger(__name__)

#: The loss bound's default [s]: no fix for longer than this and the source is unhealthy.
DEFAULT_LOSS_TIMEOUT_S = 1.5
declare("GNSS_LOSS_S", float, DEFAULT_LOSS_TIMEOUT_S, "s", 0.2, 10.0,
        "A GNSS source without a fix for longer than this reports the loss (its health bit).", group="restart")

#: Longest a reader waits in one read [s]: how soon it notices close().
READ_TIMEOUT_S = 0.1
#: Smallest fix type that counts as a fix (MAVLink GPS_FIX_TYPE: 2 = 2D).
MIN_FIX_TYPE = 2
#: Samples kept for the next poll; a source not polled for this many fixes drops the oldest.
QUEUE_SAMPLES = 64


def check_loss_timeout_s(loss_timeout_s: float) -> float:
    """``loss_timeout_s`` as a float if it is a number in 0.2..10 s, else :class:`ParameterError`."""
    if isinstance(loss_timeout_s, bool) or not isinstance(loss_timeout_s, (int, float)) \
            or not (math.isfinite(loss_timeout_s) and 0.2 <= loss_timeout_s <= 10.0):
        raise ParameterError("loss_timeout_s", loss_timeout_s, "a number in 0.2..10 s")
    return float(loss_timeout_s)


#: Assumed 1-sigma user range error [m] that turns DOPs into accuracies when a receiver reports none.
DEFAULT_UERE_M = 2.5


def check_uere_m(uere_m: float) -> float:
    """``uere_m`` as a float if it is a number in 0.1..50 m, else :class:`ParameterError`."""
    if isinstance(uere_m, bool) or not isinstance(uere_m, (int, float)) or not 0.1 <= uere_m <= 50.0:
        raise ParameterError("uere_m", uere_m, "a number in 0.1..50 m")
    return float(uere_m)


def horizontal_accuracy_m(sigma_north_m: float, sigma_east_m: float) -> float:
    """The horizontal accuracy (DRMS, about a 68 % radius) [m] from per-axis 1-sigma errors [m].

    Examples
    --------
    >>> horizontal_accuracy_m(3.0, 4.0)
    5.0
    """
    return math.hypot(sigma_north_m, sigma_east_m)


class LineDecoder:
    """The framing of the text protocols (gpsd's JSON, NMEA): newline-terminated lines, one decoded at a time.

    A subclass implements ``_line(line, t_s)`` returning a sample or None (and
    counting its own refusals in :attr:`errors`).  A partial line waits for the
    next :meth:`feed`; one longer than ``max_line_bytes`` without a newline is
    garbage: dropped and counted in :attr:`errors`.

    Examples
    --------
    >>> class Echo(LineDecoder):
    ...     def _line(self, line, t_s):
    ...         return (t_s, line)
    >>> d = Echo(16)
    >>> d.feed(b"$A*00\\r\\n$B", 1.0), d.feed(b"*01\\n\\n", 2.0)
    ([(1.0, b'$A*00')], [(2.0, b'$B*01')])
    >>> d.feed(b"x" * 17, 3.0), d.errors, d.last_refused
    ([], 1, b'xxxxxxxxxxxxxxxxx')
    """

    def __init__(self, max_line_bytes: int) -> None:
        self.max_line_bytes = max_line_bytes
        self.errors = 0
        self.last_refused = b""  # the last line refused (at most 200 bytes), to say what it was
        self._rest = b""

    def _refuse(self, line: bytes) -> None:
        """Count ``line`` in :attr:`errors` and keep it (shortened) as :attr:`last_refused`."""
        self.errors += 1
        self.last_refused = line[:200]

    def reset(self) -> None:
        """Forget a partial line (a new connection)."""
        self._rest = b""

    def feed(self, data: bytes, t_s: float) -> list:
        """The samples of the lines completed by ``data``, stamped ``t_s``, oldest first."""
        *lines, rest = (self._rest + data).split(b"\n")
        if len(rest) > self.max_line_bytes:
            self._refuse(rest)
            rest = b""
        self._rest = rest
        out = []
        for raw in lines:
            line = raw.strip()
            if line:
                sample = self._line(line, t_s)
                if sample is not None:
                    out.append(sample)
        return out

    def _line(self, line: bytes, t_s: float):
        raise NotImplementedError


class GnssDecoder(Protocol):
    """A pure decoder: bytes in, samples out; counts what it refused."""

    #: Lines, frames or reports refused (corrupt, bad checksum, impossible values) since construction.
    errors: int

    def feed(self, data: bytes, t_s: float) -> list[GnssSample]:
        """Decode ``data`` that arrived at ``t_s``; the samples completed by it, oldest first."""

    def reset(self) -> None:
        """Forget a partial line or frame (a new connection starts)."""


class Connection(Protocol):
    """One open byte stream."""

    def read(self) -> bytes:
        """What arrived, waiting at most :data:`READ_TIMEOUT_S`; b'' when nothing did. Raises OSError when gone."""

    def close(self) -> None:
        """Release the device or socket."""


class Transport(Protocol):
    """Where a source's bytes come from; ``open`` raises OSError when the device is not there."""

    #: Where, for a status line ("gpsd 127.0.0.1:2947", "/dev/ttyAMA0").
    where: str

    def open(self) -> Connection:
        """Open the stream (and say what the peer needs to start sending)."""


class _Connection:
    """An open stream as two functions: ``read`` (bytes, b'' after a quiet READ_TIMEOUT_S) and ``close``."""

    def __init__(self, read: Callable[[], bytes], close: Callable[[], None]) -> None:
        self.read, self.close = read, close


def _socket_reader(sock: socket.socket) -> Callable[[], bytes]:
    def read() -> bytes:
        try:
            data = sock.recv(4096)
        except (socket.timeout, BlockingIOError):
            return b""
        if not data:
            raise ConnectionResetError("closed by the peer")
        return data
    return read


class TcpTransport:
    """A TCP stream; ``greeting`` is sent once connected (gpsd's ?WATCH).

    Parameters
    ----------
    host : str
    port : int
        1..65535.
    greeting : bytes
        Sent right after connecting.
    connect_timeout_s : float
        Longest a connection attempt waits [s].
    """

    def __init__(self, host: str, port: int, greeting: bytes = b"", connect_timeout_s: float = 1.0) -> None:
        if isinstance(port, bool) or not isinstance(port, int) or not 0 < port < 65536:
            raise ParameterError("port", port, "an integer in 1..65535")
        self.host, self.port, self.greeting = host, port, greeting
        self.connect_timeout_s = connect_timeout_s
        self.where = f"{host}:{port}"

    def open(self) -> Connection:
        sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
        try:
            sock.settimeout(READ_TIMEOUT_S)
            if self.greeting:
                sock.sendall(self.greeting)
        except OSError:
            sock.close()
            raise
        return _Connection(_socket_reader(sock), sock.close)


def _serial_reader(port) -> Callable[[], bytes]:
    import serial

    def read() -> bytes:
        try:
            return port.read(max(1, port.in_waiting))
        except serial.SerialException as error:  # unplugged: pyserial's own exception, an OSError for us
            raise OSError(str(error)) from None
    return read


class SerialTransport:
    """A serial port (a GNSS receiver's UART or USB CDC), read with pyserial.

    Parameters
    ----------
    port : str
        The device ("/dev/ttyAMA0", "/dev/ttyACM0", a pty in tests).
    baud : int
        Line rate [bit/s], 1200..4000000 (u-blox default 9600 or 38400).
    greeting : bytes
        Written once the port is open, at every (re)open (a receiver's configuration).
    """

    def __init__(self, port: str, baud: int = 9600, greeting: bytes = b"") -> None:
        if isinstance(baud, bool) or not isinstance(baud, int) or not 1200 <= baud <= 4_000_000:
            raise ParameterError("baud", baud, "an integer in 1200..4000000 bit/s")
        self.port, self.baud, self.greeting = port, baud, greeting
        self.where = port

    def open(self) -> Connection:
        import serial

        try:
            handle = serial.Serial(self.port, self.baud, timeout=READ_TIMEOUT_S, write_timeout=1.0)
            if self.greeting:
                handle.write(self.greeting)
        except (serial.SerialException, ValueError) as error:
            raise OSError(str(error)) from None
        return _Connection(_serial_reader(handle), handle.close)


class Backoff:
    """Reconnection delays: ``initial_s``, doubling at each failure, at most ``max_s``; reset on success.

    Examples
    --------
    >>> b = Backoff(0.25, 2.0)
    >>> [b.next_s() for _ in range(6)]
    [0.25, 0.5, 1.0, 2.0, 2.0, 2.0]
    >>> b.reset(); b.next_s()
    0.25
    """

    def __init__(self, initial_s: float = 0.25, max_s: float = 2.0) -> None:
        if not (0.0 < initial_s <= max_s):
            raise ParameterError("initial_s", initial_s, "0 < initial_s <= max_s")
        self.initial_s, self.max_s = initial_s, max_s
        self._next_s = initial_s

    def next_s(self) -> float:
        """The delay before the next attempt [s]."""
        delay = self._next_s
        self._next_s = min(self.max_s, delay * 2.0)
        return delay

    def reset(self) -> None:
        """A connection succeeded: start again from ``initial_s``."""
        self._next_s = self.initial_s


class FixWatch:
    """The loss rule, pure: is the last fix at most ``loss_timeout_s`` old at ``now_s``?

    Examples
    --------
    >>> w = FixWatch(1.5)
    >>> w.reason(0.0)
    'no fix yet'
    >>> w.seen(10.0, 3); w.reason(11.5)
    ''
    >>> w.reason(11.6)
    'no fix for 1.6 s (bound 1.5 s)'
    """

    def __init__(self, loss_timeout_s: float = DEFAULT_LOSS_TIMEOUT_S) -> None:
        self.loss_timeout_s = check_loss_timeout_s(loss_timeout_s)
        self.last_fix_s: float | None = None

    def seen(self, t_s: float, fix_type: int) -> None:
        """A sample with ``fix_type`` arrived at ``t_s``."""
        if fix_type >= MIN_FIX_TYPE and (self.last_fix_s is None or t_s > self.last_fix_s):
            self.last_fix_s = t_s

    def reason(self, now_s: float) -> str:
        """'' while the fix is fresh, otherwise one line naming the loss."""
        if self.last_fix_s is None:
            return "no fix yet"
        age_s = now_s - self.last_fix_s
        if age_s > self.loss_timeout_s:
            return f"no fix for {age_s:.1f} s (bound {self.loss_timeout_s:g} s)"
        return ""


class StreamGnssSource:
    """A :class:`fcd.sensors.source.SensorSource` reading ``transport`` through ``decoder`` on its own thread.

    Parameters
    ----------
    name : str
        For logs and STATUSTEXT.
    transport : Transport
    decoder : GnssDecoder
    loss_timeout_s : float
        The loss bound [s], 0.2..10 (``GNSS_LOSS_S``).
    clock : callable
        The samples' clock [s]; the default monotonic clock is the daemon's ``now_s``.
    backoff : Backoff, optional
        Reconnection delays (default 0.25 s doubling to 2 s).

    Attributes
    ----------
    connections : int
        Successful opens since start (1 + reconnections).
    """

    def __init__(self, name: str, transport: Transport, decoder: GnssDecoder,
                 loss_timeout_s: float = DEFAULT_LOSS_TIMEOUT_S, clock: Callable[[], float] = time.monotonic,
                 backoff: Backoff | None = None) -> None:
        self.name, self.transport, self.decoder, self.clock = name, transport, decoder, clock
        self._watch = FixWatch(loss_timeout_s)
        self._backoff = backoff or Backoff()
        self._queue = SampleQueue(QUEUE_SAMPLES)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._connected = False
        self._absent_reason = "not started"
        self._samples = 0
        self.connections = 0

    @property
    def dropped(self) -> int:
        """Samples dropped because nobody polled (the queue keeps :data:`QUEUE_SAMPLES`)."""
        return self._queue.dropped

    @property
    def loss_timeout_s(self) -> float:
        """The loss bound [s]."""
        return self._watch.loss_timeout_s

    # -- the SensorSource interface ---------------------------------------------------------

    def start(self) -> None:
        """Start the reader thread; a missing device is a status, not an error."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._absent_reason = f"connecting to {self.transport.where}"
        self._thread = threading.Thread(target=self._run, name=f"fcd-{self.name}", daemon=True)
        self._thread.start()

    def poll(self, now_s: float) -> list[GnssSample]:
        """The samples that arrived since the last call, oldest first (never blocks)."""
        return self._queue.drain()

    def status(self, now_s: float) -> SourceStatus:
        """Present while connected; healthy while the last fix is at most ``loss_timeout_s`` old."""
        errors = self.decoder.errors
        if not self._connected:
            return SourceStatus(now_s, False, False, f"{self.name}: {self._absent_reason}", self._samples, errors)
        reason = self._watch.reason(now_s)
        return SourceStatus(now_s, True, not reason, f"{self.name}: {reason}" if reason else "", self._samples,
                            errors)

    def close(self) -> None:
        """Stop the reader (within :data:`READ_TIMEOUT_S` plus a connection attempt) and close the device."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=2.0)

    # -- the reader thread ------------------------------------------------------------------

    def _deliver(self, samples: list[GnssSample]) -> None:
        self._queue.put(samples)
        for sample in samples:
            self._watch.seen(sample.t_s, sample.fix_type)
        self._samples += len(samples)

    def _run(self) -> None:
        stop = self._stop
        while not stop.is_set():
            try:
                connection = self.transport.open()
            except Exception as error:  # OSError: the device is not there; anything else is logged, then retried
                if not isinstance(error, OSError):
                    log.exception("%s: opening %s failed", self.name, self.transport.where)
                self._absent_reason = f"{self.transport.where}: {getattr(error, 'strerror', None) or error}"
                stop.wait(self._backoff.next_s())
                continue
            self._backoff.reset()
            self.decoder.reset()
            self.connections += 1
            self._connected = True
            try:
                while not stop.is_set():
                    data = connection.read()
                    if data:
                        self._deliver(self.decoder.feed(data, self.clock()))
            except OSError as error:
                self._absent_reason = f"{self.transport.where}: {getattr(error, 'strerror', None) or error}"
            except Exception:  # a decoder bug met by some input: reconnect and say so, never kill the reader
                log.exception("%s: reader failed; reconnecting", self.name)
                self._absent_reason = "reader failed (a bug, logged); reconnecting"
            finally:
                self._connected = False
                connection.close()
            stop.wait(self._backoff.next_s())
        self._absent_reason = "closed"
