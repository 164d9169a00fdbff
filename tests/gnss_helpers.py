"""What the GNSS source tests share: waiting on a running source, seeing its loss, a re-pluggable pty."""

import os
import time

__all__ = ["wait_status", "watch_loss", "Receiver"]


def wait_status(source, condition, timeout_s: float):
    """Poll ``source`` until ``condition(status)``; (that status, the samples polled meanwhile)."""
    deadline = time.monotonic() + timeout_s
    samples = []
    while time.monotonic() < deadline:
        samples += source.poll(time.monotonic())
        status = source.status(time.monotonic())
        if condition(status):
            return status, samples
        time.sleep(0.02)
    raise AssertionError(f"timed out; last status {source.status(time.monotonic())}")


def watch_loss(source, timeout_s: float = 60.0):
    """Take statuses every few ms until one is unhealthy.

    Returns (healthy_now_s, loss_now_s, the unhealthy status, the samples polled):
    the monotonic times of the last healthy and the first unhealthy status.
    """
    samples = []
    healthy_now_s = time.monotonic()
    deadline = healthy_now_s + timeout_s
    while True:
        samples += source.poll(time.monotonic())
        now_s = time.monotonic()
        status = source.status(now_s)
        if not status.healthy:
            return healthy_now_s, now_s, status, samples + source.poll(time.monotonic())
        healthy_now_s = now_s
        assert now_s < deadline, "never lost"
        time.sleep(0.005)


class Receiver:
    """A serial receiver on a pty, behind a stable link like /dev/serial/by-id: unplug and plug again.

    Parameters
    ----------
    link : Path
        The path the source opens; it points at the current pty's slave.
    """

    def __init__(self, link) -> None:
        self.link = link
        self._fds: tuple[int, int] | None = None
        self.plug()

    def plug(self) -> None:
        master, slave = os.openpty()
        self._fds = (master, slave)
        temporary = self.link.with_name(self.link.name + ".new")
        os.symlink(os.ttyname(slave), temporary)
        os.replace(temporary, self.link)

    def read(self, size: int, timeout_s: float) -> bytes:
        """What the source wrote to the receiver: ``size`` bytes, or fewer after ``timeout_s``."""
        import select

        data = b""
        deadline = time.monotonic() + timeout_s
        while len(data) < size and time.monotonic() < deadline:
            if select.select([self._fds[0]], [], [], 0.05)[0]:
                data += os.read(self._fds[0], size - len(data))
        return data

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self._fds[0], view):]

    def unplug(self) -> None:
        for fd in self._fds or ():
            os.close(fd)
        self._fds = None
