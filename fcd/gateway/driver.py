"""The daemon's ESC gateway driver: the host state machine of ``protocols/esc_gateway.md``.

:class:`GatewayDriver` owns one :class:`~fcd.gateway.link.GatewayLink` at a time
and never waits on it: :meth:`GatewayDriver.send` writes what the port takes
(a motor frame every control period, arm and disarm when the armed flag
changes) and :meth:`GatewayDriver.poll` reads what has arrived.  Both are called
from the control thread, once per period, and cost a few system calls.

Host states (``protocols/esc_gateway.md``, "Host state machine"):

==========  ==============================================  ====================================
state       does                                            leaves when
==========  ==============================================  ====================================
CONNECTING  opens the device every ``reopen_interval_s``,   a valid frame arrives: LINKED
            pings every ``ping_interval_s``
LINKED      motor frame every period; ARM / DISARM resent   no valid frame for ``link_timeout_s``:
            every ``resend_interval_s`` until acknowledged  LOST; the device fails: CONNECTING
LOST        keeps sending and reading                       a valid frame: LINKED
==========  ==============================================  ====================================

The runtime's gateway failsafe (``FS_GW_TIMEOUT``, :mod:`fcd.flight.failsafe`)
watches :attr:`GatewayDriver.heard_s`, the time of the last valid frame from the
gateway; LOST is the driver's own, earlier, report of the same silence.

:class:`GatewayHardware` composes the driver with a sensor source into the
daemon's :class:`~fcd.flight.hardware.Hardware`: sensors from the source (the
SITL plant, or real drivers), motors and battery through the gateway.

Examples
--------
::

    driver = GatewayDriver("/dev/ttyACM0")
    hardware = GatewayHardware(sensors, driver)   # sensors: read(), now_s(), close()
"""

from __future__ import annotations

import enum
import logging
import math
import time
from typing import Callable, Optional, Protocol

import numpy as np
import serial

from fcd.capabilities import KnowsPlantTruth, ReportsSensorFaults, has_capability
from fcd.gateway.codec import PULSE_MIN_US, Ack, FrameType, StatusFlags, Telemetry, pulse_us_of_command
from fcd.gateway.link import DEFAULT_BAUDRATE, GatewayLink
from fcd.messages import BatterySample, SensorSample

__all__ = ["LINK_TIMEOUT_S", "LinkState", "GatewayDriver", "GatewayHardware", "SampleFeed"]

log = logging.getLogger(__name__)

#: No valid frame from the gateway for this long is a lost link [s]: three telemetry periods (20 Hz).
LINK_TIMEOUT_S = 0.15


class LinkState(enum.Enum):
    """The host's view of the link (protocols/esc_gateway.md)."""

    CONNECTING = "connecting"
    LINKED = "linked"
    LOST = "lost"


