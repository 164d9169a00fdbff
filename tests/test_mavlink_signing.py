"""Message signing: the checker and the key file on their own, then a daemon that requires signatures."""

from __future__ import annotations

import stat

import pytest

from fcd.mavlink.dialect import encoder
from fcd.mavlink.signing import (SignatureChecker, Verdict, key_from_passphrase, load_key, signing_timestamp,
                                 store_key)
from mavlink_helpers import VehicleProcess, mavutil

pytestmark = pytest.mark.unit

M = mavutil.mavlink
KEY = key_from_passphrase("correct horse battery staple")
#: How long a reply may take [s]: only a hung daemon takes that long.
REPLY_S = 30.0


def _signed(key=KEY, stamp=None, link_id=0, system=255):
    tx = encoder(system, 190)
    tx.signing.secret_key, tx.signing.sign_outgoing, tx.signing.link_id = key, True, link_id
    tx.signing.timestamp = signing_timestamp() if stamp is None else stamp
    return tx


def test_the_checker_accepts_good_signatures_and_rejects_the_rest():
    tx = _signed()
    first = tx.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(tx)
    second = tx.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(tx)
    checker = SignatureChecker(KEY)
    assert checker.check(first) == Verdict.SIGNED
    assert checker.check(second) == Verdict.SIGNED
    assert checker.check(first) == Verdict.REPLAYED  # the same timestamp again
    assert checker.check(encoder(255, 190).heartbeat_encode(6, 8, 0, 0, 0, 3).pack(encoder(255, 190))) \
        == Verdict.UNSIGNED
    guess = _signed(key_from_passphrase("guess"))
    forged = guess.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(guess)
    assert checker.check(forged) == Verdict.BAD_SIGNATURE
    fresh = _signed(link_id=2)
    tampered = bytearray(fresh.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(fresh))
    tampered[12] ^= 1
    assert checker.check(bytes(tampered)) == Verdict.BAD_SIGNATURE
    stale = _signed(stamp=signing_timestamp() - 10 * 60 * 100_000, link_id=7)  # a new stream 10 min behind
    assert checker.check(stale.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(stale)) == Verdict.REPLAYED
    assert KEY.hex() not in repr(checker)


def test_the_key_file_is_private_and_a_zero_key_removes_it(tmp_path):
    path = tmp_path / "signing.key"
    store_key(path, KEY)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_key(path) == KEY
    store_key(path, bytes(32))
    assert not path.exists() and load_key(path) is None
    with pytest.raises(ValueError):
        store_key(path, b"short")


def _signed_client(vehicle, key=KEY):
    vehicle.client.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda *a: True)


@pytest.mark.e2e
def test_a_daemon_that_requires_signing(tmp_path):
    config = f'[signing]\nkey_path = "{tmp_path / "signing.key"}"\nrequire = true\n'
    with VehicleProcess(tmp_path, extra_config=config) as vehicle:
        # no key yet: everything is accepted, and SETUP_SIGNING installs one
        vehicle.mav.setup_signing_send(1, 1, list(KEY), signing_timestamp())
        # "signing on" is said once the key is stored and in use: the key file alone could appear
        # before the check is on, and an unsigned command sent then would be served
        assert vehicle.recv("STATUSTEXT", lambda m: m.text == "signing on", timeout=REPLY_S) is not None, \
            vehicle.log_tail()
        key_file = tmp_path / "signing.key"
        assert load_key(key_file) == KEY and stat.S_IMODE(key_file.stat().st_mode) == 0o600
        log = vehicle.log_tail()
        assert KEY.hex() not in log and str(list(KEY)) not in log

        # unsigned commands are dropped now
        vehicle.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        assert vehicle.recv("COMMAND_ACK", timeout=1.5) is None
        # a signed client is served, and the vehicle's frames are signed with the key
        _signed_client(vehicle)
        vehicle.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        ack = vehicle.recv("COMMAND_ACK", timeout=REPLY_S)
        assert ack is not None and ack.result == 0
        checker = SignatureChecker(KEY)
        assert checker.check(bytes(ack.get_msgbuf())) == Verdict.SIGNED

    with VehicleProcess(tmp_path, extra_config=config) as vehicle:  # the key survives a restart
        vehicle.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        assert vehicle.recv("COMMAND_ACK", timeout=1.5) is None
        _signed_client(vehicle)
        vehicle.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        assert vehicle.recv("COMMAND_ACK", timeout=REPLY_S) is not None
    assert "dropped unsigned 1" in vehicle.log_tail()  # counted, and reported at exit
