"""The parameter protocol's shell on the I/O loop: PARAM_REQUEST_LIST / _READ, PARAM_SET.

The wire table and its encodings are :mod:`fcd.mavlink.params_protocol`; values
are read as one snapshot taken on the control thread (:meth:`Daemon.call`), and
sets go through :class:`fcd.daemon.parameter_service.ParameterService` (checked,
re-designed off the control path when needed, stored atomically).  Every set is
answered by a PARAM_VALUE broadcast on every link: the new value, or the old one
with a STATUSTEXT saying why the set was refused.  The same parameters as one
file, ``@PARAM/param.pck`` over MAVLink FTP, are :mod:`fcd.mavlink.ftp_server`'s.
"""

from __future__ import annotations

import asyncio
import logging

from fcd.daemon.parameter_service import ParameterService
from fcd.mavlink.dialect import mavlink
from fcd.mavlink.params_protocol import ParamRefusal, ParamTable, ParamValue

__all__ = ["ParamServer", "LIST_BURST"]

log = logging.getLogger(__name__)

#: PARAM_VALUEs sent back to back during a list before yielding the loop for a moment.
LIST_BURST = 20
#: The pause between bursts [s]: keeps a radio's buffer and the other links' telemetry going.
LIST_PAUSE_S = 0.002


class ParamServer:
    """Serve the parameters of ``endpoint``'s daemon.

    Parameters
    ----------
    endpoint : VehicleEndpoint
    """

    MESSAGES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})

    def __init__(self, endpoint) -> None:
        self.endpoint = endpoint
        daemon = endpoint.daemon
        self.daemon = daemon
        self.service: ParameterService = getattr(daemon, "parameters", None) or ParameterService(daemon, None)
        self.wire = ParamTable(daemon.core.params.table, endpoint.system_id)
        self.refused_sets = 0
        self._tasks: set[asyncio.Task] = set()
        self._logged: dict[str, float] = {}  # the wire values the flight log holds

    def on_message(self, link, message) -> None:
        kind = message.get_type()
        if kind == "PARAM_REQUEST_LIST":
            task = self._list(link)
        elif kind == "PARAM_REQUEST_READ":
            task = self._read(link, message)
        else:
            task = self._set(message)
        future = asyncio.ensure_future(task)
        self._tasks.add(future)
        future.add_done_callback(self._done)

    def _done(self, future: asyncio.Future) -> None:
        self._tasks.discard(future)
        if not future.cancelled() and future.exception() is not None:  # a bug: say so, keep serving
            log.error("parameter protocol task failed", exc_info=future.exception())

    async def current_values(self) -> dict:
        """The declared parameters' values, taken on the control thread."""
        params = self.daemon.core.params
        return await asyncio.wrap_future(self.daemon.call(params.values))

    @staticmethod
    def _message(value: ParamValue):
        return mavlink.MAVLink_param_value_message(value.name.encode(), value.value, value.param_type, value.count,
                                                   value.index)

    def _send(self, value: ParamValue, link=None) -> None:
        self.endpoint.send(self._message(value), link)

    async def record(self, recorder, changes_only: bool) -> None:
        """Every PARAM_VALUE into ``recorder`` (the flight log), or with ``changes_only`` those changed since."""
        values = self.wire.values(await self.current_values())
        if not changes_only:
            self._logged = {}
        for value in values:
            if self._logged.get(value.name) != value.value:
                self._logged[value.name] = value.value
                recorder.message(self._message(value))

    async def _list(self, link) -> None:
        values = await self.current_values()
        for i, value in enumerate(self.wire.values(values)):
            self._send(value, link)
            if i % LIST_BURST == LIST_BURST - 1:
                await asyncio.sleep(LIST_PAUSE_S)

    async def _read(self, link, m) -> None:
        index = int(m.param_index)
        if index < 0:
            name = _text(m.param_id)
            index = self.wire.index_of(name)
            if index is None:
                self.endpoint.statustext(mavlink.MAV_SEVERITY_WARNING, f"{name}: no such parameter")
                return
        elif index >= len(self.wire):
            self.endpoint.statustext(mavlink.MAV_SEVERITY_WARNING,
                                     f"parameter index {index} outside 0..{len(self.wire) - 1}")
            return
        self._send(self.wire.value(index, await self.current_values()), link)

    async def _set(self, m) -> None:
        name = _text(m.param_id)
        index = self.wire.index_of(name)
        reason = ""
        try:
            internal, value = self.wire.decode_set(name, float(m.param_value))
        except ParamRefusal as refusal:
            reason = str(refusal)
        else:
            outcome = await self.service.set(internal, value)
            reason = outcome.reason if not outcome.ok else ""
        values = await self.current_values()
        entry = self.wire.entries[index] if index is not None else None
        if reason and entry is not None and entry.read_only \
                and self.wire.value(index, values).value == float(m.param_value):
            reason = ""  # setting a read-only entry to the value it has: nothing to refuse
        if reason:
            self.refused_sets += 1
            log.warning("PARAM_SET %s = %r refused: %s", name, m.param_value, reason)
            self.endpoint.statustext(mavlink.MAV_SEVERITY_WARNING, reason)
        if index is not None:
            self._send(self.wire.value(index, values))

    async def set_by_command(self, name: str, value):
        """Set declared parameter ``name`` for a command (DO_FENCE_ENABLE), stored and announced.

        Returns the service's outcome; an accepted change goes out as a PARAM_VALUE to every
        link, so that ground stations' parameter lists follow it.
        """
        outcome = await self.service.set(name, value)
        if outcome.ok:
            values = await self.current_values()
            for index, entry in enumerate(self.wire.entries):
                if entry.internal == name:
                    self._send(self.wire.value(index, values))
        return outcome

    def close(self) -> None:
        for task in list(self._tasks):
            task.cancel()


def _text(value) -> str:
    if isinstance(value, (bytes, bytearray)):
        value = value.decode("ascii", "replace")
    return value.split("\0", 1)[0]