class GatewayDriver:
    """The host end of the gateway link, one period at a time, never blocking.

    Parameters
    ----------
    device : str
        The serial device (``/dev/ttyACM0``, a ``/dev/serial/by-id/...`` link, a pty).
    baudrate : int
        Line rate [baud] (115200, the gateway's).
    clock : callable
        Time [s] for every timeout here and for :attr:`heard_s`: the monotonic
        clock on the vehicle, simulated time in SITL.
    link_timeout_s : float
        Gateway silence that is a lost link [s], 0.15..5 (default
        :data:`LINK_TIMEOUT_S`, three telemetry periods).
    ping_interval_s : float
        Ping interval while connecting [s], 0.01..5 (0.1).
    resend_interval_s : float
        Resend interval of an unacknowledged arm or disarm [s], 0.01..5 (0.1).
    reopen_interval_s : float
        Interval between attempts to open a missing device [s], 0.01..60 (0.2).
    open_link : callable
        ``(device, baudrate) -> GatewayLink``; tests may wrap it.

    Attributes
    ----------
    state : LinkState
    heard_s : float
        When a valid frame last came from the gateway [s of ``clock``]; the
        creation time before the first.
    telemetry : Telemetry or None
        The newest telemetry.
    """

    def __init__(self, device: str, baudrate: int = DEFAULT_BAUDRATE, clock: Callable[[], float] = time.monotonic,
                 link_timeout_s: float = LINK_TIMEOUT_S, ping_interval_s: float = 0.1,
                 resend_interval_s: float = 0.1, reopen_interval_s: float = 0.2,
                 open_link: Callable[[str, int], GatewayLink] = GatewayLink) -> None:
        for name, value, low, high in (("link_timeout_s", link_timeout_s, 0.15, 5.0),
                                       ("ping_interval_s", ping_interval_s, 0.01, 5.0),
                                       ("resend_interval_s", resend_interval_s, 0.01, 5.0),
                                       ("reopen_interval_s", reopen_interval_s, 0.01, 60.0)):
            if not low <= value <= high:
                raise ValueError(f"{name} = {value!r} is invalid: allowed {low}..{high}")
        self.device = device
        self.baudrate = baudrate
        self._clock = clock
        self.link_timeout_s = link_timeout_s
        self.ping_interval_s = ping_interval_s
        self.resend_interval_s = resend_interval_s
        self.reopen_interval_s = reopen_interval_s
        self._open_link = open_link
        self._link: Optional[GatewayLink] = None
        self.state = LinkState.CONNECTING
        self.heard_s = clock()
        self.telemetry: Optional[Telemetry] = None
        self._next_open_s = -math.inf
        self._warned_missing = False
        self._next_ping_s = -math.inf
        self._want_armed = False
        self._pending: Optional[tuple[FrameType, int]] = None  # an arm or disarm waiting for its ack
        self._pending_sent_s = -math.inf
        self._closed_counters = {"crc_errors": 0, "header_errors": 0, "rejected_frames": 0, "skipped_bytes": 0}
        #: Times the device was opened, and lost (an unplug, a write or read error).
        self.connects = 0
        self.disconnects = 0
        #: Gateway failsafes seen in telemetry (FAILSAFE set anew), and gateway restarts (uptime going back).
        self.gateway_failsafes = 0
        self.gateway_restarts = 0
        self._closed_motor_frames_dropped = 0  # over the links already closed; counters() adds the open one's

    # -- the link's life ----------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        """The device is open."""
        return self._link is not None

    def _now(self) -> float:
        return self._clock()

    def _try_open(self, now: float) -> None:
        if now < self._next_open_s:
            return
        self._next_open_s = now + self.reopen_interval_s
        try:
            self._link = self._open_link(self.device, self.baudrate)
        except (serial.SerialException, OSError) as error:
            if not self._warned_missing:  # once per absence, not every attempt
                self._warned_missing = True
                log.warning("gateway %s: cannot open (%s); retrying every %g s", self.device, error,
                            self.reopen_interval_s)
            return
        self._warned_missing = False
        self.connects += 1
        self._next_ping_s = -math.inf
        self.state = LinkState.CONNECTING
        log.info("gateway %s: open, connecting", self.device)

    def _retire(self) -> Optional[GatewayLink]:
        """Close the link, keeping its counts in the driver's totals."""
        link, self._link = self._link, None
        if link is not None:
            for name, value in link.counters.as_dict().items():
                self._closed_counters[name] += value
            self._closed_motor_frames_dropped += link.motor_frames_dropped
            try:
                link.close()
            except (serial.SerialException, OSError):
                pass
        return link

    def _drop(self, error: Exception) -> None:
        if self._retire() is None:
            return
        self.disconnects += 1
        self.state = LinkState.CONNECTING
        self._next_open_s = self._now() + self.reopen_interval_s
        log.warning("gateway %s: lost the device (%s); reconnecting", self.device, error)

    # -- one period ---------------------------------------------------------------------------

    def poll(self) -> list[SensorSample]:
        """Read what the gateway sent; returns a :class:`BatterySample` for each telemetry frame.

        Opens the device when it is missing (at most every ``reopen_interval_s``),
        and moves between LINKED and LOST on the link timeout.
        """
        now = self._now()
        if self._link is None:
            self._try_open(now)
            if self._link is None:
                return []
        try:
            frames = self._link.poll()
        except (serial.SerialException, OSError) as error:
            self._drop(error)
            return []
        samples: list[SensorSample] = []
        for frame in frames:
            if isinstance(frame, Telemetry):
                samples.append(self._on_telemetry(now, frame))
            elif isinstance(frame, Ack):
                if self._pending is not None and (frame.acked_type, frame.acked_sequence) == self._pending:
                    self._pending = None
            else:
                continue  # a host frame echoed back: valid on the wire, not the gateway's
            if self.state is not LinkState.LINKED:
                log.info("gateway %s: linked", self.device)
                self.state = LinkState.LINKED
            self.heard_s = now
        if self.state is LinkState.LINKED and now - self.heard_s > self.link_timeout_s:
            log.warning("gateway %s: silent for %.2f s: link lost", self.device, now - self.heard_s)
            self.state = LinkState.LOST
        return samples

    def _on_telemetry(self, now: float, frame: Telemetry) -> BatterySample:
        previous = self.telemetry
        if previous is not None:
            if frame.uptime_ms < previous.uptime_ms and previous.uptime_ms - frame.uptime_ms < 2**31:
                self.gateway_restarts += 1
                log.warning("gateway %s: restarted (uptime %d ms)%s", self.device, frame.uptime_ms,
                            ", by its watchdog" if frame.flags & StatusFlags.WATCHDOG_RESET else "")
            if frame.flags & StatusFlags.FAILSAFE and not previous.flags & StatusFlags.FAILSAFE:
                self.gateway_failsafes += 1
                log.warning("gateway %s: its failsafe tripped (no motor frame for 100 ms)", self.device)
        self.telemetry = frame
        return BatterySample(now, frame.battery_mv / 1000.0, math.nan)

    def send(self, motor_commands: np.ndarray, armed: bool) -> None:
        """This period's motor frame, after an arm or disarm frame when ``armed`` changed.

        Parameters
        ----------
        motor_commands : array of 4 float
            Thesis motor commands, 0..255 (clipped; NaN stops that motor).
        armed : bool
            False sends the minimum pulse on every output, whatever the commands,
            and disarms the gateway.
        """
        link = self._link
        if link is None:
            return  # nothing reaches the gateway: its own failsafe holds the outputs at the minimum
        now = self._now()
        try:
            if self.state is LinkState.CONNECTING and now >= self._next_ping_s:
                self._next_ping_s = now + self.ping_interval_s
                link.ping()
            self._follow_armed(link, now, bool(armed))
            pulses = [pulse_us_of_command(float(c)) for c in motor_commands] if armed else [PULSE_MIN_US] * 4
            link.send_motor(pulses)
        except (serial.SerialException, OSError) as error:
            self._drop(error)

    def _follow_armed(self, link: GatewayLink, now: float, armed: bool) -> None:
        """Arm or disarm the gateway to match ``armed``; resend until acknowledged, and again when
        its telemetry disagrees (it tripped its failsafe or restarted while the host still flies)."""
        if armed != self._want_armed:
            self._want_armed = armed
        elif now - self._pending_sent_s < self.resend_interval_s:
            return
        elif self._pending is None:
            t = self.telemetry
            if t is None or bool(t.flags & StatusFlags.ARMED) == armed:
                return
            if armed:
                log.warning("gateway %s: not armed while flying (flags 0x%02x): re-arming", self.device,
                            int(t.flags))
        sequence = link.arm() if armed else link.disarm()
        self._pending = (FrameType.ARM if armed else FrameType.DISARM, sequence)
        self._pending_sent_s = now

    def counters(self) -> dict[str, int]:
        """What the driver threw away from the gateway's stream since it started, and its link events.

        Returns
        -------
        dict
            ``crc_errors``, ``header_errors``, ``rejected_frames``, ``skipped_bytes``
            (the decoder's, over every connection), ``motor_frames_dropped``,
            ``connects``, ``disconnects``, ``gateway_failsafes``, ``gateway_restarts``.
        """
        totals = dict(self._closed_counters)
        dropped = self._closed_motor_frames_dropped
        if self._link is not None:
            for name, value in self._link.counters.as_dict().items():
                totals[name] += value
            dropped += self._link.motor_frames_dropped
        return {**totals, "motor_frames_dropped": dropped, "connects": self.connects,
                "disconnects": self.disconnects, "gateway_failsafes": self.gateway_failsafes,
                "gateway_restarts": self.gateway_restarts}

    def close(self) -> None:
        """Disarm the gateway and stop every output (best effort), then close the device."""
        link = self._link
        if link is not None:
            try:
                link.disarm()
                link.send_motor([PULSE_MIN_US] * 4)
                link.poll()  # flushes what the port did not take at once
            except (serial.SerialException, OSError):
                pass
            self._retire()


