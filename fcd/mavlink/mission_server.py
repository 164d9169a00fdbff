"""The mission protocol's shell on the I/O loop: uploads, downloads, clear, set current, progress.

The protocol's state is :mod:`fcd.mavlink.mission_protocol`; this class moves
messages in and out of it, writes a checked mission to the mission store
(:mod:`fcd.mission.store`) off the loop, and then asks the flight core (through
:meth:`Daemon.call`) to take it: a mission the store cannot keep is answered
MAV_MISSION_ERROR with a STATUSTEXT, and the core's mission stays as it was.  It keeps the I/O side's copy of the
stored mission, so a download never reaches into the flight core.  One upload
runs at a time per list: a second ground station's MISSION_COUNT is DENIED while one is
under way (the same station's restarts it).

The geofence and rally lists (mission_type 1 and 2, :data:`FENCE` and :data:`RALLY`)
go through the same code, each with its own upload, its own store beside the
mission's (:func:`fcd.mission.store.list_store_path`) and its own core method
(``set_fence``, ``set_rally``); they have no home item, no current item and no
progress.  Any other mission_type is answered UNSUPPORTED (a download: a count of 0).
"""

from __future__ import annotations

import asyncio
import logging
import time
from pathlib import Path

from fcd.mavlink.dialect import mavlink
from fcd.mavlink.mission_protocol import (FENCE, LISTS, MISSION, RALLY, Failed, Finished, MissionList,
                                          MissionRefusal, MissionResult, RequestItem, UploadSession, WireItem,
                                          check_mission, home_to_wire, item_to_wire)
from fcd.mission.items import MissionItem
from fcd.mission.store import list_store_path, save_mission

__all__ = ["MissionServer"]

log = logging.getLogger(__name__)


class _List:
    """One list's state on the I/O side: its items as stored, its store, its upload and the core method that takes it."""

    def __init__(self, kind: MissionList, items: list[MissionItem], store_path: Path | None, take) -> None:
        self.kind = kind
        self.items = list(items)
        self.store_path = store_path
        self.take = take
        self.session: UploadSession | None = None
        self.peer: tuple | None = None
        self.link = None

    @property
    def count(self) -> int:
        """Items a download announces (the mission: home at least)."""
        return max(len(self.items), 1) if self.kind.home_first else len(self.items)


