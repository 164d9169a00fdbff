"""The vehicle's MAVLink endpoint: identity, routing to the protocol servers, and the telemetry streams.

It runs on the daemon's I/O loop and reaches the flight core only through
:meth:`fcd.daemon.runtime.Daemon.call`, so nothing it receives can delay a
control period.  As an ArduCopter-compatible quadrotor it sends HEARTBEAT at
1 Hz and at once after every mode or arming change, STATUSTEXT for the core's
events, and the streams of :mod:`fcd.mavlink.streams` built by
:mod:`fcd.mavlink.telemetry` at their rates.  Received messages go to:

* :mod:`fcd.mavlink.command_server`: COMMAND_LONG / COMMAND_INT (each with its
  COMMAND_ACK), SET_MODE, position targets, MANUAL_CONTROL and
  RC_CHANNELS_OVERRIDE, REQUEST_DATA_STREAM, TIMESYNC;
* :mod:`fcd.mavlink.params_server`: the parameter protocol (and FTP's NAK);
* :mod:`fcd.mavlink.mission_server`: the mission protocol;
* :class:`fcd.sensors.injection.InjectionSource`, when one is given: the injected
  sensors (HIL_SENSOR, HIL_GPS, GPS_INPUT, ATT_POS_MOCAP, VISION_POSITION_ESTIMATE);
* SETUP_SIGNING, here: the key is stored (:mod:`fcd.mavlink.signing`), outgoing
  frames are signed from then on, and with ``require`` every unsigned, badly
  signed or replayed message is dropped and counted before anything reads it.

A message for another system id (or another component, when it names one) is
not acted on, and counted; the links count the frames they could not parse.
A ground station counts as heard when its HEARTBEAT arrives (the GCS
failsafe's clock).
"""

from __future__ import annotations

import asyncio
import logging
import time

from fcd.flight.core import CoreOutput, VehicleStatus
from fcd.mavlink.command_server import FORCE_MAGIC, CommandServer
from fcd.mavlink.dialect import encoder, mavlink
from fcd.mavlink.ftp_server import FtpServer
from fcd.mavlink.links import Link, open_links
from fcd.mavlink.log_server import LogServer
from fcd.mavlink.mission_server import MissionServer
from fcd.mavlink.params_server import ParamServer
from fcd.mavlink.signing import (UNSIGNED_ALLOWED, SignatureChecker, SigningCounters, Verdict, load_key,
                                 signing_timestamp, store_key)
from fcd.mavlink.streams import StreamSchedule
from fcd.mavlink.telemetry import BUILDERS, host_battery
from fcd.modes import MODE_NUMBERS
from fcd.sensors.injection import MESSAGES as INJECTED_MESSAGES

__all__ = ["VehicleEndpoint", "FORCE_MAGIC", "STATUS_PERIOD_S", "LOOP_PERIOD_S"]

log = logging.getLogger(__name__)

