"""MAVLink FTP, read-only: the requests a ground station makes and the vehicle's replies, without I/O of links.

A request is a FILE_TRANSFER_PROTOCOL payload: a 12-byte header (seq, session, opcode,
size, req_opcode, burst_complete, padding, offset) and up to 239 bytes of data
(:class:`FtpOp`).  :class:`FtpResponder` answers each with the replies to send: one ACK or
NAK, or for BurstReadFile a burst of ACKs of which the last says ``burst_complete``.
Each reply carries the request's seq + 1 (a burst counts on), its opcode as
``req_opcode`` and the session.

What it serves (:class:`FtpFiles`): ``logs/``, the flight logs (``FlightLog.logs``), and
``@PARAM/param.pck``, the parameters in ArduPilot's packed format, built when it is
opened (``?withdefaults=1`` adds the defaults), so that MAVProxy and QGroundControl
download the parameters in a few packets.  Writes of every kind are refused with
FileProtected; a path with ``..`` is FileNotFound.  Sessions: :data:`MAX_SESSIONS`, a
further open is NoSessionsAvailable.  A session is the number the client opens it with
(as ArduPilot's: MAVProxy picks its sessions; MAVSDK reads the number from the ACK), and
an open of a session already open opens it again (a retried open).  CalcFileCRC32 is ArduPilot's CRC-32 (the reflected
table from a zero seed, no final inversion).  ListDirectory entries are ``F<name>\\t<size>``
and ``D<name>``, from the request's offset (the first entry to list), EndOfFile past the
last; ListDirectoryWithTime and any other opcode are UnknownCommand.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

__all__ = ["FtpOp", "FtpResponder", "crc32", "FtpFiles", "Opcode", "FtpError", "MAX_SESSIONS", "DATA_BYTES", "BURST_PACKETS"]

#: Data bytes a FILE_TRANSFER_PROTOCOL payload carries after its header.
DATA_BYTES = 239
#: Files open at once.
MAX_SESSIONS = 4
#: ACKs in one burst of BurstReadFile.
BURST_PACKETS = 40
_HEADER = struct.Struct("<HBBBBBBI")


class Opcode:
    """The FTP opcodes (MAVLink's MAV_FTP_OPCODE)."""

    NONE, TERMINATE_SESSION, RESET_SESSIONS, LIST_DIRECTORY, OPEN_FILE_RO, READ_FILE = 0, 1, 2, 3, 4, 5
    CREATE_FILE, WRITE_FILE, REMOVE_FILE, CREATE_DIRECTORY, REMOVE_DIRECTORY, OPEN_FILE_WO = 6, 7, 8, 9, 10, 11
    TRUNCATE_FILE, RENAME, CALC_FILE_CRC32, BURST_READ_FILE = 12, 13, 14, 15
    ACK, NAK = 128, 129
    WRITES = frozenset({CREATE_FILE, WRITE_FILE, REMOVE_FILE, CREATE_DIRECTORY, REMOVE_DIRECTORY, OPEN_FILE_WO,
                        TRUNCATE_FILE, RENAME})


class FtpError:
    """A NAK's error code (MAVLink's MAV_FTP_ERR)."""

    FAIL, FAIL_ERRNO, INVALID_DATA_SIZE, INVALID_SESSION, NO_SESSIONS_AVAILABLE, EOF = 1, 2, 3, 4, 5, 6
    UNKNOWN_COMMAND, FILE_EXISTS, FILE_PROTECTED, FILE_NOT_FOUND = 7, 8, 9, 10


@dataclass(frozen=True)
class FtpOp:
    """One FTP payload: its header fields and data."""

    seq: int
    session: int
    opcode: int
    req_opcode: int = 0
    offset: int = 0
    data: bytes = b""
    burst_complete: int = 0
    size: int | None = None  # the header's size; None: len(data)

    @classmethod
    def unpack(cls, payload: bytes) -> "FtpOp":
        """The op of a FILE_TRANSFER_PROTOCOL payload (ValueError if it is shorter than the header)."""
        if len(payload) < _HEADER.size:
            raise ValueError(f"FTP payload of {len(payload)} bytes: shorter than its {_HEADER.size}-byte header")
        seq, session, opcode, size, req_opcode, burst, _, offset = _HEADER.unpack_from(payload)
        data = bytes(payload[_HEADER.size:_HEADER.size + min(size, DATA_BYTES)])
        return cls(seq, session, opcode, req_opcode, offset, data, burst, size)

    def pack(self) -> bytes:
        """The 251-byte payload."""
        size = len(self.data) if self.size is None else self.size
        header = _HEADER.pack(self.seq & 0xFFFF, self.session, self.opcode, size, self.req_opcode,
                              self.burst_complete, 0, self.offset)
        return (header + self.data).ljust(_HEADER.size + DATA_BYTES, b"\0")

    @property
    def text(self) -> str:
        """The data as a path (up to its first NUL)."""
        return self.data.split(b"\0", 1)[0].decode("utf-8", errors="replace")


def crc32(data: bytes) -> int:
    """ArduPilot's CRC-32 of ``data`` (``crc_crc32``: zlib's table, a zero seed, no final inversion)."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


class FtpFiles:
    """The read-only tree served: ``logs/``, ``@PARAM/param.pck`` and ``@COMPONENT/``.

    Parameters
    ----------
    logs : callable
        The flight logs now (paths), as ``FlightLog.logs``.
    parameters : callable
        ``parameters(with_defaults)``: the packed parameter file's bytes now.
    component : dict of str to bytes
        The component metadata files by name (:func:`fcd.mavlink.param_metadata.component_files`).
    """

    def __init__(self, logs: Callable[[], list[Path]], parameters: Callable[[bool], bytes],
                 component: dict[str, bytes] | None = None) -> None:
        self.logs, self.parameters, self.component = logs, parameters, dict(component or {})

    @staticmethod
    def _parts(path: str) -> tuple[list[str], str]:
        path, _, query = path.partition("?")
        parts = [p for p in path.strip().split("/") if p not in ("", ".")]
        if ".." in parts:
            raise FileNotFoundError(path)
        return parts, query

    def listing(self, path: str) -> list[str]:
        """The entries of directory ``path`` (FileNotFoundError if it is none)."""
        parts, _ = self._parts(path)
        if not parts:
            return ["D@COMPONENT"] * bool(self.component) + ["D@PARAM", "Dlogs"]
        if parts == ["@PARAM"]:
            return [f"Fparam.pck\t{len(self.parameters(False))}"]
        if parts == ["@COMPONENT"]:
            return [f"F{name}\t{len(content)}" for name, content in sorted(self.component.items())]
        if parts == ["logs"]:
            entries = []
            for log in self.logs():
                try:
                    entries.append(f"F{log.name}\t{log.stat().st_size}")
                except FileNotFoundError:  # removed meanwhile
                    continue
            return entries
        raise FileNotFoundError(path)

    def read(self, path: str) -> bytes:
        """The whole of file ``path`` (FileNotFoundError if it is none; OSError if it cannot be read)."""
        parts, query = self._parts(path)
        if parts == ["@PARAM", "param.pck"]:
            return self.parameters("withdefaults=1" in query.split("&"))
        if len(parts) == 2 and parts[0] == "@COMPONENT" and parts[1] in self.component:
            return self.component[parts[1]]
        if len(parts) == 2 and parts[0] == "logs":
            for log in self.logs():
                if log.name == parts[1]:
                    return log.read_bytes()
        raise FileNotFoundError(path)


class FtpResponder:
    """Answer FTP requests over ``files``: :meth:`handle` gives the replies of one request."""

    def __init__(self, files: FtpFiles) -> None:
        self.files = files
        self.sessions: dict[int, bytes] = {}  # session -> the open file's content

    def handle(self, op: FtpOp) -> list[FtpOp]:
        """The replies to ``op``, in order."""
        try:
            return self._handle(op)
        except FileNotFoundError:
            return [self._nak(op, FtpError.FILE_NOT_FOUND)]
        except OSError as error:  # a log that cannot be read
            return [self._nak(op, FtpError.FAIL_ERRNO, error.errno or 5)]

    def _ack(self, op: FtpOp, data: bytes = b"", offset: int | None = None, seq: int = 1, burst: int = 0) -> FtpOp:
        return FtpOp(op.seq + seq, op.session, Opcode.ACK, op.opcode, op.offset if offset is None else offset, data,
                     burst)

    def _nak(self, op: FtpOp, error: int, errno: int | None = None) -> FtpOp:
        data = bytes([error]) if errno is None else bytes([error, errno & 0xFF])
        return FtpOp(op.seq + 1, op.session, Opcode.NAK, op.opcode, op.offset, data)

    def _handle(self, op: FtpOp) -> list[FtpOp]:
        code = op.opcode
        if code == Opcode.NONE:
            return [self._ack(op)]
        if code == Opcode.RESET_SESSIONS:
            self.sessions.clear()
            return [self._ack(op)]
        if code == Opcode.TERMINATE_SESSION:
            if self.sessions.pop(op.session, None) is None:
                return [self._nak(op, FtpError.INVALID_SESSION)]
            return [self._ack(op)]
        if code == Opcode.LIST_DIRECTORY:
            return [self._list(op)]
        if code == Opcode.OPEN_FILE_RO:
            if op.session not in self.sessions and len(self.sessions) >= MAX_SESSIONS:
                return [self._nak(op, FtpError.NO_SESSIONS_AVAILABLE)]
            content = self.files.read(op.text)
            self.sessions[op.session] = content  # a retried open of the same session opens it again
            return [self._ack(op, struct.pack("<I", len(content)), offset=0)]
        if code == Opcode.CALC_FILE_CRC32:
            return [self._ack(op, struct.pack("<I", crc32(self.files.read(op.text))))]
        if code in (Opcode.READ_FILE, Opcode.BURST_READ_FILE):
            content = self.sessions.get(op.session)
            if content is None:
                return [self._nak(op, FtpError.INVALID_SESSION)]
            if op.offset >= len(content):
                return [self._nak(op, FtpError.EOF)]
            chunk = op.size if op.size and op.size <= DATA_BYTES else DATA_BYTES
            if code == Opcode.READ_FILE:
                return [self._ack(op, content[op.offset:op.offset + chunk])]
            return self._burst(op, content, chunk)
        if code in Opcode.WRITES:
            return [self._nak(op, FtpError.FILE_PROTECTED)]
        return [self._nak(op, FtpError.UNKNOWN_COMMAND)]

    def _list(self, op: FtpOp) -> FtpOp:
        entries = self.files.listing(op.text)[op.offset:]
        if not entries:
            return self._nak(op, FtpError.EOF)
        data = b""
        for entry in entries:
            encoded = entry.encode("utf-8", errors="replace") + b"\0"
            if len(data) + len(encoded) > DATA_BYTES:
                break
            data += encoded
        return self._ack(op, data)

    def _burst(self, op: FtpOp, content: bytes, chunk: int) -> list[FtpOp]:
        replies, offset = [], op.offset
        for k in range(BURST_PACKETS):
            data = content[offset:offset + chunk]
            last = k == BURST_PACKETS - 1 or offset + len(data) >= len(content)
            replies.append(self._ack(op, data, offset, seq=k + 1, burst=int(last)))
            offset += len(data)
            if last:
                break
        return replies
