"""systemd's notification protocol (sd_notify): READY, WATCHDOG, STOPPING, STATUS.

The protocol is one datagram to the socket named by ``$NOTIFY_SOCKET`` (a path,
or an abstract name starting with '@'), so it is written here in a few lines
rather than pulled in as a dependency (``python3-systemd`` is a C extension that
a phone's Python may not have).  Without ``$NOTIFY_SOCKET`` (not under systemd)
every call does nothing.
"""

from __future__ import annotations

import os
import socket

__all__ = ["Notifier", "watchdog_interval_s"]


class Notifier:
    """Sends state changes to systemd when run under it."""

    def __init__(self, address: str | None = None) -> None:
        address = address if address is not None else os.environ.get("NOTIFY_SOCKET")
        self._socket = None
        if address:
            self._address = "\0" + address[1:] if address.startswith("@") else address
            self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            # Never block the event loop: a datagram the receiver's full queue
            # cannot take is dropped, as a missed watchdog feed would be.
            self._socket.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self._socket is not None

    def notify(self, state: str) -> None:
        """Send ``state`` (e.g. ``READY=1``) without blocking; errors are ignored, as sd_notify does."""
        if self._socket is None:
            return
        try:
            self._socket.sendto(state.encode(), self._address)
        except OSError:
            pass

    def ready(self, status: str = "") -> None:
        self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def watchdog(self) -> None:
        self.notify("WATCHDOG=1")

    def stopping(self) -> None:
        self.notify("STOPPING=1")

    def status(self, text: str) -> None:
        self.notify(f"STATUS={text}")


def watchdog_interval_s() -> float | None:
    """Half of systemd's WatchdogSec (``$WATCHDOG_USEC``) for this process, or None."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and pid.isdigit() and int(pid) != os.getpid()):
        return None
    return int(usec) / 2e6
