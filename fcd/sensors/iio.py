"""IMU, magnetometer and barometer through the Linux Industrial I/O subsystem (IIO).

The kernel's drivers for the usual parts (``inv_mpu6050`` for the MPU-6050,
MPU-9250 and ICM-20x, ``st_lsm6dsx`` / ``st_accel`` / ``st_gyro`` /
``st_magn`` for the LSM9DS1 and phone parts, ``ak8975`` for the AKM compasses,
``bmp280`` for the BMP280 and BMP388) all expose the same layout, documented in
the kernel's ``Documentation/ABI/testing/sysfs-bus-iio``::

    /sys/bus/iio/devices/iio:deviceN/
        name                          "mpu9250", "bmp280", "ak8975", "lsm9ds1_accel", ...
        in_accel_x_raw ...            integer counts, one file per channel
        in_accel_scale                shared by the type's channels, or in_accel_x_scale per channel
        in_accel_x_offset             optional, counts
        in_pressure_input             already in units (kPa), where the driver computes it
        sampling_frequency            Hz, writable; sampling_frequency_available
        in_accel_mount_matrix         "x1, y1, z1; x2, y2, z2; x3, y3, z3" (or mount_matrix)
        scan_elements/in_accel_x_en   the buffered interface: enable, index, type
        scan_elements/in_accel_x_type "be:s16/16>>0"
        buffer/enable, buffer/length
    /dev/iio:deviceN                  the buffered scans, packed in index order

Values and units
    value = (raw + offset) * scale, or ``_input`` as it is.  IIO's units are
    m/s^2 (accel), rad/s (anglvel), gauss (magn), kPa (pressure), milli-degree
    Celsius (temp): the samples become :class:`~fcd.messages.AccelSample`
    [m/s^2], :class:`~fcd.messages.GyroSample` [rad/s],
    :class:`~fcd.messages.MagSample` [uT = gauss x 100] and
    :class:`~fcd.messages.BaroSample` [hPa = kPa x 10].
Frames
    A vector is turned into the body FLU frame (:mod:`fcd.frames`) by
    ``rotation @ mount_matrix @ v``: the device's mount matrix (the kernel's,
    from the device tree, identity when absent) takes it to the board's
    frame, ``rotation`` (config ``[sensors.iio] rotation``) from the board to
    the vehicle (:func:`rotation_matrix`).
Reading without blocking the control period
    One reader thread per device hands samples to the period through a queue
    (the :class:`~fcd.sensors.source.SensorSource` contract).  Buffered mode
    (``/dev/iio:deviceN`` present and its ``scan_elements`` there, unless
    ``buffered = "no"``) blocks that thread in ``select`` on the character
    device and decodes whole scans, stamped with the scan's own timestamp
    channel when its clock is the daemon's (``current_timestamp_clock`` =
    monotonic); sysfs mode reads every ``_raw`` / ``_input`` file at the
    device's rate with ``pread`` on descriptors kept open, stamped at the read.
Health
    Each source checks its samples with :mod:`fcd.sensors.plausibility`
    (stale, stuck, NaN, out of range) and reports a vanished device (a file
    that cannot be read any more, a character device that closes) in its
    :meth:`IioSource.status`; it looks for the device again every
    ``reopen_interval_s`` and carries on by itself when it is back.
"""

from __future__ import annotations

import logging
import math
import os
import re
import select
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from fcd.messages import AccelSample, BaroSample, GyroSample, MagSample, SensorSample
from fcd.sensors.plausibility import SensorMonitor
from fcd.sensors.queue import SampleQueue
from fcd.sensors.source import ReportsFaultsByKind, SourceStatus

__all__ = ["DEFAULT_ROOT", "SysfsSchedule", "ScanType", "parse_scan_type", "parse_mount_matrix", "rotation_matrix",
           "ROTATIONS", "IioChannel", "IioDevice", "discover", "ScanLayout", "scan_layout", "decode_scans", "IioSource", "IIO_KINDS",
           "SAMPLE_KIND"]

log = logging.getLogger(__name__)

