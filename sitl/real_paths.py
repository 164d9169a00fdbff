"""SITL through the real sensor paths: the plant writes an IIO tree and a receiver's NMEA; the daemon reads them.

``[sitl] sensor_path = "iio-gpsd"``: the plant still flies, but its samples do
not go to the flight core.  Each period :class:`RealPathSensors`

1. advances the plant (through the simulated gateway, as ``fcd run --sitl``
   always does) and takes the sensor samples due meanwhile;
2. writes the inertial and barometer samples into an IIO tree
   (:class:`sitl.iio_tree.IioTree`: raw counts in sysfs files, scans into the
   character device's FIFO) and each GNSS fix as the NMEA sentences of one
   receiver epoch (:func:`sitl.nmea_log.epoch_sentences`) onto a pty;
3. waits (at most :data:`HAND_OVER_TIMEOUT_S` of wall time) until the IIO
   reader thread has taken the scans it wrote, and returns what the daemon's
   own sources read back: the IIO source
   (:class:`fcd.sensors.iio.IioSource`) on the tree, and the gpsd source
   (:class:`fcd.sensors.gnss.gpsd.GpsdSource`) on a real gpsd that reads the pty.

Why gpsd on a pty, not gpsfake
    gpsfake replays a finished log at its own pace, so it cannot follow a plant
    that is flying now, and at ``--speedup`` or ``--lockstep`` its wall-clock
    pacing would not match the simulated time at all.  gpsd started on the
    pty's slave side (``gpsd -N -n -b -S PORT /dev/pts/N``) sees exactly what
    it sees from a USB receiver, a tty delivering NMEA, and its JSON goes to
    the same :class:`~fcd.sensors.gnss.gpsd.GpsdSource` the vehicle uses; the
    plant writes each epoch when the simulated receiver has it.  ``-b`` keeps
    gpsd from reconfiguring the "receiver" (a pty ignores baud rates and
    u-blox configuration messages anyway).
Timing
    The sources stamp samples on the daemon's clock, which is the plant's
    simulated time: the IIO scans carry their own timestamps; sysfs reads and
    gpsd reports are stamped when they arrive, so they are late by the wall
    time they took multiplied by the speed-up (a few ms of gpsd at 1x).
"""

from __future__ import annotations

import logging
import os
import pty
import shutil
import subprocess
import tempfile
import time
import tty
from datetime import timedelta
from pathlib import Path

from fcd.messages import GnssSample, SensorSample
from sitl.iio_tree import IioTree

__all__ = ["RealPathSensors", "GpsdOnPty", "IIO_DEVICES"]

log = logging.getLogger(__name__)

#: The IIO devices the tree has, the names ``[sensors.iio] devices`` should list.
IIO_DEVICES = ("mpu9250", "bmp280")
#: Longest wall-clock wait for the IIO reader to take a period's scans [s].
HAND_OVER_TIMEOUT_S = 0.05


