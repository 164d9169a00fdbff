"""MAVLink FTP (issue 17): the protocol, pure, then real clients against ``fcd run --sitl``.

MAVProxy's parameter download takes the FTP path (its console says "Received N parameters
(ftp)") and its ``ftp get`` fetches a flight log; MAVSDK's ftp plugin lists, downloads and
compares by CRC; every answer is checked against what the vehicle holds.
"""

from __future__ import annotations

import asyncio
import struct
import zlib
from pathlib import Path

import pytest

from fcd.mavlink.ftp_protocol import (BURST_PACKETS, DATA_BYTES, MAX_SESSIONS, FtpError, FtpFiles, FtpOp,
                                      FtpResponder, Opcode, crc32)
from mavlink_helpers import MavProxy, VehicleProcess, free_udp_port, mavsdk_autopilot, mavutil

pytestmark = pytest.mark.e2e

M = mavutil.mavlink


@pytest.fixture()
def responder(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "flight-a.tlog").write_bytes(bytes(range(256)) * 100)  # 25600 bytes
    (logs / "flight-b.tlog").write_bytes(b"")
    files = FtpFiles(lambda: sorted(logs.glob("*.tlog")), lambda defaults: b"PCK" + (b"D" if defaults else b""))
    return FtpResponder(files), logs


def _op(opcode, text=b"", session=0, offset=0, size=None, seq=10):
    return FtpOp(seq, session, opcode, 0, offset, text, 0, size)


def _error(reply) -> int:
    assert reply.opcode == Opcode.NAK
    return reply.data[0]


@pytest.mark.unit
def test_list_open_read_burst_crc_and_terminate(responder):
    ftp, logs = responder
    [root] = ftp.handle(_op(Opcode.LIST_DIRECTORY, b"/"))
    assert (root.opcode, root.seq, root.req_opcode) == (Opcode.ACK, 11, Opcode.LIST_DIRECTORY)
    assert root.data.split(b"\0")[:2] == [b"D@PARAM", b"Dlogs"]
    [listing] = ftp.handle(_op(Opcode.LIST_DIRECTORY, b"logs"))
    assert listing.data.split(b"\0")[:2] == [b"Fflight-a.tlog\t25600", b"Fflight-b.tlog\t0"]
    assert _error(ftp.handle(_op(Opcode.LIST_DIRECTORY, b"logs", offset=2))[0]) == FtpError.EOF

    [opened] = ftp.handle(_op(Opcode.OPEN_FILE_RO, b"/logs/flight-a.tlog", session=3))
    assert struct.unpack("<I", opened.data) == (25600,) and opened.session == 3
    session = opened.session
    [read] = ftp.handle(_op(Opcode.READ_FILE, session=session, offset=1000, size=100))
    assert read.data == (bytes(range(256)) * 100)[1000:1100]
    burst = ftp.handle(_op(Opcode.BURST_READ_FILE, session=session, offset=0, size=DATA_BYTES))
    assert len(burst) == BURST_PACKETS and [b.burst_complete for b in burst] == [0] * (BURST_PACKETS - 1) + [1]
    assert [b.seq for b in burst] == list(range(11, 11 + BURST_PACKETS))
    data, offset = b"", 0
    while True:  # as MAVProxy reads: burst after burst until a short packet or EOF
        replies = ftp.handle(_op(Opcode.BURST_READ_FILE, session=session, offset=offset, size=DATA_BYTES))
        if replies[0].opcode == Opcode.NAK:
            assert _error(replies[0]) == FtpError.EOF
            break
        data += b"".join(r.data for r in replies)
        offset = replies[-1].offset + len(replies[-1].data)
        if len(replies[-1].data) < DATA_BYTES:
            break
    assert data == (logs / "flight-a.tlog").read_bytes()
    [crc] = ftp.handle(_op(Opcode.CALC_FILE_CRC32, b"logs/flight-a.tlog"))
    assert struct.unpack("<I", crc.data)[0] == crc32(data) == zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF
    assert ftp.handle(_op(Opcode.TERMINATE_SESSION, session=session))[0].opcode == Opcode.ACK
    assert _error(ftp.handle(_op(Opcode.READ_FILE, session=session))[0]) == FtpError.INVALID_SESSION