#: Where the kernel lists IIO devices.
DEFAULT_ROOT = "/sys/bus/iio/devices"
#: The IIO channel types read, and the unit factor to our samples.
IIO_KINDS = {"accel": 1.0, "anglvel": 1.0, "magn": 100.0, "pressure": 10.0}
#: The sensor kind (fcd.sensors.plausibility.KINDS) of each IIO channel type.
SAMPLE_KIND = {"accel": "accel", "anglvel": "gyro", "magn": "mag", "pressure": "baro"}
_AXES = ("x", "y", "z")
_CHANNEL = re.compile(r"^in_(accel|anglvel|magn|pressure|temp)(?:_([xyz]))?_(raw|input)$")


@dataclass(frozen=True)
class ScanType:
    """One channel's storage in a buffered scan ("le:s16/16>>0": endianness, sign, bits, storage, shift)."""

    big_endian: bool
    signed: bool
    bits: int
    storage_bits: int
    shift: int
    repeat: int = 1

    @property
    def bytes(self) -> int:
        return self.storage_bits // 8 * self.repeat


def parse_scan_type(text: str) -> ScanType:
    """Parse a ``scan_elements/*_type`` line.

    Examples
    --------
    >>> parse_scan_type("be:s16/16>>0")
    ScanType(big_endian=True, signed=True, bits=16, storage_bits=16, shift=0, repeat=1)
    >>> parse_scan_type("le:u24/32>>8").bytes
    4
    """
    m = re.fullmatch(r"\s*(le|be):([su])(\d+)/(?:(\d+)X)?(\d+)>>(\d+)\s*", text)
    if m is None:
        raise ValueError(f"not an IIO scan type: {text.strip()!r}")
    endian, sign, bits, repeat, storage, shift = m.groups()
    scan = ScanType(endian == "be", sign == "s", int(bits), int(storage), int(shift), int(repeat or 1))
    if scan.storage_bits not in (8, 16, 32, 64) or scan.bits > scan.storage_bits:
        raise ValueError(f"unsupported IIO scan type {text.strip()!r}")
    return scan


def parse_mount_matrix(text: str) -> np.ndarray:
    """The 3 x 3 matrix of a ``mount_matrix`` attribute ("x1, y1, z1; x2, y2, z2; x3, y3, z3").

    Examples
    --------
    >>> parse_mount_matrix("0, 1, 0; -1, 0, 0; 0, 0, 1").tolist()
    [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    """
    rows = [r for r in text.strip().split(";")]
    try:
        matrix = np.array([[float(v) for v in row.split(",")] for row in rows])
    except ValueError:
        raise ValueError(f"not a mount matrix: {text.strip()!r}") from None
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
        raise ValueError(f"not a 3 x 3 mount matrix: {text.strip()!r}")
    return matrix


def _rot(axis: str, degrees: int) -> np.ndarray:
    c, s = round(math.cos(math.radians(degrees))), round(math.sin(math.radians(degrees)))
    if axis == "z":
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


#: Named board rotations (right-handed, about the vehicle's FLU axes, applied to the board's vectors).
ROTATIONS = {"none": np.eye(3)}
for _deg in (90, 180, 270):
    ROTATIONS[f"yaw{_deg}"] = _rot("z", _deg)
    ROTATIONS[f"pitch{_deg}"] = _rot("y", _deg)
    ROTATIONS[f"roll{_deg}"] = _rot("x", _deg)
for _deg in (90, 180, 270):
    ROTATIONS[f"roll180-yaw{_deg}"] = _rot("z", _deg) @ _rot("x", 180)


def rotation_matrix(spec: str) -> np.ndarray:
    """The board-to-body rotation of ``spec``: a name of :data:`ROTATIONS` or a matrix in mount-matrix syntax.

    Raises
    ------
    ValueError
        Neither a known name nor a proper rotation (orthonormal, determinant +1).

    Examples
    --------
    >>> rotation_matrix("yaw90") @ np.array([1.0, 0.0, 0.0])
    array([0., 1., 0.])
    """
    if spec in ROTATIONS:
        return ROTATIONS[spec].copy()
    try:
        matrix = parse_mount_matrix(spec)
    except ValueError:
        raise ValueError(f"rotation {spec!r}: one of {', '.join(ROTATIONS)}, or 'a, b, c; d, e, f; g, h, i'") \
            from None
    if not np.allclose(matrix @ matrix.T, np.eye(3), atol=1e-3) or np.linalg.det(matrix) < 0.0:
        raise ValueError(f"rotation {spec!r} is not a proper rotation matrix")
    return matrix


