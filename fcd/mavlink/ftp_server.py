"""MAVLink FTP's shell on the I/O loop: FILE_TRANSFER_PROTOCOL in, the replies of :mod:`fcd.mavlink.ftp_protocol` out.

Requests are answered one at a time, in the order they came, on the link each came in
on, addressed to its sender.  Opening ``@PARAM/param.pck`` takes the parameter values from
the control thread first (:meth:`Daemon.call`), so the file is the parameters as they are
at that moment.  ``@COMPONENT/`` holds the component metadata (the parameters'
documentation, :mod:`fcd.mavlink.param_metadata`), made once at start: the wire table
does not change while the daemon runs.  A payload shorter than FTP's header is dropped
and counted.
"""

from __future__ import annotations

import asyncio
import logging

from fcd import __version__
from fcd.mavlink.dialect import ComponentMetadataMessage, mavlink
from fcd.mavlink.ftp_protocol import FtpFiles, FtpOp, FtpResponder, crc32
from fcd.mavlink.param_metadata import GENERAL_URI, component_files

__all__ = ["FtpServer"]

log = logging.getLogger(__name__)


class FtpServer:
    """Serve MAVLink FTP for ``endpoint`` (its recorder's logs, its parameter table's values and documentation).

    Parameters
    ----------
    endpoint : VehicleEndpoint
    """

    MESSAGES = frozenset({"FILE_TRANSFER_PROTOCOL"})

    def __init__(self, endpoint) -> None:
        self.endpoint = endpoint
        component = component_files(endpoint.params.wire, __version__)
        self._general_crc = crc32(component["general.json"])
        self.responder = FtpResponder(FtpFiles(self._logs, self._parameters, component))
        self.bad_requests = 0
        self._values: dict | None = None
        self._queue: asyncio.Queue | None = None
        self._worker: asyncio.Future | None = None

    def _logs(self):
        recorder = self.endpoint.recorder
        return recorder.logs() if recorder is not None else []

    def _parameters(self, with_defaults: bool) -> bytes:
        return self.endpoint.params.wire.packed(self._values, with_defaults)

    def component_metadata_message(self, out) -> ComponentMetadataMessage:
        """COMPONENT_METADATA: where the general component metadata is served, and its CRC."""
        return ComponentMetadataMessage(int(out.t_s * 1000) & 0xFFFFFFFF, self._general_crc, GENERAL_URI)

    def on_message(self, link, message) -> None:
        try:
            op = FtpOp.unpack(bytes(message.payload))
        except ValueError as error:
            self.bad_requests += 1
            log.warning("FTP request dropped: %s", error)
            return
        if self._queue is None:
            self._queue = asyncio.Queue()
            self._worker = asyncio.ensure_future(self._serve())
        self._queue.put_nowait((link, message.get_srcSystem(), message.get_srcComponent(), op))

    async def _serve(self) -> None:
        while True:
            link, system, component, op = await self._queue.get()
            try:
                if "@PARAM" in op.text:
                    self._values = await self.endpoint.params.current_values()
                for reply in self.responder.handle(op):
                    self.endpoint.send(mavlink.MAVLink_file_transfer_protocol_message(
                        0, system, component, list(reply.pack())), link)
            except Exception as error:  # a bug met by some request: this one is lost, the server goes on
                self.endpoint.handler_errors += 1
                log.error("FTP request failed", exc_info=error)

    def close(self) -> None:
        if self._worker is not None:
            self._worker.cancel()
