"""MAVLink links on the asyncio loop: UDP out, UDP in, TCP server, TCP client, serial.

Each link parses its own byte stream with its own pymavlink parser (so one
client's garbage never corrupts another's frames), counts the bad frames, and
hands good messages to a callback.  Sending goes to every peer the link knows:
the fixed address of ``udpout``, every address heard on ``udpin``, every
connected ``tcpin`` client, the ground station a ``tcp`` link is connected to,
the serial device.  The strings are those of :mod:`fcd.mavlink.link_spec`.

:func:`open_link` raises :class:`LinkError` for a link that cannot be opened
(a port in use, a host name that does not resolve, a missing device).  A ``tcp``
link whose ground station is not listening yet is no such error: it tries again
every :data:`TCP_RECONNECT_S`, as MAVProxy's outputs do.
"""

from __future__ import annotations

import asyncio
import logging
import socket
from typing import Callable

from fcd.mavlink.dialect import encoder, mavlink
from fcd.mavlink.link_spec import parse_link

__all__ = ["Link", "LinkError", "open_link", "open_links"]

log = logging.getLogger(__name__)

#: A udpin link forgets a peer it has not heard for this long [s].
UDP_PEER_TIMEOUT_S = 10.0
#: A ``tcp`` link that lost (or never had) its ground station connects again after this long [s].
TCP_RECONNECT_S = 1.0


class LinkError(Exception):
    """A link that cannot be opened: ``"link SPEC: the system's reason"`` (``spec``: the link string)."""

    def __init__(self, spec: str, error: OSError) -> None:
        super().__init__(f"link {spec}: {error.strerror or error}")
        self.spec = spec


class Link:
    """One configured link.

    Attributes
    ----------
    name : str
        The link string from the config.
    bad_frames : int
        Frames that failed their CRC or framing (MAVLink's BAD_DATA), dropped.
    received, sent : int
    """

    def __init__(self, name: str, on_message: Callable[["Link", object], None]) -> None:
        self.name = name
        self.on_message = on_message
        self.bad_frames = 0
        self.received = 0
        self.sent = 0

    def _parser(self):
        parser = encoder()
        return parser

    def _feed(self, parser, data: bytes) -> None:
        try:
            messages = parser.parse_buffer(data) or []
        except mavlink.MAVError:
            self.bad_frames += 1
            return
        for message in messages:
            if message.get_type() == "BAD_DATA":
                self.bad_frames += 1
                continue
            self.received += 1
            self.on_message(self, message)

    def send(self, packet: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Release the link's socket or device."""


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: "UdpLink") -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr) -> None:
        self.link.datagram(data, addr)

    def error_received(self, exc) -> None:  # e.g. ICMP port unreachable when nobody listens on udpout
        pass


class UdpLink(Link):
    """``udpout`` (send to a fixed peer, answer it) or ``udpin`` (listen; answer whoever spoke)."""

    def __init__(self, name, on_message, fixed_peer=None) -> None:
        super().__init__(name, on_message)
        self.fixed_peer = fixed_peer
        self.peers: dict[tuple, list] = {}  # addr -> [parser, last heard (loop time)]
        self.transport = None

    def datagram(self, data: bytes, addr) -> None:
        entry = self.peers.get(addr)
        if entry is None:
            entry = self.peers[addr] = [self._parser(), 0.0]
        entry[1] = asyncio.get_running_loop().time()
        self._feed(entry[0], data)

    def send(self, packet: bytes) -> None:
        if self.transport is None:
            return
        now = asyncio.get_running_loop().time()
        targets = [self.fixed_peer] if self.fixed_peer else []
        for addr, (_, heard) in list(self.peers.items()):
            if now - heard > UDP_PEER_TIMEOUT_S:
                del self.peers[addr]
            elif addr != self.fixed_peer:
                targets.append(addr)
        for addr in targets:
            self.transport.sendto(packet, addr)
            self.sent += 1

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


class TcpServerLink(Link):
    """``tcpin``: several clients at once, each with its own parser."""

    def __init__(self, name, on_message) -> None:
        super().__init__(name, on_message)
        self.writers: set[asyncio.StreamWriter] = set()
        self.server = None

    async def client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        parser = self._parser()
        self.writers.add(writer)
        try:
            while data := await reader.read(4096):
                self._feed(parser, data)
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        finally:
            self.writers.discard(writer)
            writer.close()

    def send(self, packet: bytes) -> None:
        for writer in list(self.writers):
            if writer.is_closing():
                self.writers.discard(writer)
                continue
            if writer.transport.get_write_buffer_size() > 256_000:
                continue  # a client that does not read loses telemetry, not the daemon
            writer.write(packet)
            self.sent += 1

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
        for writer in list(self.writers):
            writer.close()