@dataclass(eq=False)
class IioChannel:
    """One readable channel of a device: in_<kind>[_<axis>]_raw or _input."""

    kind: str
    axis: str | None
    path: Path
    processed: bool  # an _input file: already in units
    scale: float = 1.0
    offset: float = 0.0
    index: int | None = None  # position in a buffered scan (None: not in the buffer)
    scan_type: ScanType | None = None

    def value(self, raw: float) -> float:
        """The channel's value in IIO units."""
        return raw if self.processed else (raw + self.offset) * self.scale


def _read_text(path: Path) -> str | None:
    try:
        return path.read_text()
    except OSError:
        return None


def _read_float(path: Path, default: float | None = None) -> float | None:
    text = _read_text(path)
    if text is None:
        return default
    try:
        return float(text.split()[0])
    except (ValueError, IndexError):
        return default


@dataclass
class IioDevice:
    """A discovered IIO device and its channels."""

    name: str
    path: Path
    dev_node: Path
    channels: dict[str, list[IioChannel]] = field(default_factory=dict)
    mount: dict[str, np.ndarray] = field(default_factory=dict)
    timestamp: IioChannel | None = None

    @property
    def kinds(self) -> list[str]:
        """The IIO channel types this device measures that fcd reads."""
        return [k for k in IIO_KINDS if k in self.channels]

    @property
    def buffered(self) -> bool:
        """The device has a buffered interface (a character device and scan elements) for every vector channel."""
        scans = (self.path / "scan_elements").is_dir() and (self.path / "buffer" / "enable").exists()
        return scans and self.dev_node.exists() and all(
            c.index is not None for k in self.kinds for c in self.channels[k])

    def sampling_frequency_hz(self) -> float | None:
        """The device's sampling frequency [Hz] (None: it has none)."""
        return _read_float(self.path / "sampling_frequency")

    def set_sampling_frequency_hz(self, rate_hz: float) -> float | None:
        """Ask for ``rate_hz``; returns what the driver chose (it rounds to what the part can)."""
        try:
            (self.path / "sampling_frequency").write_text(f"{rate_hz:g}\n")
        except OSError as error:
            log.warning("iio %s: cannot set sampling_frequency %g Hz (%s)", self.name, rate_hz, error.strerror)
        return self.sampling_frequency_hz()


def _load_device(path: Path, dev_root: Path) -> IioDevice | None:
    name = (_read_text(path / "name") or "").strip()
    if not name:
        return None
    device = IioDevice(name, path, dev_root / path.name)
    scan_dir = path / "scan_elements"
    for entry in sorted(os.listdir(path)):
        m = _CHANNEL.match(entry)
        if m is None:
            continue
        kind, axis, suffix = m.groups()
        if kind == "temp":
            continue
        stem = f"in_{kind}_{axis}" if axis else f"in_{kind}"
        processed = suffix == "input"
        if processed and (path / f"{stem}_raw").exists():
            continue  # prefer raw: its scale is the one the buffer uses
        scale = _read_float(path / f"{stem}_scale", None)
        if scale is None:
            scale = _read_float(path / f"in_{kind}_scale", 1.0)
        offset = _read_float(path / f"{stem}_offset", None)
        if offset is None:
            offset = _read_float(path / f"in_{kind}_offset", 0.0)
        channel = IioChannel(kind, axis, path / entry, processed, scale, offset)
        index = _read_float(scan_dir / f"{stem}_index", None)
        type_text = _read_text(scan_dir / f"{stem}_type")
        if index is not None and type_text:
            try:
                channel.index, channel.scan_type = int(index), parse_scan_type(type_text)
            except ValueError as error:
                log.warning("iio %s: %s", name, error)
        device.channels.setdefault(kind, []).append(channel)
    for kind, channels in list(device.channels.items()):
        if kind != "pressure":
            if sorted(c.axis for c in channels) != list(_AXES):
                del device.channels[kind]  # a vector needs its three axes
                continue
            channels.sort(key=lambda c: c.axis)
        text = _read_text(path / f"in_{kind}_mount_matrix") or _read_text(path / "mount_matrix")
        device.mount[kind] = parse_mount_matrix(text) if text else np.eye(3)
    ts_index = _read_float(scan_dir / "in_timestamp_index", None)
    ts_type = _read_text(scan_dir / "in_timestamp_type")
    if ts_index is not None and ts_type:
        device.timestamp = IioChannel("timestamp", None, scan_dir / "in_timestamp_en", True, 1.0, 0.0,
                                      int(ts_index), parse_scan_type(ts_type))
    return device


