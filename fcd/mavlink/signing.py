"""MAVLink 2 message signing: the key on disk, the check of incoming frames, and the counters.

A signed frame ends in a 13-byte trailer: link id (1 byte), a 48-bit
timestamp in 10 us units since 2015-01-01 00:00 UTC, and the first 6 bytes of
SHA-256 over key + the frame up to and including the link id and timestamp
(header, payload, CRC, link id, timestamp).  :class:`SignatureChecker` is
pure: it takes a frame's bytes and answers :class:`Verdict`; it rejects a
timestamp that does not advance on its stream (link id, system, component),
and a new stream more than a minute behind the vehicle's clock.

The key (32 bytes, set by SETUP_SIGNING) is stored in a file of mode 0600,
written atomically, and is never logged or sent anywhere.  An all-zero key
disables signing and removes the file.  Outgoing frames are signed once a key
exists (pymavlink's encoder does the signing).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import tempfile
import time
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

__all__ = ["Verdict", "SignatureChecker", "load_key", "store_key", "key_from_passphrase", "signing_timestamp",
           "SIGNATURE_LEN", "KEY_LEN", "UNSIGNED_ALLOWED", "SigningCounters"]

SIGNATURE_LEN = 13
KEY_LEN = 32
#: MAVLink 2's incompat flag for a signed frame.
_SIGNED_FLAG = 0x01
#: 2015-01-01T00:00:00Z as a Unix time [s].
_EPOCH_2015_S = 1420070400
#: A new stream may start at most this far behind the vehicle's clock [10 us].
NEW_STREAM_SLACK = 60 * 100_000
#: Message ids accepted unsigned even when signing is required: RADIO_STATUS (a radio cannot sign).
UNSIGNED_ALLOWED = frozenset({109})


class Verdict(Enum):
    """What :meth:`SignatureChecker.check` found."""

    SIGNED = "signed"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"
    REPLAYED = "replayed"


def signing_timestamp(now_s: float | None = None) -> int:
    """The signing clock at Unix time ``now_s`` (default: now) [10 us since 2015-01-01].

    Examples
    --------
    >>> signing_timestamp(1420070401.0)
    100000
    """
    now_s = time.time() if now_s is None else now_s
    return max(int((now_s - _EPOCH_2015_S) * 100_000), 0)


def key_from_passphrase(passphrase: str) -> bytes:
    """The key MAVProxy's ``signing setup <passphrase>`` derives: SHA-256 of the passphrase."""
    return hashlib.sha256(passphrase.encode()).digest()


@dataclass
class SigningCounters:
    """Frames dropped by the signing check."""

    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    accepted_signed: int = 0
    by_kind: dict = field(default_factory=dict)

    @property
    def dropped(self) -> int:
        return self.unsigned + self.bad_signature + self.replayed


class SignatureChecker:
    """Checks the signature of incoming MAVLink 2 frames against one key.

    Parameters
    ----------
    key : bytes
        32 bytes.
    now : callable, optional
        The signing clock (:func:`signing_timestamp`); injectable for tests.
    """

    def __init__(self, key: bytes, now=signing_timestamp) -> None:
        if len(key) != KEY_LEN:
            raise ValueError("a signing key is 32 bytes")
        self._key = bytes(key)
        self._now = now
        self._streams: dict[tuple[int, int, int], int] = {}
        self.timestamp = now()

    def __repr__(self) -> str:  # never show the key
        return f"SignatureChecker(streams={len(self._streams)})"

    def check(self, frame: bytes) -> Verdict:
        """The verdict on one whole MAVLink 2 frame (magic 0xFD ... signature)."""
        if len(frame) < 12 + SIGNATURE_LEN or frame[0] != 0xFD or not frame[2] & _SIGNED_FLAG:
            return Verdict.UNSIGNED
        body, trailer = frame[:-6], frame[-6:]
        link_id = frame[-13]
        stamp = int.from_bytes(frame[-12:-6], "little")
        expected = hashlib.sha256(self._key + body).digest()[:6]
        if not hmac.compare_digest(expected, trailer):
            return Verdict.BAD_SIGNATURE
        stream = (link_id, frame[5], frame[6])
        self.timestamp = max(self.timestamp, self._now())
        last = self._streams.get(stream)
        if (last is not None and stamp <= last) or (last is None and stamp + NEW_STREAM_SLACK < self.timestamp):
            return Verdict.REPLAYED
        self._streams[stream] = stamp
        self.timestamp = max(self.timestamp, stamp)
        return Verdict.SIGNED


def load_key(path: Path | str) -> bytes | None:
    """The stored key, or None when there is none (or the file is not a key)."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return None
    return data if len(data) == KEY_LEN and any(data) else None


def store_key(path: Path | str, key: bytes) -> None:
    """Store ``key`` in ``path`` (mode 0600, atomically); an all-zero key removes the file."""
    path = Path(path)
    if len(key) != KEY_LEN:
        raise ValueError("a signing key is 32 bytes")
    if not any(key):
        path.unlink(missing_ok=True)
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)  # mkstemp: mode 0600
    try:
        os.fchmod(fd, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