#: A STATUSTEXT is cut after this many 50-byte chunks.
STATUSTEXT_MAX_CHUNKS = 4
#: What the flight log records of the messages received (the commands and pilot input a ground station sent) ...
RECORDED_RECEIVED = frozenset({
    "COMMAND_LONG", "COMMAND_INT", "MANUAL_CONTROL", "SET_MODE", "PARAM_SET", "MISSION_COUNT", "MISSION_ITEM_INT",
    "MISSION_ITEM", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET"})
#: ... and of those sent (the vehicle's answers; PARAM_VALUE also for each change, RECORD_CHANGES_PERIOD_S).
RECORDED_SENT = frozenset({"COMMAND_ACK", "PARAM_VALUE", "MISSION_ACK", "MISSION_ITEM_REACHED"})
#: How often parameter changes are looked for while a flight log is open [s].
RECORD_CHANGES_PERIOD_S = 1.0
#: How often the vehicle status (home, pre-arm checks) is fetched from the control thread [s].
STATUS_PERIOD_S = 0.5
#: The endpoint's loop period [s].
LOOP_PERIOD_S = 0.02
_ANY_COMPONENT = (0, 1)


class VehicleEndpoint:
    """Serve ``links`` for ``daemon``.

    Parameters
    ----------
    daemon : Daemon
    links : list of str
        Link strings (:mod:`fcd.daemon.config`).
    system_id : int
    mission_path : Path, optional
        The mission store an accepted upload is written to.
    signing_key_path : Path, optional
        Where SETUP_SIGNING's key is kept (None: signing is not offered).
    signing_require : bool
        Once a key exists, drop unsigned, badly signed and replayed messages (RADIO_STATUS excepted).
    sensor_injection : InjectionSource, optional
        Where injected sensor messages go (None: they are ignored).

    Attributes
    ----------
    foreign_messages : int
        Messages addressed to another system or component, not acted on.
    signing_counters : SigningCounters
        Messages the signing check dropped, by reason.
    handler_errors : int
        Messages whose handling failed (a bug; logged once per message type).
    """

    def __init__(self, daemon, links: list[str], system_id: int = 1, mission_path=None, signing_key_path=None,
                 signing_require: bool = False, sensor_injection=None) -> None:
        self.daemon = daemon
        self.sensor_injection = sensor_injection
        self.link_specs = links
        self.system_id = system_id
        self.mav = encoder(system_id, 1)
        self.links: list[Link] = []
        self._links_open = False
        self.schedule = StreamSchedule()
        self.status: VehicleStatus | None = None
        self._gcs_heard = False
        self._last_state: tuple | None = None
        self._statustext_id = 0
        self._status_due_s = 0.0
        self._status_pending = False
        self.foreign_messages = 0
        self.handler_errors = 0
        self._failed_kinds: set[str] = set()
        #: The flight log (:class:`fcd.mavlink.tlog.FlightLog`) that records what crosses the links, or None.
        self.recorder = None
        self._recorded_log = None  # the log the parameters and mission were last written into
        self._changes_due_s = 0.0
        self.commands = CommandServer(self)
        self.params = ParamServer(self)
        self.mission = MissionServer(self, mission_path)
        self.logs = LogServer(self)
        self.ftp = FtpServer(self)
        self.signing_key_path = signing_key_path
        self.signing_require = signing_require
        self.signing_counters = SigningCounters()
        self._checker: SignatureChecker | None = None
        if signing_key_path is not None and (key := load_key(signing_key_path)) is not None:
            self._use_key(key)
            log.info("MAVLink signing on (key from the store)%s", ", required" if signing_require else "")

    @property
    def commands_received(self) -> int:
        return self.commands.commands_received

    @property
    def bad_frames(self) -> int:
        """Frames the links dropped (bad CRC, truncated, unknown id, garbage)."""
        return sum(link.bad_frames for link in self.links)

    # -- receiving --------------------------------------------------------------------------

    def _for_us(self, message) -> bool:
        target = getattr(message, "target_system", getattr(message, "target", 0))  # MANUAL_CONTROL: target
        component = getattr(message, "target_component", 0)
        return target in (0, self.system_id) and component in _ANY_COMPONENT

    def _signature_ok(self, message) -> bool:
        verdict = self._checker.check(bytes(message.get_msgbuf()))
        if verdict == Verdict.SIGNED:
            self.signing_counters.accepted_signed += 1
            return True
        if not self.signing_require or message.get_msgId() in UNSIGNED_ALLOWED:
            return True
        counters = self.signing_counters
        if verdict == Verdict.UNSIGNED:
            counters.unsigned += 1
        elif verdict == Verdict.REPLAYED:
            counters.replayed += 1
        else:
            counters.bad_signature += 1
        return False

    def _use_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        signing = self.mav.signing
        if key is None:
            signing.secret_key, signing.sign_outgoing, self._checker = None, False, None
            return
        signing.secret_key, signing.sign_outgoing, signing.link_id = key, True, 0
        signing.timestamp = max(signing.timestamp, signing_timestamp(), int(initial_timestamp))
        self._checker = SignatureChecker(key)

    async def _setup_signing(self, message) -> None:
        key = bytes(message.secret_key)
        if self.signing_key_path is None:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, "signing is not configured (no signing.key_path)")
            return
        try:
            await asyncio.get_running_loop().run_in_executor(None, store_key, self.signing_key_path, key)
        except (OSError, ValueError) as error:
            log.error("signing key not stored: %s", getattr(error, "strerror", None) or error)
            self.statustext(mavlink.MAV_SEVERITY_ERROR, "signing key not stored")
            return
        enabled = any(key)
        self._use_key(key if enabled else None, message.initial_timestamp)
        log.info("MAVLink signing %s by SETUP_SIGNING", "on" if enabled else "off")  # never the key
        self.statustext(mavlink.MAV_SEVERITY_INFO, f"signing {'on' if enabled else 'off'}")

    def on_message(self, link: Link, message) -> None:
        """Route one received message; a handler's failure is logged and counted, never raised into the link."""
        try:
            self._route(link, message)
        except Exception as error:  # a bug met by some input: the daemon keeps flying and says so once per kind
            self._contain(message.get_type(), error)

    def _route(self, link: Link, message) -> None:
        if self._checker is not None and not self._signature_ok(message):
            return
        kind = message.get_type()
        if kind == "SETUP_SIGNING":
            if self._for_us(message):
                asyncio.ensure_future(self._setup_signing(message))
            return
        if kind == "HEARTBEAT":
            if message.type == mavlink.MAV_TYPE_GCS:
                self._gcs_heard = True
            return
        if not self._for_us(message):
            self.foreign_messages += 1
            return
        if self.recorder is not None and kind in RECORDED_RECEIVED:
            self.recorder.packet(message.get_msgbuf())
        if kind in CommandServer.MESSAGES:
            self.commands.on_message(link, message)
        elif kind in ParamServer.MESSAGES:
            self.params.on_message(link, message)
        elif kind in MissionServer.MESSAGES:
            self.mission.on_message(link, message)
        elif kind in LogServer.MESSAGES:
            self.logs.on_message(link, message)
        elif kind in FtpServer.MESSAGES:
            self.ftp.on_message(link, message)
        elif kind in INJECTED_MESSAGES and self.sensor_injection is not None:
            self.sensor_injection.offer(message)

    # -- sending ----------------------------------------------------------------------------

    def send(self, message, link: Link | None = None) -> None:
        """Send ``message`` on ``link``, or on every link."""
        packet = message.pack(self.mav)
        for out in (link,) if link is not None else self.links:
            out.send(packet)
        if self.recorder is not None and message.get_type() in RECORDED_SENT:
            self.recorder.packet(packet)

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT; a text longer than 50 bytes goes as MAVLink 2 chunks (one id, chunk_seq 0, 1, ...)."""
        data = text.encode()[:STATUSTEXT_MAX_CHUNKS * 50]
        if len(data) <= 50:
            self.send(mavlink.MAVLink_statustext_message(int(severity), data))
            return
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        for seq, start in enumerate(range(0, len(data), 50)):
            self.send(mavlink.MAVLink_statustext_message(int(severity), data[start:start + 50], self._statustext_id,
                                                         seq))

    @staticmethod
    def clock_ns() -> int:
        """The vehicle's clock for TIMESYNC [ns]."""
        return time.monotonic_ns()

    def build(self, name: str):
        """The message ``name`` for the latest period, or None (nothing to report yet)."""
        out = self.daemon.latest
        if out is None:
            return None
        if name == "MISSION_CURRENT":
            return self.mission.current_message(out)
        if name == "COMPONENT_METADATA":
            return self.ftp.component_metadata_message(out)
        if name == "HEARTBEAT":
            return self._heartbeat_message(out)
        builder = BUILDERS.get(name)
        return builder(out, self.status, self.daemon.core.projection) if builder else None

    def _heartbeat_message(self, out: CoreOutput | None):
        armed = bool(out and out.armed)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED \
            | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        mode = MODE_NUMBERS[out.mode] if out else 0
        state = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                 base, mode, state, 3)

    def _telemetry(self, out: CoreOutput, now: float) -> None:
        projection = self.daemon.core.projection
        for name in self.schedule.interval_s:
            if name in ("HEARTBEAT", "MISSION_CURRENT") or not self.schedule.due(name, now):
                continue
            message = BUILDERS[name](out, self.status, projection)
            if message is not None:
                self.send(message)
            if name == "BATTERY_STATUS" and (host := host_battery()) is not None:
                self.send(host)
        self.mission.telemetry(out, now, self.schedule.due("MISSION_CURRENT", now))

    async def fresh_status(self) -> VehicleStatus:
        """The vehicle status taken now on the control thread (also kept as :attr:`status`)."""
        self.status = await asyncio.wrap_future(self.daemon.call(self.daemon.core.status))
        if self.recorder is not None:
            self.recorder.status = self.status
        return self.status

    async def _refresh_status(self) -> None:
        try:
            await self.fresh_status()
        finally:
            self._status_pending = False

    def adopt_links(self, links: list[Link]) -> None:
        """Serve ``links``, opened already (:func:`fcd.mavlink.links.open_links`), instead of opening its own."""
        for link in links:
            link.on_message = self.on_message
        self.links = list(links)
        self._links_open = True

    async def run(self) -> None:
        """Open the links (unless :meth:`adopt_links` gave them), then send and forward until cancelled.

        A link that cannot be opened raises :class:`~fcd.mavlink.links.LinkError`.
        """
        if not self._links_open:
            self.adopt_links(await open_links(self.link_specs, self.on_message))
        try:
            while True:
                await asyncio.sleep(LOOP_PERIOD_S)
                try:
                    self._tick(time.monotonic())
                except Exception as error:  # a builder's bug: this tick's telemetry is lost, not the link
                    self._contain("telemetry", error)
        finally:
            c = self.signing_counters
            log.info("mavlink: received %d, bad frames %d, for others %d, dropped unsigned %d, bad signature %d, "
                     "replayed %d, handler errors %d", sum(link.received for link in self.links), self.bad_frames,
                     self.foreign_messages, c.unsigned, c.bad_signature, c.replayed, self.handler_errors)
            self.commands.close()
            self.params.close()
            self.mission.close()
            self.logs.close()
            self.ftp.close()
            for link in self.links:
                link.close()

    def _tick(self, now: float) -> None:
        """One pass of the links' loop: the GCS heard, the status fetched, HEARTBEAT, mission progress, streams."""
        if self._gcs_heard:
            self._gcs_heard = False
            core, hardware = self.daemon.core, self.daemon.hardware
            self.daemon.call(lambda: core.gcs_heard(hardware.now_s()))
        if now >= self._status_due_s and not self._status_pending:
            self._status_due_s, self._status_pending = now + STATUS_PERIOD_S, True
            asyncio.ensure_future(self._refresh_status())
        out = self.daemon.latest
        state = (out.mode, out.armed) if out else None
        if state != self._last_state or self.schedule.due("HEARTBEAT", now):
            self._last_state = state
            self.schedule.sent("HEARTBEAT", now)
            self.send(self._heartbeat_message(out))
        self.mission.tick(now)
        self.commands.tick(now, self.status)
        self.logs.tick()
        if out is not None:
            self._telemetry(out, now)
        self._feed_recorder(now)

    def _feed_recorder(self, now: float) -> None:
        """Into a flight log just begun, every parameter and the mission; after, each second, what changed."""
        recorder = self.recorder
        if recorder is None or not recorder.open:
            return
        if recorder.path != self._recorded_log:
            self._recorded_log, self._changes_due_s = recorder.path, now + RECORD_CHANGES_PERIOD_S
            asyncio.ensure_future(self._record_snapshot(recorder))
        elif now >= self._changes_due_s:
            self._changes_due_s = now + RECORD_CHANGES_PERIOD_S
            asyncio.ensure_future(self._record_task(self.params.record(recorder, changes_only=True)))

    async def _record_snapshot(self, recorder) -> None:
        await self._record_task(self.params.record(recorder, changes_only=False))
        await self._record_task(self._record_mission(recorder))

    async def _record_mission(self, recorder) -> None:
        for message in await self.mission.log_messages():
            recorder.message(message)

    async def _record_task(self, task) -> None:
        """Await a recording task; its failure is contained (the log misses it, the links do not)."""
        try:
            await task
        except Exception as error:
            self._contain("flight log", error)

    def _contain(self, kind: str, error: Exception) -> None:
        """A handler's or builder's failure: counted in :attr:`handler_errors`, logged once per kind."""
        self.handler_errors += 1
        if kind not in self._failed_kinds:
            self._failed_kinds.add(kind)
            log.error("handling %s failed", kind, exc_info=error)

    def on_event(self, event: tuple) -> None:
        """A core event (t_s, severity, text) goes out as STATUSTEXT."""
        _, severity, text = event
        self.statustext(int(severity), text)