class GpsdOnPty:
    """A real gpsd reading NMEA that this process writes to a pty.

    Parameters
    ----------
    port : int
        gpsd's TCP port (a free one: :func:`sitl.loopback.free_port`).
    """

    def __init__(self, port: int) -> None:
        gpsd = shutil.which("gpsd") or ("/usr/sbin/gpsd" if os.path.exists("/usr/sbin/gpsd") else None)
        if gpsd is None:
            raise RuntimeError("gpsd missing: install the Debian packages gpsd and gpsd-clients")
        self.port = port
        self._master, slave = pty.openpty()
        tty.setraw(slave)
        self.device = os.ttyname(slave)
        os.chmod(self.device, 0o666)  # gpsd drops root for its own user before it opens devices
        self._slave = slave
        os.set_blocking(self._master, False)
        self.process = subprocess.Popen([gpsd, "-N", "-n", "-b", "-S", str(port), self.device],
                                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, start_new_session=True)
        self.dropped_bytes = 0

    def write(self, text: str) -> None:
        """Send NMEA to gpsd (what does not fit in the pty now is dropped, as a UART overrun would)."""
        data = text.encode("ascii")
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        self.dropped_bytes += len(data) - written

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class RealPathSensors:
    """A SITL plant source whose samples reach the daemon through IIO and gpsd (module docstring).

    Parameters
    ----------
    plant : sitl.gateway_plant._PlantSource
        The plant behind its simulated gateway; its ``read`` advances it one period.
    sensors : dict
        The ``[sensors]`` config: ``iio`` (its ``devices``, ``rotation``, ...) and ``gnss`` (``port``:
        where gpsd listens); ``iio.root`` and ``iio.dev_root`` are replaced by the tree's.
    workdir : path, optional
        Where the tree goes (default a new temporary directory, removed on close).
    mount_matrix : str
        The simulated board's mount matrix (:class:`sitl.iio_tree.IioTree`).
    """

    def __init__(self, plant, sensors: dict, workdir: str | os.PathLike | None = None,
                 mount_matrix: str = "1, 0, 0; 0, 1, 0; 0, 0, 1") -> None:
        from fcd.sensors.hub import SourceHub, make_sources
        from sitl.nmea_log import DEFAULT_START_UTC

        self.plant = plant
        self.simulation = plant.simulation
        self._own_workdir = workdir is None
        self.workdir = Path(workdir or tempfile.mkdtemp(prefix="fcd-sitl-iio-"))
        self.tree = IioTree(self.workdir, mount_matrix=mount_matrix)
        self.gpsd = None
        config = dict(sensors)
        if config["gnss"]["kind"] != "none":
            self.gpsd = GpsdOnPty(config["gnss"]["port"])
            config["gnss"] = dict(config["gnss"], kind="gpsd", host="127.0.0.1")
        self._start_utc = DEFAULT_START_UTC
        sources = make_sources(config, clock=plant.now_s, simulated_clock=True,
                               iio_root=str(self.tree.devices_dir), iio_dev_root=str(self.tree.dev_dir))
        self.hub = SourceHub(sources, clock=plant.now_s)
        self.hub.start()
        from fcd.sensors.iio import IioSource

        self._iio = next((s for s in sources if isinstance(s, IioSource)), None)

    @property
    def gateway(self):
        return self.plant.gateway

    @property
    def failed_sensors(self):
        return self.plant.failed_sensors

    def now_s(self) -> float:
        return self.plant.now_s()

    def truth(self):
        return self.plant.truth()

    def _write_gnss(self, sample: GnssSample) -> None:
        from sitl.nmea_log import epoch_sentences

        if self.gpsd is None or not (sample.fix_type >= 3):
            return
        velocity = self.simulation.plant.truth().velocity_enu_mps
        utc = self._start_utc + timedelta(seconds=sample.t_s)
        self.gpsd.write("".join(epoch_sentences(sample, utc, (velocity[0], velocity[1]))))

    def read(self) -> list[SensorSample]:
        samples = self.plant.read()
        self.tree.write(samples)
        for sample in samples:
            if type(sample) is GnssSample:
                self._write_gnss(sample)
        self._hand_over()
        return self.hub.read()

    def _hand_over(self) -> None:
        """Wait (briefly, in wall time) until the IIO reader has queued the scans just written.

        A real IMU's scans reach the reader thread within microseconds of the
        period; in SITL, and above all in lockstep, the simulated clock runs
        ahead of the reader thread's wall-clock scheduling, so without this a
        busy machine would make the simulated IMU look stale.
        """
        iio = self._iio
        if iio is None:
            return
        deadline = time.monotonic() + HAND_OVER_TIMEOUT_S
        while iio.scans_read < self.tree.scans_written and time.monotonic() < deadline:
            time.sleep(0.0001)

    def sensor_faults(self) -> dict[str, str]:
        return self.hub.sensor_faults()

    def close(self) -> None:
        try:
            self.hub.close()
            self.tree.close()
            if self.gpsd is not None:
                self.gpsd.close()
        finally:
            self.plant.close()
            if self._own_workdir:
                shutil.rmtree(self.workdir, ignore_errors=True)