class TcpClientLink(Link):
    """``tcp``: a client of a ground station that listens; it connects again whenever the connection is lost."""

    def __init__(self, name, on_message, address: tuple) -> None:
        super().__init__(name, on_message)
        self.address = address
        self.writer: asyncio.StreamWriter | None = None
        self.task = asyncio.ensure_future(self._keep_connected())

    async def _keep_connected(self) -> None:
        said = False
        while True:
            try:
                reader, self.writer = await asyncio.open_connection(*self.address)
            except OSError as error:
                if not said:  # once: a ground station that starts later is normal
                    log.info("link %s: %s; trying every %g s", self.name, error.strerror or error, TCP_RECONNECT_S)
                    said = True
                await asyncio.sleep(TCP_RECONNECT_S)
                continue
            log.info("link %s: connected", self.name)
            said = False
            parser = self._parser()
            try:
                while data := await reader.read(4096):
                    self._feed(parser, data)
            except ConnectionError:
                pass
            finally:
                self.writer.close()
                self.writer = None
            await asyncio.sleep(TCP_RECONNECT_S)

    def send(self, packet: bytes) -> None:
        writer = self.writer
        if writer is None or writer.is_closing() or writer.transport.get_write_buffer_size() > 256_000:
            return  # not connected, or a ground station that does not read: it loses telemetry, not the daemon
        writer.write(packet)
        self.sent += 1

    def close(self) -> None:
        self.task.cancel()
        if self.writer is not None:
            self.writer.close()


class SerialLink(Link):
    """``serial:DEVICE:BAUD`` through pyserial, read without blocking from the loop."""

    def __init__(self, name, on_message, device: str, baud: int) -> None:
        super().__init__(name, on_message)
        import serial

        self.port = serial.Serial(device, baud, timeout=0, write_timeout=0)
        self.parser = self._parser()
        asyncio.get_running_loop().add_reader(self.port.fileno(), self._readable)

    def _readable(self) -> None:
        data = self.port.read(4096)
        if data:
            self._feed(self.parser, data)

    def send(self, packet: bytes) -> None:
        try:
            self.port.write(packet)
            self.sent += 1
        except Exception:  # a full buffer or a vanished device: drop this packet
            pass

    def close(self) -> None:
        asyncio.get_running_loop().remove_reader(self.port.fileno())
        self.port.close()


async def _resolve(spec, kind: int) -> tuple:
    """The IPv4 address of ``spec``'s host and port (a name that does not resolve is an OSError)."""
    infos = await asyncio.get_running_loop().getaddrinfo(spec.host, spec.port, family=socket.AF_INET, type=kind)
    return infos[0][4]


async def open_link(text: str, on_message: Callable[[Link, object], None]) -> Link:
    """Open the link ``text`` names (:func:`fcd.mavlink.link_spec.parse_link`).

    Raises
    ------
    LinkError
        When it cannot be opened, naming it and the system's reason.
    ValueError
        For a string :func:`~fcd.mavlink.link_spec.parse_link` refuses (the config checks them first).
    """
    spec = parse_link(text)
    loop = asyncio.get_running_loop()
    try:
        if spec.kind in ("udpout", "udpin"):
            address = await _resolve(spec, socket.SOCK_DGRAM)
            link = UdpLink(text, on_message, fixed_peer=address if spec.kind == "udpout" else None)
            local = ("0.0.0.0", 0) if spec.kind == "udpout" else address
            link.transport, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(link), local_addr=local)
            return link
        if spec.kind == "tcpin":
            link = TcpServerLink(text, on_message)
            link.server = await asyncio.start_server(link.client, spec.host, spec.port, reuse_address=True)
            return link
        if spec.kind == "tcp":
            return TcpClientLink(text, on_message, await _resolve(spec, socket.SOCK_STREAM))
        return SerialLink(text, on_message, spec.host, spec.port)
    except OSError as error:  # pyserial's SerialException is one too
        raise LinkError(text, error) from None


def _drop(link: Link, message) -> None:
    """The callback of links opened before their reader exists: what arrives so early is dropped."""


async def open_links(texts, on_message: Callable[[Link, object], None] = _drop) -> list[Link]:
    """Open every link of ``texts``; the first that cannot be opened raises :class:`LinkError`.

    The links opened before it are closed again: a vehicle that is not reachable where
    its config says does not fly (``fcd run`` exits 2 naming the link).  A reader set
    later (:attr:`Link.on_message`) takes over from ``on_message``.
    """
    links: list[Link] = []
    try:
        for text in texts:
            links.append(await open_link(text, on_message))
            log.debug("link %s open", text)
    except LinkError:
        for link in links:
            link.close()
        raise
    return links
