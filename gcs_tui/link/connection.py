"""One MAVLink link: the port, a reader thread, our heartbeat, the vehicles heard.

pymavlink does the framing and the dialect (ArduPilot's ``ardupilotmega``, MAVLink 2).
A reader thread blocks on the port and hands each message to the asyncio loop;
everything else (the state fold, the subscribers, the commands) runs on the loop.
When the port breaks (a TCP peer gone, a serial device unplugged) the reader
reopens it with a growing pause; a UDP listener simply waits for packets again.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import threading
import time
from dataclasses import dataclass
from typing import AsyncIterator, Callable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from gcs_tui.link.errors import LinkError, VehicleNotHeard  # noqa: E402
from gcs_tui.link.state import StatusTextAssembler, VehicleState  # noqa: E402

__all__ = ["MavlinkConnection", "HeardVehicle", "parse_address", "DEFAULT_ADDRESS", "HEARTBEAT_TIMEOUT_S"]

log = logging.getLogger(__name__)

#: QGroundControl's listening port: where fcd --sitl (and ArduPilot's SITL) send.
DEFAULT_ADDRESS = "udpin:0.0.0.0:14550"
#: A vehicle unheard for this long is lost [s] (MAVLink's and QGroundControl's 3 s).
HEARTBEAT_TIMEOUT_S = 3.0
#: Our own HEARTBEAT period [s]; fcd's GCS failsafe and ArduCopter's count on it.
HEARTBEAT_PERIOD_S = 1.0
#: MAV_COMP_ID_MISSIONPLANNER: the component id ground stations use.
GCS_COMPONENT = 190
_REOPEN_PAUSES_S = (0.2, 0.5, 1.0, 2.0)
#: Longest wait for the port to become readable between reads [s] (as pymavlink's own blocking read waits).
_READ_WAIT_S = 0.05
_GCS_TYPE = mavutil.mavlink.MAV_TYPE_GCS


def parse_address(address: str) -> tuple[str, dict]:
    """pymavlink's device string and options for one of our link strings.

    ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``
    or ``serial:DEVICE:BAUD``.

    Raises
    ------
    LinkError
        The string names no link we know, naming what is wrong.

    Examples
    --------
    >>> parse_address("serial:/dev/ttyUSB0:57600")
    ('/dev/ttyUSB0', {'baud': 57600})
    >>> parse_address("tcp:127.0.0.1:5760")
    ('tcp:127.0.0.1:5760', {})
    """
    kind, _, rest = address.partition(":")
    if kind == "serial":
        device, _, baud = rest.rpartition(":")
        if not device or not baud.isdigit():
            raise LinkError(f"{address!r}: a serial link is serial:DEVICE:BAUD")
        return device, {"baud": int(baud)}
    if kind in ("udpin", "udpout", "tcp", "tcpin"):
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise LinkError(f"{address!r}: a {kind} link is {kind}:HOST:PORT")
        return address, {}
    raise LinkError(f"{address!r}: the link must start with udpin:, udpout:, tcp:, tcpin: or serial:")


@dataclass
class HeardVehicle:
    """A system that sent a HEARTBEAT (the connection panel's list)."""

    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int
    heard_s: float


class Subscription:
    """Messages of some types as they arrive: ``async for m in subscription``.

    A subscriber that falls behind loses the oldest messages, never the link.
    """

    def __init__(self, owner: "MavlinkConnection", kinds: frozenset[str] | None, maxsize: int) -> None:
        self._owner, self.kinds = owner, kinds
        self._queue: asyncio.Queue = asyncio.Queue(maxsize)

    def _offer(self, m) -> None:
        if self.kinds is not None and m.get_type() not in self.kinds:
            return
        if self._queue.full():
            self._queue.get_nowait()
        self._queue.put_nowait(m)

    async def get(self, timeout_s: float | None = None):
        """The next message; raises ``asyncio.TimeoutError`` after ``timeout_s``."""
        return await asyncio.wait_for(self._queue.get(), timeout_s)

    async def first(self, wanted: Callable, timeout_s: float):
        """The first message for which ``wanted(m)`` holds within ``timeout_s``, or None."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                m = await self.get(left)
            except asyncio.TimeoutError:
                return None
            if wanted(m):
                return m
        return None

    def _forget_queued(self) -> None:
        """Drop what is waiting: it came from a vehicle that is no longer the target."""
        while not self._queue.empty():
            self._queue.get_nowait()

    def close(self) -> None:
        self._owner._subscribers.discard(self)

    def __enter__(self) -> "Subscription":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __aiter__(self) -> AsyncIterator:
        return self

    async def __anext__(self):
        return await self._queue.get()


class MavlinkConnection:
    """A MAVLink link to one vehicle (the first one heard unless ``target_system`` is given).

    Every vehicle heard on the link is listed in :attr:`vehicles`; :meth:`select`
    makes another of them the target.

    Parameters
    ----------
    address : str
        See :func:`parse_address`.
    target_system : int, optional
        The vehicle's system id; None takes the first vehicle heard.
    source_system : int
        Our system id (255, as ground stations use).
    heartbeat_timeout_s : float
        A vehicle unheard for this long is lost [s].
    clock : callable
        Monotonic seconds (the tests keep the default).
    """

    def __init__(self, address: str = DEFAULT_ADDRESS, target_system: int | None = None, source_system: int = 255,
                 heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S, clock: Callable[[], float] = time.monotonic) -> None:
        self.device, self._options = parse_address(address)
        self.address = address
        self.requested_system = target_system
        self.source_system = source_system
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.clock = clock
        self.state = VehicleState()
        self._statustexts = StatusTextAssembler()
        self.vehicles: dict[int, HeardVehicle] = {}
        self.port_error = ""
        self.reconnects = 0
        self._port = None
        self._send_lock = threading.Lock()
        self._subscribers: set[Subscription] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._reader: threading.Thread | None = None
        self._stopping = threading.Event()
        self._heartbeat_task: asyncio.Task | None = None

    # -- lifetime ---------------------------------------------------------------------------

    async def open(self) -> None:
        """Start the reader and our heartbeat; a vehicle not there yet is waited for, not an error."""
        if self._reader is not None:
            return
        self._loop = asyncio.get_running_loop()
        self._stopping.clear()
        self._reader = threading.Thread(target=self._read_forever, name=f"mavlink {self.address}", daemon=True)
        self._reader.start()
        self._heartbeat_task = asyncio.create_task(self._send_heartbeats())

    async def close(self) -> None:
        """Stop the reader and release the port."""
        self._stopping.set()
        if self._heartbeat_task is not None:
            self._heartbeat_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._heartbeat_task
            self._heartbeat_task = None
        if self._reader is not None:
            await asyncio.to_thread(self._reader.join, 2.0)
            self._reader = None
        self._close_port()

    @property
    def target_system(self) -> int | None:
        """The vehicle flown: the one selected or asked for, else the first heard (None before)."""
        return self.requested_system if self.requested_system is not None else self.state.system_id

    def select(self, system_id: int) -> bool:
        """Fly the vehicle ``system_id`` from now on; True when the target changed.

        The state starts afresh for it and the subscriptions, which stay open, deliver
        its messages only: what they held of the old target is dropped.  Commands,
        missions and parameters go to the new target from their next message on.
        Selecting the target again changes nothing.

        Raises
        ------
        VehicleNotHeard
            No HEARTBEAT came from ``system_id`` on this link.
        """
        if system_id == self.target_system:
            return False
        if system_id not in self.vehicles:
            raise VehicleNotHeard(system_id, tuple(sorted(self.vehicles)))
        self.requested_system = system_id
        self.state = VehicleState(system_id=system_id)
        self._statustexts = StatusTextAssembler()
        for subscriber in list(self._subscribers):
            subscriber._forget_queued()
        log.info("%s: flying system %d", self.address, system_id)
        return True

    def connected(self) -> bool:
        """The vehicle was heard within the heartbeat timeout."""
        return self.state.heartbeat_age_s(self.clock()) <= self.heartbeat_timeout_s

    # -- sending ----------------------------------------------------------------------------

    @property
    def mav(self):
        """pymavlink's encoder (``mav.command_long_encode(...)`` and the like)."""
        port = self._port
        if port is None:
            raise LinkError(f"{self.address}: not open" + (f" ({self.port_error})" if self.port_error else ""))
        return port.mav

    def send(self, message) -> None:
        """Send an encoded message (from :attr:`mav`'s ``*_encode``); raises LinkError when the port is down."""
        with self._send_lock:
            port = self._port
            if port is None:
                raise LinkError(f"{self.address}: not open" + (f" ({self.port_error})" if self.port_error else ""))
            try:
                port.mav.send(message)
            except OSError as e:
                raise LinkError(f"{self.address}: {e.strerror or e}") from e

    async def _send_heartbeats(self) -> None:
        while True:
            if self._port is not None:
                with contextlib.suppress(LinkError, AttributeError):
                    self.send(self._port.mav.heartbeat_encode(_GCS_TYPE, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                                              0, 0, mavutil.mavlink.MAV_STATE_ACTIVE))
            await asyncio.sleep(HEARTBEAT_PERIOD_S)

    # -- receiving --------------------------------------------------------------------------

    def subscribe(self, *kinds: str, maxsize: int = 1000) -> Subscription:
        """Messages of ``kinds`` (every type when none) from the target vehicle, from now on."""
        subscription = Subscription(self, frozenset(kinds) if kinds else None, maxsize)
        self._subscribers.add(subscription)
        return subscription

    def _open_port(self):
        return mavutil.mavlink_connection(self.device, source_system=self.source_system,
                                          source_component=GCS_COMPONENT, autoreconnect=False, **self._options)

    def _close_port(self) -> None:
        with self._send_lock:
            port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()

    def _read_forever(self) -> None:
        failures = 0
        while not self._stopping.is_set():
            if self._port is None:
                try:
                    port = self._open_port()
                except Exception as e:  # refused, no such device, busy: say so and try again
                    self.port_error = str(e) or type(e).__name__
                    pause = _REOPEN_PAUSES_S[min(failures, len(_REOPEN_PAUSES_S) - 1)]
                    failures += 1
                    self._stopping.wait(pause)
                    continue
                with self._send_lock:
                    self._port = port
                if failures or self.port_error:
                    self.reconnects += 1
                self.port_error, failures = "", 0
            try:
                # Read under the send lock, wait outside it: pymavlink's udpin adds each new sender to
                # the set its write() walks, and a send meanwhile raised "Set changed size during iteration".
                with self._send_lock:
                    m = self._port.recv_match(blocking=False)
                if m is None:
                    self._port.select(_READ_WAIT_S)
                    continue
            except Exception as e:  # the peer went away or the device vanished: reopen
                self.port_error = str(e) or type(e).__name__
                log.info("%s: %s; reopening", self.address, self.port_error)
                self._close_port()
                continue
            if m is not None and self._loop is not None:
                with contextlib.suppress(RuntimeError):  # the loop closed under us
                    self._loop.call_soon_threadsafe(self._dispatch, m)

    def _dispatch(self, m) -> None:
        kind = m.get_type()
        if kind == "BAD_DATA":
            return
        system_id, now = m.get_srcSystem(), self.clock()
        if kind == "HEARTBEAT" and m.type != _GCS_TYPE:
            self.vehicles[system_id] = HeardVehicle(system_id, m.get_srcComponent(), m.autopilot, m.type, now)
            if self.target_system is None and m.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID:
                self.state.system_id = system_id
        if system_id != self.target_system:
            return
        if kind == "STATUSTEXT":  # hand on only whole texts, the chunks of a long one joined
            whole = self._statustexts.feed(m)
            if whole is None:
                return
            m.text = whole
        self.state.system_id = system_id
        self.state.update(m, now)
        for subscriber in list(self._subscribers):
            subscriber._offer(m)
