"""The interface every real sensor source implements.

A source owns its device (a serial port, a socket, a sysfs directory) and reads it
without ever blocking the control period: a source whose device is slow or bursty
reads it on its own thread or I/O task and hands the samples over through a queue;
:meth:`SensorSource.poll` only drains what has arrived.  A missing, silent or
misbehaving device never raises out of :meth:`poll`: :meth:`status` says what is
wrong in one line, and the source recovers by itself when the device comes back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from fcd.messages import SensorSample

__all__ = ["SensorSource", "SourceStatus", "ReportsFaultsByKind"]


@dataclass(frozen=True, slots=True)
class SourceStatus:
    """What a source knows about its device at ``t_s``.

    Attributes
    ----------
    t_s : float
    present : bool
        The device or service is there (opened, connected).
    healthy : bool
        Present and delivering plausible samples at its expected rate.
    reason : str
        Empty when healthy; otherwise one line naming the problem (shown in
        STATUSTEXT and in a refused arming).
    samples : int
        Samples delivered since start.
    errors : int
        Corrupt frames, checksum failures and implausible samples dropped since start.
    """

    t_s: float
    present: bool
    healthy: bool
    reason: str = ""
    samples: int = 0
    errors: int = 0


class SensorSource(Protocol):
    """One sensor device or service, read without blocking."""

    #: Short name for logs and STATUSTEXT ("gpsd", "nmea", "iio:mpu9250", ...).
    name: str

    def start(self) -> None:
        """Open the device and start any reader; a missing device is a status, not an error."""

    def poll(self, now_s: float) -> list[SensorSample]:
        """The samples that arrived since the last call, oldest first (never blocks)."""

    def status(self, now_s: float) -> SourceStatus:
        """The source's health at ``now_s`` (monotonic clock, as the samples' ``t_s``)."""

    def close(self) -> None:
        """Stop the reader and release the device."""


@runtime_checkable
class ReportsFaultsByKind(Protocol):
    """A capability of a source of several sensor kinds (an IIO board): its health kind by kind.

    A source without it is judged whole by :meth:`SensorSource.status`, as the GNSS it is.
    """

    def faults(self, now_s: float) -> dict[str, str]:
        """Unhealthy sensor kinds ('gyro', 'baro', ...) of this source at ``now_s`` and why."""