class MissionServer:
    """Serve the mission, geofence and rally lists of ``endpoint``'s daemon.

    Parameters
    ----------
    endpoint : VehicleEndpoint
    store_path : Path or None
        Where an accepted mission is written (None: not stored); the fence and rally
        lists are written beside it.
    """

    MESSAGES = frozenset({"MISSION_COUNT", "MISSION_WRITE_PARTIAL_LIST", "MISSION_ITEM_INT", "MISSION_ITEM",
                          "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK",
                          "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT"})

    def __init__(self, endpoint, store_path: Path | None = None) -> None:
        self.endpoint = endpoint
        self.daemon = endpoint.daemon
        self.store_path = store_path
        core = self.daemon.core  # read before the control thread runs

        def beside(name):
            return None if store_path is None else list_store_path(store_path, name)

        self.lists = {MISSION.mission_type: _List(MISSION, core.mission, store_path, core.set_mission),
                      FENCE.mission_type: _List(FENCE, core.fence_items, beside(FENCE.name), core.set_fence),
                      RALLY.mission_type: _List(RALLY, core.rally_items, beside(RALLY.name), core.set_rally)}
        self._last_ack: dict[tuple, int] = {}  # (peer, mission_type) -> the result last acknowledged
        self._home: tuple[float, float, float] | None = None
        self._tasks: set[asyncio.Future] = set()
        self._current = (-1, "", 0)
        self._reached_total = 0
        self.uploads_accepted = 0
        self.uploads_refused = 0

    @property
    def items(self) -> list[MissionItem]:
        """The mission as stored (item 0 is home)."""
        return self.lists[MISSION.mission_type].items

    # -- receiving ------------------------------------------------------------------------

    def on_message(self, link, m) -> None:
        kind = m.get_type()
        peer = (m.get_srcSystem(), m.get_srcComponent())
        if kind == "MISSION_SET_CURRENT":
            self._spawn(self._set_current(int(m.seq)))
            return
        mission_type = getattr(m, "mission_type", 0)
        lst = self.lists.get(mission_type)
        if lst is None:
            self._other_list(link, peer, kind, mission_type)
            return
        now = time.monotonic()
        if kind == "MISSION_COUNT":
            self._begin(lst, link, peer, now, int(m.count))
        elif kind == "MISSION_WRITE_PARTIAL_LIST":
            self._begin(lst, link, peer, now, None, int(m.start_index), int(m.end_index))
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(lst, link, peer, now, m, legacy=kind == "MISSION_ITEM")
        elif kind == "MISSION_REQUEST_LIST":
            self._spawn(self._count(lst, link, peer))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._spawn(self._send_item(lst, link, peer, int(m.seq)))
        elif kind == "MISSION_ACK":  # the end of a download, or a station giving up its upload
            if lst.session is not None and not lst.session.done and peer == lst.peer:
                self._act(lst, lst.session.cancel())
        elif kind == "MISSION_CLEAR_ALL":
            self._spawn(self._keep(lst, link, peer, []))

    def _spawn(self, coroutine) -> None:
        future = asyncio.ensure_future(coroutine)
        self._tasks.add(future)
        future.add_done_callback(self._done)

    def _done(self, future: asyncio.Future) -> None:
        self._tasks.discard(future)
        if not future.cancelled() and future.exception() is not None:  # a bug: say so, keep serving
            log.error("mission protocol task failed", exc_info=future.exception())

    def _ack(self, link, peer, result: int, mission_type: int) -> None:
        self._last_ack[(peer, mission_type)] = int(result)
        self.endpoint.send(mavlink.MAVLink_mission_ack_message(peer[0], peer[1], int(result), mission_type), link)

    def _other_list(self, link, peer, kind, mission_type) -> None:
        if kind in ("MISSION_COUNT", "MISSION_WRITE_PARTIAL_LIST", "MISSION_CLEAR_ALL", "MISSION_ITEM_INT",
                    "MISSION_ITEM"):
            self._ack(link, peer, MissionResult.UNSUPPORTED, mission_type)
        elif kind == "MISSION_REQUEST_LIST":
            self.endpoint.send(mavlink.MAVLink_mission_count_message(peer[0], peer[1], 0, mission_type), link)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._ack(link, peer, MissionResult.INVALID_SEQUENCE, mission_type)

    # -- upload -----------------------------------------------------------------------------

    def _begin(self, lst: _List, link, peer, now, count, first=0, end=None) -> None:
        kind = lst.kind
        if lst.session is not None and not lst.session.done and peer != lst.peer:
            self.endpoint.statustext(mavlink.MAV_SEVERITY_WARNING,
                                     f"{kind.name} upload refused: another one is running")
            self._ack(link, peer, MissionResult.DENIED, kind.mission_type)
            return
        refusal = UploadSession.refusal(count if count is not None else 0, first, end, len(lst.items))
        if refusal is not None:
            lst.session = None
            self._fail(lst, link, peer, refusal)
            return
        if count is None:
            lst.session = UploadSession(end - first + 1, now, lst.items, first, kind)
        else:
            if count == 0:  # MISSION_COUNT 0 clears the list
                lst.session = None
                self._spawn(self._keep(lst, link, peer, []))
                return
            lst.session = UploadSession(count, now, kind=kind)
        lst.peer, lst.link = peer, link
        self._request(lst, lst.session.first_request())

    def _item(self, lst: _List, link, peer, now, m, legacy: bool) -> None:
        if lst.session is None or lst.session.done or peer != lst.peer:
            last = self._last_ack.get((peer, lst.kind.mission_type))
            if last is not None:  # our ack was lost and the station sends its last item again
                self._ack(link, peer, last, lst.kind.mission_type)
            return
        scale = 1.0 if legacy or m.frame in (mavlink.MAV_FRAME_MISSION,) else 1e-7
        x = m.x * scale if not legacy else m.x
        y = m.y * scale if not legacy else m.y
        wire = WireItem(int(m.seq), int(m.frame), int(m.command), m.param1, m.param2, m.param3, m.param4, x, y,
                        m.z, int(m.current), int(m.autocontinue))
        self._act(lst, lst.session.on_item(wire, now, legacy))

    def _request(self, lst: _List, request: RequestItem) -> None:
        peer = lst.peer
        cls = mavlink.MAVLink_mission_request_message if request.legacy else mavlink.MAVLink_mission_request_int_message
        self.endpoint.send(cls(peer[0], peer[1], request.seq, lst.kind.mission_type), lst.link)

    def _act(self, lst: _List, action) -> None:
        if action is None:
            return
        if isinstance(action, RequestItem):
            self._request(lst, action)
        elif isinstance(action, Failed):
            self._fail(lst, lst.link, lst.peer, action)
        elif isinstance(action, Finished):
            self._spawn(self._keep(lst, lst.link, lst.peer, action.items, action.warnings))

    def _fail(self, lst: _List, link, peer, failed: Failed) -> None:
        self.uploads_refused += 1
        name = lst.kind.name
        log.warning("%s upload refused: %s", name, failed.reason)
        self.endpoint.statustext(mavlink.MAV_SEVERITY_WARNING, f"{name.capitalize()}: {failed.reason}")
        if failed.result != MissionResult.OPERATION_CANCELLED or "ground station" not in failed.reason:
            self._ack(link, peer, failed.result, lst.kind.mission_type)

    async def _keep(self, lst: _List, link, peer, items: list[MissionItem], warnings=()) -> None:
        name = lst.kind.name
        try:
            check_mission(items, lst.kind)
        except MissionRefusal as refusal:
            self._fail(lst, link, peer, Failed(refusal.result, refusal.reason))
            return
        # Stored first: a list the store cannot keep is refused, and the core's stays as it was.
        if not await self._store(lst, items):
            self._fail(lst, link, peer, Failed(MissionResult.ERROR, f"not stored, {name} unchanged"))
            return
        outcome = await asyncio.wrap_future(self.daemon.call(lst.take, items))
        if not outcome.ok:
            await self._store(lst, lst.items)  # the store back to the list the core holds
            self._fail(lst, link, peer, Failed(MissionResult.INVALID, outcome.reason))
            return
        lst.items = list(items)
        self.uploads_accepted += 1
        for warning in warnings:
            self.endpoint.statustext(mavlink.MAV_SEVERITY_WARNING, f"{name.capitalize()}: {warning}")
        self._ack(link, peer, MissionResult.ACCEPTED, lst.kind.mission_type)
        if lst.kind is MISSION:
            self._current = (-1, "", 0)  # announce the (new) current item
        else:  # as ArduPilot's "Rally points received"
            self.endpoint.statustext(mavlink.MAV_SEVERITY_INFO, f"{name.capitalize()}: {len(items)} items stored")

    async def _store(self, lst: _List, items: list[MissionItem]) -> bool:
        """Write ``items`` to the list's store off the loop; False (reported) when it cannot be written."""
        if lst.store_path is None:
            return True
        try:
            await asyncio.get_running_loop().run_in_executor(None, save_mission, items, lst.store_path)
        except OSError as error:
            log.error("%s store %s: %s", lst.kind.name, lst.store_path, error)
            self.endpoint.statustext(mavlink.MAV_SEVERITY_ERROR,
                                     f"{lst.kind.name.capitalize()} store: " + (error.strerror or str(error)))
            return False
        return True

    # -- download --------------------------------------------------------------------------

    async def _fetch_home(self) -> tuple[float, float, float]:
        self._home = await asyncio.wrap_future(self.daemon.call(self.daemon.core.home_geodetic))
        return self._home

    async def _count(self, lst: _List, link, peer) -> None:
        if lst.kind.home_first:
            await self._fetch_home()
        self.endpoint.send(mavlink.MAVLink_mission_count_message(peer[0], peer[1], lst.count, lst.kind.mission_type),
                           link)

    async def _send_item(self, lst: _List, link, peer, seq: int) -> None:
        count = lst.count
        if not 0 <= seq < count:
            self.endpoint.statustext(mavlink.MAV_SEVERITY_WARNING,
                                     f"{lst.kind.name.capitalize()}: no item {seq} ({count} items)")
            self._ack(link, peer, MissionResult.INVALID_SEQUENCE, lst.kind.mission_type)
            return
        if lst.kind.home_first and seq == 0 and self._home is None:
            await self._fetch_home()
        self.endpoint.send(self._item_message(seq, peer, lst), link)

    def _item_message(self, seq: int, peer: tuple[int, int], lst: _List | None = None):
        """MISSION_ITEM_INT ``seq`` of ``lst`` (default the mission) for ``peer`` (system, component).

        The mission's seq 0 is home (fetched already).
        """
        lst = lst or self.lists[MISSION.mission_type]
        current = self._current[0] if lst.kind is MISSION else -1
        if seq == 0 and lst.kind.home_first:
            wire = home_to_wire(*self._home, current=current == 0)
        else:
            wire = item_to_wire(seq, lst.items[seq], current=seq == current)
        global_frame = wire.frame != mavlink.MAV_FRAME_MISSION
        x = int(round(wire.x_deg * 1e7)) if global_frame else int(wire.x_deg)
        y = int(round(wire.y_deg * 1e7)) if global_frame else int(wire.y_deg)
        return mavlink.MAVLink_mission_item_int_message(
            peer[0], peer[1], seq, wire.frame, wire.command, wire.current, wire.autocontinue, wire.p1, wire.p2,
            wire.p3, wire.p4, x, y, wire.z_m, lst.kind.mission_type)

    async def log_messages(self) -> list:
        """The mission in force as a download would give it (MISSION_COUNT, then every MISSION_ITEM_INT), for the log."""
        await self._fetch_home()
        count = max(len(self.items), 1)
        return [mavlink.MAVLink_mission_count_message(0, 0, count, MISSION.mission_type),
                *(self._item_message(seq, (0, 0)) for seq in range(count))]

    # -- current item and progress ---------------------------------------------------------

    async def _set_current(self, seq: int) -> None:
        outcome = await self.set_current(seq)
        if not outcome.ok:
            self.endpoint.statustext(mavlink.MAV_SEVERITY_WARNING, f"Mission: {outcome.reason}")

    async def set_current(self, seq: int):
        """DO_SET_MISSION_CURRENT's action; returns the core's outcome."""
        outcome = await asyncio.wrap_future(self.daemon.call(self.daemon.core.set_current_item, seq))
        self._current = (-1, "", 0)  # the next MISSION_CURRENT goes at once, with the item now current
        return outcome

    def telemetry(self, out, now: float, due: bool) -> None:
        """MISSION_CURRENT when ``due`` and on change; MISSION_ITEM_REACHED as items are reached."""
        state = (out.mission_seq, out.mode, len(self.items))
        if state != self._current or due:
            self._current = state
            self.endpoint.send(self.current_message(out))
        new = out.mission_reached_total - self._reached_total
        if new > 0:
            for seq in out.mission_reached_last[-min(new, len(out.mission_reached_last)):]:
                self.endpoint.send(mavlink.MAVLink_mission_item_reached_message(seq))
            self._reached_total = out.mission_reached_total

    def current_message(self, out):
        """MISSION_CURRENT for the period output ``out``."""
        if len(self.items) < 2:
            state = mavlink.MISSION_STATE_NO_MISSION
        elif out.mission_reached_last and out.mission_reached_last[-1] == len(self.items) - 1 \
                and out.mission_seq >= len(self.items) - 1:
            state = mavlink.MISSION_STATE_COMPLETE  # the last item was reached (an RTL item: when it began)
        elif out.mode == "auto":
            state = mavlink.MISSION_STATE_ACTIVE
        else:
            state = mavlink.MISSION_STATE_NOT_STARTED
        seq = min(out.mission_seq, max(len(self.items) - 1, 0))  # past the end: the last item
        return mavlink.MAVLink_mission_current_message(seq, len(self.items), state,
                                                       1 if out.mode == "auto" else 0)

    def tick(self, now: float) -> None:
        """Retries and time-outs of the running uploads."""
        for lst in self.lists.values():
            if lst.session is not None and not lst.session.done:
                self._act(lst, lst.session.on_tick(now))

    def close(self) -> None:
        for task in list(self._tasks):
            task.cancel()
