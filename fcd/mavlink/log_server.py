"""The log download protocol's shell on the I/O loop: the flight logs off the vehicle, as ArduPilot serves them.

The logs are the .tlog files of :class:`fcd.mavlink.tlog.FlightLog` (``FlightLog.logs``),
numbered from 1, the oldest first, as listed now:

LOG_REQUEST_LIST (start, end)
    One LOG_ENTRY per log in [start, end] (start 0: the first, end 0xFFFF: the last), with
    the number of logs, the last id, the log's start (its first record's time, UTC) and its
    size in bytes; with no logs, one LOG_ENTRY of id 0 and num_logs 0.
LOG_REQUEST_DATA (id, ofs, count)
    LOG_DATA of up to 90 bytes each from ``ofs``, until ``count`` bytes (0xFFFFFFFF: the whole
    log) or the end of the log; a request at or beyond the end is answered by one LOG_DATA
    of count 0, the end of file MAVProxy waits for.  A new request replaces the transfer
    under way; another link's is refused with "Log download in progress".  An unknown id
    ends the transfer.
LOG_ERASE
    Every log but the one being written is deleted.
LOG_REQUEST_END
    The transfer stops.

While armed, every request is ignored with one "Disarm for log download" (ArduPilot's
answer): the links' bandwidth is the flight's.  :data:`PACKETS_PER_TICK` LOG_DATA go out
per pass of the endpoint's loop (50 Hz), about 180 kB/s.  A log that cannot be read
(removed meanwhile) ends its transfer with a STATUSTEXT; nothing here raises into the links.
"""

from __future__ import annotations

import logging
import struct
from pathlib import Path

from fcd.mavlink.dialect import mavlink

__all__ = ["LogServer", "PACKETS_PER_TICK", "CHUNK_BYTES"]

log = logging.getLogger(__name__)

#: LOG_DATA's payload [bytes].
CHUNK_BYTES = 90
#: LOG_DATA sent per pass of the endpoint's loop.
PACKETS_PER_TICK = 40
_LAST_ID = 0xFFFF


def _started_utc_s(path: Path) -> int:
    """The time of a .tlog's first record [s since the epoch, UTC]; 0 if it has none."""
    with open(path, "rb") as file:
        stamp = file.read(8)
    return int(struct.unpack(">Q", stamp)[0] // 1_000_000) if len(stamp) == 8 else 0


class _Transfer:
    """One LOG_REQUEST_DATA under way: ``remaining`` bytes of log ``log_id`` from ``offset``, on ``link``."""

    def __init__(self, link, log_id: int, path: Path, offset: int, remaining: int) -> None:
        self.link, self.log_id, self.path, self.offset, self.remaining = link, log_id, path, offset, remaining
        self.file = open(path, "rb")
        self.file.seek(offset)

    def close(self) -> None:
        self.file.close()


class LogServer:
    """Serve the flight logs of ``endpoint``'s recorder (its :class:`~fcd.mavlink.tlog.FlightLog`; None: no logs).

    Parameters
    ----------
    endpoint : VehicleEndpoint
    """

    MESSAGES = frozenset({"LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_ERASE", "LOG_REQUEST_END"})

    def __init__(self, endpoint) -> None:
        self.endpoint = endpoint
        self._transfer: _Transfer | None = None
        self._warned_armed = False

    def _logs(self) -> list[Path]:
        recorder = self.endpoint.recorder
        return recorder.logs() if recorder is not None else []

    def on_message(self, link, message) -> None:
        out = self.endpoint.daemon.latest
        if out is not None and out.armed:
            if not self._warned_armed:
                self._warned_armed = True
                self.endpoint.statustext(mavlink.MAV_SEVERITY_ERROR, "Disarm for log download")
            return
        self._warned_armed = False
        kind = message.get_type()
        if kind == "LOG_REQUEST_LIST":
            self._list(link, int(message.start), int(message.end))
        elif kind == "LOG_REQUEST_DATA":
            self._request_data(link, int(message.id), int(message.ofs), int(message.count))
        elif kind == "LOG_ERASE":
            self._end()
            removed = self.endpoint.recorder.erase() if self.endpoint.recorder is not None else 0
            log.info("LOG_ERASE: %d flight logs removed", removed)
        else:
            self._end()

    # -- listing ----------------------------------------------------------------------------

    def _list(self, link, start: int, end: int) -> None:
        logs = self._logs()
        if not logs:
            self.endpoint.send(mavlink.MAVLink_log_entry_message(0, 0, 0, 0, 0), link)
            return
        last = min(len(logs) if end == _LAST_ID else end, len(logs))
        for log_id in range(max(start, 1), last + 1):
            path = logs[log_id - 1]
            try:
                entry = mavlink.MAVLink_log_entry_message(log_id, len(logs), last, _started_utc_s(path),
                                                          path.stat().st_size)
            except OSError as error:  # removed meanwhile: the next listing will not have it
                log.warning("flight log %s not listed: %s", path.name, error)
                continue
            self.endpoint.send(entry, link)

    # -- data -------------------------------------------------------------------------------

    def _request_data(self, link, log_id: int, offset: int, count: int) -> None:
        if self._transfer is not None and self._transfer.link is not link:
            self.endpoint.statustext(mavlink.MAV_SEVERITY_INFO, "Log download in progress")
            return
        self._end()
        logs = self._logs()
        if not 1 <= log_id <= len(logs):
            return
        path = logs[log_id - 1]
        try:
            size = path.stat().st_size
            self._transfer = _Transfer(link, log_id, path, offset, max(0, min(size - offset, count)))
        except OSError as error:
            self._unreadable(path, error)

    def tick(self) -> None:
        """Send the next LOG_DATA of the transfer under way (at most :data:`PACKETS_PER_TICK`)."""
        transfer = self._transfer
        for _ in range(PACKETS_PER_TICK):
            if transfer is None or self._transfer is not transfer:
                return
            try:
                data = transfer.file.read(min(CHUNK_BYTES, transfer.remaining))
            except OSError as error:
                self._unreadable(transfer.path, error)
                return
            self.endpoint.send(mavlink.MAVLink_log_data_message(transfer.log_id, transfer.offset, len(data),
                                                                data.ljust(CHUNK_BYTES, b"\0")), transfer.link)
            transfer.offset += len(data)
            transfer.remaining -= len(data)
            if len(data) < CHUNK_BYTES or transfer.remaining == 0:
                self._end()

    def _unreadable(self, path: Path, error: OSError) -> None:
        self._end()
        log.warning("flight log %s: %s", path, error)
        self.endpoint.statustext(mavlink.MAV_SEVERITY_WARNING,
                                 f"Log download: {path.name}: {error.strerror or error}")

    def _end(self) -> None:
        if self._transfer is not None:
            self._transfer.close()
            self._transfer = None

    def close(self) -> None:
        self._end()
