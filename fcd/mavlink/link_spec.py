"""Link strings: how a MAVLink link of the vehicle is written in the config and after ``fcd run --out``.

The spellings are MAVProxy's ``--out`` (and ``sim_vehicle.py --out``), read
from the vehicle's side: every link is one the vehicle opens.  pymavlink's
``mavutil.mavlink_connection`` reads ``udp:HOST:PORT`` as *listen* when it is a
``--master`` and as *send* when MAVProxy opens it as an ``--out`` (it passes
``input=False``); an fcd link is always an output in that sense, so here:

=========================  ==========  ===============================================
string                     kind        what the vehicle does
=========================  ==========  ===============================================
``udpout:HOST:PORT``       udpout      sends to HOST:PORT from a port of its own, answers there
``udp:HOST:PORT``          udpout      the same (MAVProxy ``--out udp:...``)
``ADDRESS:PORT``           udpout      the same (MAVProxy ``--out 127.0.0.1:14550``)
``udpin:HOST:PORT``        udpin       listens on HOST:PORT, answers whoever spoke
``tcpin:HOST:PORT``        tcpin       a TCP server on HOST:PORT, several clients at once
``tcp:HOST:PORT``          tcp         a TCP client of a ground station listening there
``serial:DEVICE:BAUD``     serial      a serial device (a telemetry radio)
=========================  ==========  ===============================================

The bare form takes an IPv4 address or ``localhost`` only, so that a mistyped kind
(``udpot:...``) is refused here rather than looked up as a host name.  Pure: no sockets
here (:mod:`fcd.mavlink.links` opens them).
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

__all__ = ["LinkSpec", "parse_link", "LINK_KINDS"]

#: The link kinds, after the MAVProxy aliases are resolved.
LINK_KINDS = ("udpout", "udpin", "tcpin", "tcp", "serial")
_ALIASES = {"udp": "udpout"}


@dataclass(frozen=True, slots=True)
class LinkSpec:
    """One link string, understood.

    Attributes
    ----------
    text : str
        The string as written (what logs and errors show).
    kind : str
        One of :data:`LINK_KINDS`.
    host : str
        The address (for ``serial`` the device).
    port : int
        The port (for ``serial`` the baud rate).
    """

    text: str
    kind: str
    host: str
    port: int


def _is_address(host: str) -> bool:
    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        return host == "localhost"
    return True


def parse_link(text: str) -> LinkSpec:
    """The :class:`LinkSpec` of ``text``; ``ValueError`` with one line saying what is wrong.

    Examples
    --------
    >>> parse_link("udp:127.0.0.1:14550")
    LinkSpec(text='udp:127.0.0.1:14550', kind='udpout', host='127.0.0.1', port=14550)
    >>> parse_link("192.168.1.5:14550").kind
    'udpout'
    >>> parse_link("tcp:gcs.local:5760").kind, parse_link("serial:/dev/ttyUSB0:57600").host
    ('tcp', '/dev/ttyUSB0')
    >>> parse_link("tcpin:0.0.0.0:70000")
    Traceback (most recent call last):
    ...
    ValueError: 'tcpin:0.0.0.0:70000' is not tcpin:HOST:PORT with a port in 1..65535
    """
    prefix, _, rest = text.partition(":")
    if rest.isdigit() and _is_address(prefix):
        prefix, rest = "udpout", text  # MAVProxy's bare HOST:PORT output
    kind = _ALIASES.get(prefix, prefix)
    if kind not in LINK_KINDS:
        raise ValueError(f"{text!r}: the link kind must be udpout (or udp), udpin, tcpin, tcp or serial")
    host, _, number = rest.rpartition(":")
    if kind == "serial":
        if not host or not number.isdigit() or int(number) == 0:
            raise ValueError(f"{text!r} is not serial:DEVICE:BAUD")
    elif not host or not number.isdigit() or not 0 < int(number) < 65536:
        raise ValueError(f"{text!r} is not {prefix}:HOST:PORT with a port in 1..65535")
    return LinkSpec(text, kind, host, int(number))