def discover(root: str | os.PathLike = DEFAULT_ROOT, names=None, dev_root: str | os.PathLike = "/dev") \
        -> list[IioDevice]:
    """The IIO devices under ``root`` whose ``name`` is in ``names`` (all when None), in ``names``' order.

    Devices without any channel fcd reads are left out.
    """
    root = Path(root)
    try:
        entries = sorted(e for e in os.listdir(root) if e.startswith("iio:device"))
    except OSError:
        return []
    found = []
    for entry in entries:
        device = _load_device(root / entry, Path(dev_root))
        if device is not None and device.kinds and (names is None or device.name in names):
            found.append(device)
    if names is not None:
        order = {n: i for i, n in enumerate(names)}
        found.sort(key=lambda d: order[d.name])
    return found


@dataclass(frozen=True)
class ScanLayout:
    """Where each enabled channel sits in one buffered scan."""

    size: int
    fields: tuple[tuple[IioChannel, int], ...]  # (channel, byte offset)
    timestamp_offset: int | None


def scan_layout(channels: list[IioChannel], timestamp: IioChannel | None) -> ScanLayout:
    """The scan's layout: channels in index order, each aligned to its storage size (the kernel's rule)."""
    ordered = sorted([c for c in channels if c.index is not None] + ([timestamp] if timestamp else []),
                     key=lambda c: c.index)
    offset, fields, ts_offset, largest = 0, [], None, 1
    for channel in ordered:
        size = channel.scan_type.storage_bits // 8
        largest = max(largest, size)
        offset = (offset + size - 1) // size * size
        if channel is timestamp:
            ts_offset = offset
        else:
            fields.append((channel, offset))
        offset += channel.scan_type.bytes
    size = (offset + largest - 1) // largest * largest
    return ScanLayout(size, tuple(fields), ts_offset)


