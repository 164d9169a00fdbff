"""The configured sensor sources behind one call per period: what :class:`fcd.gateway.driver.GatewayHardware` reads.

:class:`SourceHub` starts each :class:`~fcd.sensors.source.SensorSource`,
drains them all in :meth:`SourceHub.read` (each ``poll`` only empties its
queue, so the period never waits on a device), and reports their health by
sensor kind in :meth:`SourceHub.sensor_faults` for the flight core
(:meth:`fcd.flight.core.FlightCore.step`).  :func:`make_sources` builds the
sources of a ``[sensors]`` config.
"""

from __future__ import annotations

import logging
import time
from typing import Callable

from fcd.capabilities import ReportsSensorFaults, has_capability
from fcd.messages import SensorSample
from fcd.sensors.source import ReportsFaultsByKind

__all__ = ["SourceHub", "make_sources", "make_gnss_source", "injection_source"]

log = logging.getLogger(__name__)


class SourceHub(ReportsSensorFaults):
    """Several sources read as one (module docstring).

    Parameters
    ----------
    sources : list of SensorSource
    clock : callable
        The daemon's clock [s] (monotonic; simulated time in SITL).
    """

    def __init__(self, sources: list, clock: Callable[[], float] = time.monotonic) -> None:
        self.sources = list(sources)
        self.clock = clock
        self._started = False
        #: Polls that raised, per source name (on the control thread: counted, logged once, never raised).
        self.poll_failures: dict[str, int] = {}

    def start(self) -> None:
        for source in self.sources:
            source.start()
        self._started = True

    def now_s(self) -> float:
        return self.clock()

    def read(self) -> list[SensorSample]:
        """Every sample that arrived since the last call, from every source."""
        if not self._started:
            self.start()
        now = self.clock()
        samples: list[SensorSample] = []
        for source in self.sources:
            try:
                samples.extend(source.poll(now))
            except Exception as error:  # a source's bug: its sensors go stale (a sensor fault), the period goes on
                self.poll_failures[source.name] = self.poll_failures.get(source.name, 0) + 1
                if self.poll_failures[source.name] == 1:
                    log.error("sensor source %s: poll failed; counting the others", source.name, exc_info=error)
        return samples

    def sensor_faults(self) -> dict[str, str]:
        """Unhealthy sensor kinds and why, as the sources see them (a vanished device, no fix, ...)."""
        now = self.clock()
        out: dict[str, str] = {}
        for source in self.sources:
            if has_capability(source, ReportsFaultsByKind):
                for kind, reason in source.faults(now).items():
                    out.setdefault(kind, reason)
                continue
            status = source.status(now)
            if not status.healthy:  # a source judged whole: a GNSS receiver
                out.setdefault("gnss", status.reason or f"{source.name} unhealthy")
        return out

    def close(self) -> None:
        for source in self.sources:
            try:
                source.close()
            except OSError as error:  # closing must not stop the others from closing
                log.warning("closing %s: %s", source.name, error)


def injection_source(sources: list):
    """The MAVLink injection source among ``sources`` (the endpoint feeds it), or None."""
    from fcd.sensors.injection import InjectionSource

    return next((s for s in sources if isinstance(s, InjectionSource)), None)


def make_gnss_source(gnss: dict, clock: Callable[[], float] = time.monotonic):
    """The GNSS source of a ``[sensors.gnss]`` table, or None for ``kind = "none"``."""
    kind = gnss["kind"]
    if kind == "none":
        return None
    if kind == "gpsd":
        from fcd.sensors.gnss.gpsd import GpsdSource

        return GpsdSource(gnss["host"], gnss["port"], clock=clock)
    if kind == "nmea":
        from fcd.sensors.gnss.nmea import NmeaSource

        return NmeaSource(gnss["device"], gnss["baud"], clock=clock)
    from fcd.sensors.gnss.ubx import UbxSource

    return UbxSource(gnss["device"], gnss["baud"], clock=clock)


def make_sources(sensors: dict, clock: Callable[[], float] = time.monotonic, simulated_clock: bool = False,
                 iio_root: str | None = None, iio_dev_root: str | None = None) -> list:
    """The sources a ``[sensors]`` config names (IIO devices, GNSS, MAVLink injection); ``iio_*`` override the
    IIO paths (SITL's tree)."""
    from fcd.sensors.iio import IioSource

    iio = sensors["iio"]
    sources: list = []
    if iio["devices"]:
        sources.append(IioSource(iio_root or iio["root"], iio["devices"], iio_dev_root or iio["dev_root"],
                                 iio["rotation"], iio["sampling_frequency_hz"], iio["buffered"], clock=clock,
                                 simulated_clock=simulated_clock, stuck_after_s=1.0 if sensors["stuck_check"] else 0.0))
    gnss = make_gnss_source(sensors["gnss"], clock)
    if gnss is not None:
        sources.append(gnss)
    if sensors["injection"]:
        from fcd.sensors.injection import InjectionSource

        sources.append(InjectionSource(clock=clock))
    return sources