class SampleFeed(Protocol):
    """Where :class:`GatewayHardware` takes sensor samples from: the SITL plant's sensors, or the real
    devices' :class:`fcd.sensors.hub.SourceHub` (each device a :class:`fcd.sensors.source.SensorSource`)."""

    def read(self) -> list[SensorSample]:
        """The samples that arrived since the last call."""

    def now_s(self) -> float:
        """The source's clock [s]."""

    def close(self) -> None:
        """Release the source."""


class GatewayHardware(KnowsPlantTruth, ReportsSensorFaults):
    """The daemon's hardware with the motors and the battery behind the ESC gateway.

    Parameters
    ----------
    sensors : SampleFeed
        IMU, barometer, GNSS, ... samples; its clock is the daemon's.
    driver : GatewayDriver
        Built with ``clock=sensors.now_s``.

    Notes
    -----
    The flight core cannot tell this from :class:`sitl.hardware.SitlHardware`:
    the same :class:`~fcd.flight.hardware.Hardware` calls, with battery samples
    that come from the gateway's telemetry and a ``gateway_heard_s`` that stops
    when it falls silent.
    """

    def __init__(self, sensors: SampleFeed, driver: GatewayDriver) -> None:
        self.sensors = sensors
        self.driver = driver

    def read(self) -> list[SensorSample]:
        samples = self.sensors.read()
        return samples + self.driver.poll()

    def write(self, motor_commands: np.ndarray, armed: bool) -> None:
        self.driver.send(motor_commands, armed)

    def now_s(self) -> float:
        return self.sensors.now_s()

    def gateway_heard_s(self) -> float:
        return self.driver.heard_s

    def truth(self):
        """In SITL, the plant's :class:`~fcd.messages.PlantTruth` (None on a vehicle).

        :class:`~fcd.flight.hardware.KnowsPlantTruth` when its sensor source is.
        """
        return self.sensors.truth() if has_capability(self.sensors, KnowsPlantTruth) else None

    def sensor_faults(self) -> dict[str, str]:
        """What the sensor sources report by sensor kind (empty when the sensors report nothing).

        :class:`~fcd.flight.hardware.ReportsSensorFaults` when its sensor source is.
        """
        return self.sensors.sensor_faults() if has_capability(self.sensors, ReportsSensorFaults) else {}

    def close(self) -> None:
        try:
            self.driver.close()
        finally:
            self.sensors.close()