@pytest.mark.unit
def test_the_parameter_file_and_every_refusal(responder):
    ftp, _ = responder
    [plain] = ftp.handle(_op(Opcode.OPEN_FILE_RO, b"@PARAM/param.pck", session=0))
    [with_defaults] = ftp.handle(_op(Opcode.OPEN_FILE_RO, b"@PARAM/param.pck?withdefaults=1", session=1))
    assert ftp.handle(_op(Opcode.READ_FILE, session=plain.session))[0].data == b"PCK"
    assert ftp.handle(_op(Opcode.READ_FILE, session=with_defaults.session))[0].data == b"PCKD"
    ftp.handle(_op(Opcode.OPEN_FILE_RO, b"@PARAM/param.pck", session=1))  # a retried open: the same session
    for session in range(2, MAX_SESSIONS):
        ftp.handle(_op(Opcode.OPEN_FILE_RO, b"@PARAM/param.pck", session=session))
    assert _error(ftp.handle(_op(Opcode.OPEN_FILE_RO, b"@PARAM/param.pck", session=9))[0]) \
        == FtpError.NO_SESSIONS_AVAILABLE
    assert ftp.handle(_op(Opcode.RESET_SESSIONS))[0].opcode == Opcode.ACK
    assert _error(ftp.handle(_op(Opcode.OPEN_FILE_RO, b"logs/none.tlog"))[0]) == FtpError.FILE_NOT_FOUND
    assert _error(ftp.handle(_op(Opcode.OPEN_FILE_RO, b"logs/../../etc/passwd"))[0]) == FtpError.FILE_NOT_FOUND
    assert _error(ftp.handle(_op(Opcode.LIST_DIRECTORY, b"elsewhere"))[0]) == FtpError.FILE_NOT_FOUND
    for write in sorted(Opcode.WRITES):
        assert _error(ftp.handle(_op(write, b"logs/flight-a.tlog"))[0]) == FtpError.FILE_PROTECTED
    assert _error(ftp.handle(_op(16, b"logs"))[0]) == FtpError.UNKNOWN_COMMAND  # ListDirectoryWithTime
    [empty] = ftp.handle(_op(Opcode.OPEN_FILE_RO, b"logs/flight-b.tlog"))
    assert _error(ftp.handle(_op(Opcode.BURST_READ_FILE, session=empty.session))[0]) == FtpError.EOF
    with pytest.raises(ValueError, match="header"):
        FtpOp.unpack(b"\0" * 11)


def test_mavproxy_downloads_the_parameters_and_a_log_over_ftp(tmp_path):
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"]) as vehicle:
        log = vehicle.short_flight()
        vehicle.drain()
        vehicle.mav.param_request_list_send(1, 1)
        count = vehicle.recv("PARAM_VALUE", timeout=10).param_count
        (tmp_path / "mavproxy").mkdir()
        proxy = MavProxy(port, tmp_path / "mavproxy", modules="param,ftp")
        try:
            at = proxy.expect(f"Received {count} parameters (ftp)", 60)
            proxy.type(f"ftp get logs/{log.name} {tmp_path / 'fetched.tlog'}")
            proxy.expect(f"Wrote {log.stat().st_size} bytes to {tmp_path / 'fetched.tlog'}", 60, since=at)
        finally:
            proxy.close()
    assert (tmp_path / "fetched.tlog").read_bytes() == log.read_bytes()


async def _mavsdk_ftp(port: int, local: Path, log_name: str) -> tuple:
    from mavsdk.asyncio.plugins.ftp import FtpAsync

    async with mavsdk_autopilot(port) as system:
        ftp = FtpAsync(system)
        listing = await ftp.list_directory("/logs")
        async for _ in ftp.download(f"/logs/{log_name}", str(local), True):
            pass
        identical = await ftp.are_files_identical(str(local / log_name), f"/logs/{log_name}")
        return [(e.name, e.size_bytes) for e in listing.entries], identical


def test_mavsdk_lists_downloads_and_compares_a_log(tmp_path):
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"]) as vehicle:
        log = vehicle.short_flight()
        (tmp_path / "fetched").mkdir()
        listing, identical = asyncio.run(asyncio.wait_for(_mavsdk_ftp(port, tmp_path / "fetched", log.name), 120))
    assert listing == [(log.name, log.stat().st_size)]
    assert (tmp_path / "fetched" / log.name).read_bytes() == log.read_bytes() and identical