def _decode(data: bytes, at: int, scan: ScanType) -> int:
    raw = int.from_bytes(data[at:at + scan.storage_bits // 8], "big" if scan.big_endian else "little")
    raw = (raw >> scan.shift) & ((1 << scan.bits) - 1)
    if scan.signed and raw & (1 << (scan.bits - 1)):
        raw -= 1 << scan.bits
    return raw


def decode_scans(data: bytes, layout: ScanLayout, timestamp: IioChannel | None = None):
    """Decode whole scans: yields (timestamp_ns or None, {channel: value in IIO units}).

    Examples
    --------
    >>> ch = IioChannel("accel", "x", Path("in_accel_x_raw"), False, 0.5, 0.0, 0, parse_scan_type("be:s16/16>>0"))
    >>> layout = scan_layout([ch], None)
    >>> [(t, v[ch]) for t, v in decode_scans(bytes([0xff, 0xfe, 0x00, 0x04]), layout)]
    [(None, -1.0), (None, 2.0)]
    """
    for start in range(0, len(data) - layout.size + 1, layout.size):
        values = {c: c.value(_decode(data, start + at, c.scan_type)) for c, at in layout.fields}
        ts = _decode(data, start + layout.timestamp_offset, timestamp.scan_type) \
            if timestamp is not None and layout.timestamp_offset is not None else None
        yield ts, values


class SysfsSchedule:
    """When a sysfs reader reads: once as it starts, then whenever ``not now < next``.

    Each read sets ``next = max(next + period, now)``, so a late read is followed at
    once by the next one that falls due, never by a burst.  The reader
    (``_DeviceReader.run_sysfs``) follows it on its clock; on a simulated clock, whoever
    steps the clock asks :meth:`reads_done` how many reads the reader has made once it
    is done with an instant, and waits for exactly those (:mod:`sitl.sensors.real_paths`).

    Parameters
    ----------
    period_s : float
        1 / the reader's rate [s]: the device's ``sampling_frequency``, else the source's ``poll_rate_hz``.
    start_s : float
        The clock at the reader's first read [s].

    Attributes
    ----------
    next_s : float
        The next read is due at this instant [s].
    reads : int
        Reads made since the start, the first included.

    Examples
    --------
    >>> schedule = SysfsSchedule(0.1, 0.0)
    >>> schedule.reads_done(0.05), schedule.reads_done(0.1), schedule.reads_done(0.35)
    (1, 2, 4)
    """

    def __init__(self, period_s: float, start_s: float) -> None:
        self.period_s = period_s
        self.next_s = start_s
        self.reads = 0
        self.take(start_s)

    def due(self, now_s: float) -> bool:
        """Whether a read is due at ``now_s``."""
        return not now_s < self.next_s

    def take(self, now_s: float) -> None:
        """Count the read made at ``now_s`` and schedule the next one."""
        self.next_s = max(self.next_s + self.period_s, now_s)
        self.reads += 1

    def reads_done(self, now_s: float) -> int:
        """:attr:`reads` once the reader is done with the instant ``now_s`` (no earlier than the last one asked)."""
        while self.due(now_s):
            self.take(now_s)
        return self.reads


class _DeviceReader:
    """One device's reader thread: buffered scans or sysfs reads, into the source's queue."""

    def __init__(self, source: "IioSource", device: IioDevice) -> None:
        self.source = source
        self.device = device
        self.rotation = {k: (source.rotation @ device.mount.get(k, np.eye(3))).tolist() for k in device.kinds}
        self.thread: threading.Thread | None = None
        self.vanished = ""

    def _emit(self, t_s: float, kind: str, values: list[float]) -> None:
        factor = IIO_KINDS[kind]
        if kind == "pressure":
            self.source._queue.put((BaroSample(t_s, float(values[0]) * factor),))
            return
        r = self.rotation[kind]
        x, y, z = values
        v = (float(r[0][0] * x + r[0][1] * y + r[0][2] * z) * factor,
             float(r[1][0] * x + r[1][1] * y + r[1][2] * z) * factor,
             float(r[2][0] * x + r[2][1] * y + r[2][2] * z) * factor)
        self.source._queue.put(({"accel": AccelSample, "anglvel": GyroSample, "magn": MagSample}[kind](t_s, v),))

    # -- buffered ------------------------------------------------------------------------------

    def _write(self, path: Path, text: str) -> None:
        path.write_text(text)

    def _enable_buffer(self) -> ScanLayout:
        dev = self.device
        enable = dev.path / "buffer" / "enable"
        self._write(enable, "0\n")
        channels = [c for k in dev.kinds for c in dev.channels[k]]
        for c in channels:
            stem = f"in_{c.kind}_{c.axis}" if c.axis else f"in_{c.kind}"
            self._write(dev.path / "scan_elements" / f"{stem}_en", "1\n")
        if dev.timestamp is not None:
            self._write(dev.path / "scan_elements" / "in_timestamp_en", "1\n")
        length = dev.path / "buffer" / "length"
        if length.exists():
            self._write(length, f"{self.source.buffer_length}\n")
        self._write(enable, "1\n")
        return scan_layout(channels, dev.timestamp)

    def _timestamps_are_ours(self) -> bool:
        clock = (_read_text(self.device.path / "current_timestamp_clock") or "realtime").strip()
        return clock == "monotonic" and self.source.device_clock_is_monotonic

    def run_buffered(self) -> None:
        dev, source = self.device, self.source
        layout = self._enable_buffer()
        own_ts = self._timestamps_are_ours() and layout.timestamp_offset is not None
        fd = os.open(dev.dev_node, os.O_RDONLY | os.O_NONBLOCK)
        pending = b""
        try:
            while not source._stop.is_set():
                ready, _, _ = select.select([fd], [], [], 0.1)
                if not ready:
                    continue
                try:
                    chunk = os.read(fd, 64 * layout.size)
                except BlockingIOError:
                    continue
                if not chunk:
                    if dev.dev_node.exists() and dev.path.exists() and not dev.dev_node.is_char_device():
                        time.sleep(0.001)  # a FIFO without a writer (the SITL tree between runs)
                        continue
                    raise OSError("character device closed")
                data = pending + chunk
                whole = len(data) // layout.size * layout.size
                pending = data[whole:]
                now = source.clock()
                for ts, values in decode_scans(data[:whole], layout, dev.timestamp):
                    t_s = ts * 1e-9 if own_ts and ts is not None else now
                    for kind in dev.kinds:
                        self._emit(t_s, kind, [values[c] for c in dev.channels[kind]])
                    source.scans_read += 1
        finally:
            os.close(fd)
            try:
                self._write(dev.path / "buffer" / "enable", "0\n")
            except OSError:
                pass

    # -- sysfs ----------------------------------------------------------------------------------

    def run_sysfs(self) -> None:
        dev, source = self.device, self.source
        rate = dev.sampling_frequency_hz() or source.poll_rate_hz.get(dev.kinds[0], source.default_rate_hz)
        period = 1.0 / max(rate, 0.1)
        fds = {k: [os.open(c.path, os.O_RDONLY) for c in dev.channels[k]] for k in dev.kinds}
        name_file = dev.path / "name"
        try:
            schedule: SysfsSchedule | None = None  # made at the first read
            next_check_s = time.monotonic() + 1.0
            while not source._stop.is_set():
                if time.monotonic() >= next_check_s:  # an unbound device's directory goes away
                    next_check_s += 1.0
                    if not name_file.exists():
                        raise OSError("its sysfs directory is gone")
                now = source.clock()
                if schedule is None:
                    schedule = SysfsSchedule(period, now)
                elif schedule.due(now):
                    schedule.take(now)
                else:
                    time.sleep(min(period, 0.001) if source.simulated_clock else min(period, schedule.next_s - now))
                    continue
                for kind in dev.kinds:
                    values = []
                    for c, fd in zip(dev.channels[kind], fds[kind]):
                        text = os.pread(fd, 64, 0)
                        try:
                            values.append(c.value(float(text)))
                        except ValueError:
                            values.append(math.nan)  # a garbled read: the plausibility check drops it
                    self._emit(source.clock(), kind, values)
        finally:
            for group in fds.values():
                for fd in group:
                    os.close(fd)

    def run(self) -> None:
        source = self.source
        while not source._stop.is_set():
            try:
                if source.buffered == "auto" and self.device.buffered:
                    self.run_buffered()
                else:
                    self.run_sysfs()
            except OSError as error:
                self.vanished = f"{self.device.name} vanished ({error.strerror or error})"
                log.warning("iio %s: %s; looking for it again every %g s", self.device.name, self.vanished,
                            source.reopen_interval_s)
                if source._stop.wait(source.reopen_interval_s):
                    return
                again = discover(source.root, [self.device.name], source.dev_root)
                if again:
                    self.device = again[0]
                    self.vanished = ""
                    log.info("iio %s: back at %s", self.device.name, self.device.path)


class IioSource(ReportsFaultsByKind):
    """Inertial sensors and barometers of one or more IIO devices, as a :class:`~fcd.sensors.source.SensorSource`.

    Parameters
    ----------
    root : path
        Where the devices are listed (:data:`DEFAULT_ROOT`; a tree from :mod:`sitl.sensors.iio_tree` in SITL).
    devices : list of str
        Device ``name`` values to use, in order (``["mpu9250", "bmp280"]``).
    dev_root : path
        Where the character devices ``iio:deviceN`` are (``/dev``).
    rotation : str
        Board to body rotation (:func:`rotation_matrix`).
    sampling_frequency_hz : float
        Asked of every device that has a ``sampling_frequency`` (0: leave it).
    buffered : {'auto', 'no'}
        Read the character device of every device that has one, or never (sysfs only).
    clock : callable
        The daemon's clock [s] (monotonic; simulated time in SITL).
    simulated_clock : bool
        ``clock`` is simulated time: the sysfs reader polls it rather than sleeping a period.
    stuck_after_s : float
        The plausibility monitor's stuck check [s] (0: off).
    reopen_interval_s : float
        How often a vanished device is looked for again [s].
    """

    def __init__(self, root=DEFAULT_ROOT, devices=("mpu9250", "bmp280"), dev_root="/dev", rotation: str = "none",
                 sampling_frequency_hz: float = 0.0, buffered: str = "auto",
                 clock: Callable[[], float] = time.monotonic, simulated_clock: bool = False,
                 stuck_after_s: float = 1.0, reopen_interval_s: float = 1.0, buffer_length: int = 256) -> None:
        if buffered not in ("auto", "no"):
            raise ValueError(f"buffered = {buffered!r}: 'auto' or 'no'")
        self.root = Path(root)
        self.dev_root = Path(dev_root)
        self.names = list(devices)
        self.name = "iio:" + "+".join(self.names)
        self.rotation = rotation_matrix(rotation)
        self.sampling_frequency_hz = sampling_frequency_hz
        self.buffered = buffered
        self.clock = clock
        self.simulated_clock = simulated_clock
        self.device_clock_is_monotonic = clock is time.monotonic or simulated_clock
        self.reopen_interval_s = reopen_interval_s
        self.buffer_length = buffer_length
        self.poll_rate_hz = {"accel": 200.0, "anglvel": 200.0, "magn": 50.0, "pressure": 10.0}
        self.default_rate_hz = 50.0
        self.monitor = SensorMonitor(stuck_after_s=stuck_after_s)
        #: Samples waiting for the period; a stalled period loses the oldest (counted in ``dropped``).
        self._queue = SampleQueue(4096)
        self._stop = threading.Event()
        self._readers: list[_DeviceReader] = []
        self._missing: list[str] = []
        self._samples = 0
        self._errors = 0
        #: Buffered scans decoded and queued since start (over every device).
        self.scans_read = 0

    @property
    def kinds(self) -> list[str]:
        """The sensor kinds ('gyro', 'accel', 'mag', 'baro') the configured devices deliver."""
        kinds = []
        for reader in self._readers:
            kinds += [SAMPLE_KIND[k] for k in reader.device.kinds]
        return kinds

    def start(self) -> None:
        devices = discover(self.root, self.names, self.dev_root)
        found = {d.name for d in devices}
        self._missing = [n for n in self.names if n not in found]
        for name in self._missing:
            log.warning("iio: no device named %r under %s", name, self.root)
        for device in devices:
            if self.sampling_frequency_hz > 0 and device.sampling_frequency_hz() is not None:
                chosen = device.set_sampling_frequency_hz(self.sampling_frequency_hz)
                log.info("iio %s: sampling_frequency %s Hz", device.name, chosen)
            reader = _DeviceReader(self, device)
            reader.thread = threading.Thread(target=reader.run, name=f"fcd-iio-{device.name}", daemon=True)
            self._readers.append(reader)
            log.info("iio %s at %s: %s, %s", device.name, device.path, ", ".join(device.kinds),
                     "buffered" if self.buffered == "auto" and device.buffered else "sysfs")
        for reader in self._readers:
            reader.thread.start()

    def poll(self, now_s: float) -> list[SensorSample]:
        out = []
        for sample in self._queue.drain():
            if self.monitor.observe(sample):
                out.append(sample)
                self._samples += 1
            else:
                self._errors += 1
        return out

    def faults(self, now_s: float) -> dict[str, str]:
        """Unhealthy sensor kinds of this source and why (a missing or vanished device, stale, stuck ...)."""
        out = {}
        for reader in self._readers:
            for kind in reader.device.kinds:
                sample_kind = SAMPLE_KIND[kind]
                reason = reader.vanished or self.monitor.fault(sample_kind, now_s)
                if reason:
                    out[sample_kind] = f"{reader.device.name}: {reason}"
        return out

    def status(self, now_s: float) -> SourceStatus:
        faults = self.faults(now_s)
        present = bool(self._readers) and not any(r.vanished for r in self._readers)
        reasons = [f"no IIO device {n!r}" for n in self._missing] + [f"{k} {r}" for k, r in faults.items()]
        return SourceStatus(now_s, present, present and not reasons, "; ".join(reasons), self._samples,
                            self._errors)

    def close(self) -> None:
        self._stop.set()
        for reader in self._readers:
            if reader.thread is not None and reader.thread.is_alive():
                reader.thread.join(timeout=1.0)
