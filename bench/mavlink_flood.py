"""A second process that floods a MAVLink UDP port with mixed valid and invalid frames.

``python -m bench.mavlink_flood HOST PORT RATE_HZ SECONDS [SEED]`` sends RATE_HZ
datagrams a second for SECONDS, one frame (or garbage) per datagram, and prints
how many it sent.  Half the traffic is well formed (GCS heartbeats, pilot input,
an unsupported command, a command for another system), half is not (a flipped
CRC, a truncated frame, an unknown message id, random bytes): what a noisy radio
or a misbehaving client delivers.
"""

from __future__ import annotations

import os
import random
import socket
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

__all__ = ["frame_mix", "flood"]

#: Datagrams sent per burst; bursts are paced so that the rate holds on average.
BURST = 20


def frame_mix(seed: int = 0) -> list[bytes]:
    """The datagrams one cycle of the flood sends, valid and invalid interleaved."""
    rng = random.Random(seed)
    gcs = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)

    def pack(message) -> bytes:
        return message.pack(gcs)

    heartbeat = pack(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    pilot = pack(mavlink.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    unsupported = pack(mavlink.MAVLink_command_long_message(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0))
    other_system = pack(mavlink.MAVLink_command_long_message(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    bad_crc = bytearray(heartbeat)
    bad_crc[-1] ^= 0xFF
    truncated = heartbeat[: len(heartbeat) // 2]
    unknown_id = bytearray(heartbeat)
    unknown_id[7:10] = (0xF0F0F0).to_bytes(3, "little")  # a msgid no dialect defines
    garbage = bytes(rng.randrange(256) for _ in range(64))
    return [heartbeat, bytes(bad_crc), pilot, truncated, unsupported, bytes(unknown_id), other_system, garbage]


def flood(host: str, port: int, rate_hz: float, seconds: float, seed: int = 0) -> int:
    """Send ``rate_hz`` datagrams a second to host:port for ``seconds``; returns the count sent."""
    mix = frame_mix(seed)
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        start = time.monotonic()
        while (now := time.monotonic()) - start < seconds:
            due = int((now - start) * rate_hz)
            while sent < due:
                for _ in range(min(BURST, due - sent)):
                    try:
                        sock.sendto(mix[sent % len(mix)], (host, port))
                    except OSError:  # nobody listening yet, or the buffer is full: the datagram is lost
                        pass
                    sent += 1
            time.sleep(BURST / rate_hz)
    return sent


if __name__ == "__main__":
    host, port, rate, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
    print(flood(host, port, rate, seconds, int(sys.argv[5]) if len(sys.argv) > 5 else 0))
