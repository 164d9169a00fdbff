"""The ESC gateway in Python: the sketch's logic on a real pty, for SITL and tests.

``protocols/esc_gateway.md`` is the contract; :class:`GatewayEmulator` is the
sketch's state machine (``firmware/arduino/esc_gateway/gw_logic.c``) written
again over :mod:`fcd.gateway.codec`, on a millisecond clock it is given, so the
daemon's real driver and codec can be flown end to end without an Arduino.

Two shells around it:

- :class:`PtyGateway`, in the daemon's own process, clocked by **simulated time**:
  the SITL steps it once per control period with the plant's time (lockstep,
  speedup or real time alike), so its 100 ms failsafe and 50 ms telemetry are
  exact in simulated time whatever the machine's load.  Its pty is real: the
  driver opens ``device`` (or a symlink to it) with pyserial.
- ``python -m sitl.gateway.emulator --pty``, a process clocked by the **monotonic
  clock** (real time), with the command-line interface of the simavr harness
  ``gwsim --pty``: it prints ``pty /dev/pts/N``, then ``state t_us=...
  pulse_us=a,b,c,d led=L`` on every change of the outputs and ``rx t_us=... n=N``
  on every read of host bytes, and takes ``adc MV`` (the A0 pin's voltage) and
  ``inject HEX`` (raw bytes to the host: garbage, corrupt frames) on stdin.    :func:`emulator_process` drives it as :class:`sitl.gateway.mcu.PtyMcu`
  drives the real sketch; it outlives its parent by :data:`ORPHAN_LINGER_S`, as
  a real gateway outlives a killed host, so the failsafe can be watched.
"""

from __future__ import annotations

import argparse
import os
import select
import sys
import time
import tty
from typing import Callable, Optional

from fcd.gateway.codec import (MOTORS, PULSE_MIN_US, Ack, Arm, Disarm, Led, MotorCommand, Ping, StatusFlags,
                               StreamDecoder, Telemetry, encode)

__all__ = ["FAILSAFE_TIMEOUT_MS", "TELEMETRY_PERIOD_MS", "ORPHAN_LINGER_S", "battery_adc_of_volts",
           "battery_mv_of_adc", "GatewayEmulator", "PtyGateway", "emulator_process", "main"]

#: No valid motor frame for this long while armed trips the failsafe [ms] (GW_FAILSAFE_TIMEOUT_MS).
FAILSAFE_TIMEOUT_MS = 100
#: Telemetry every this much of the gateway's clock [ms] (20 Hz).
TELEMETRY_PERIOD_MS = 50
#: A gateway process whose parent (its stdin) is gone keeps running this long [s], then exits.
ORPHAN_LINGER_S = 5.0
#: The divider of protocols/esc_gateway.md: 15 kOhm over 5 kOhm, AVcc 5.0 V, 10-bit ADC.
_DIVIDER_TOP_OHM, _DIVIDER_BOTTOM_OHM, _VREF_MV, _ADC_FULL_SCALE = 15000, 5000, 5000, 1023


def battery_adc_of_volts(voltage_v: float) -> int:
    """The A0 reading [counts, 0..1023] of a battery at ``voltage_v`` [V] through the divider."""
    pin_mv = voltage_v * 1000.0 * _DIVIDER_BOTTOM_OHM / (_DIVIDER_TOP_OHM + _DIVIDER_BOTTOM_OHM)
    return max(0, min(_ADC_FULL_SCALE, round(pin_mv * _ADC_FULL_SCALE / _VREF_MV)))


def battery_mv_of_adc(adc: int) -> int:
    """The telemetry's ``battery_mv`` [mV] of an A0 reading, rounded as the sketch does (gw_battery_mv)."""
    num = _VREF_MV * (_DIVIDER_TOP_OHM + _DIVIDER_BOTTOM_OHM) // _DIVIDER_BOTTOM_OHM
    return (adc * num + _ADC_FULL_SCALE // 2) // _ADC_FULL_SCALE


class GatewayEmulator:
    """The gateway's state machine and telemetry on a clock it is given; pure, no I/O.

    Parameters
    ----------
    failsafe_timeout_ms : int
        Motor-frame silence that trips the failsafe while armed [ms], 1..10000 (100).
    telemetry_period_ms : int
        Telemetry interval of the gateway's clock [ms], 1..10000 (50).

    Examples
    --------
    >>> gw = GatewayEmulator()
    >>> replies = gw.receive(encode(Arm(0)) + encode(MotorCommand(1, (1500,) * 4)), now_ms=0)
    >>> gw.pulse_us, bool(gw.flags & StatusFlags.ARMED)
    ((1500, 1500, 1500, 1500), True)
    >>> gw.failsafe_due_ms()
    100
    >>> _ = gw.tick(100); gw.pulse_us, gw.flags
    ((1000, 1000, 1000, 1000), <StatusFlags.FAILSAFE: 2>)
    """

    def __init__(self, failsafe_timeout_ms: int = FAILSAFE_TIMEOUT_MS,
                 telemetry_period_ms: int = TELEMETRY_PERIOD_MS) -> None:
        for name, value in (("failsafe_timeout_ms", failsafe_timeout_ms),
                            ("telemetry_period_ms", telemetry_period_ms)):
            if not 1 <= value <= 10000:
                raise ValueError(f"{name} = {value!r} is invalid: allowed 1..10000")
        self.failsafe_timeout_ms = failsafe_timeout_ms
        self.telemetry_period_ms = telemetry_period_ms
        self.decoder = StreamDecoder()
        self.flags = StatusFlags(0)
        self.pulse_us: tuple[int, ...] = (PULSE_MIN_US,) * MOTORS
        self.battery_adc = 0
        self.last_sequence = 0
        self.dropped_frames = 0
        self._have_sequence = False
        self._last_motor_ms = 0
        self._next_telemetry_ms = telemetry_period_ms  # the sketch's first report: one period after reset
        self._sequence = 0
        #: Gateway clock [ms] of the last valid motor frame applied, and of the last failsafe trip.
        self.last_motor_ms: Optional[int] = None
        self.failsafe_tripped_ms: Optional[int] = None

    def _frame(self, frame_type, **fields) -> bytes:
        frame = frame_type(self._sequence, **fields)
        self._sequence = (self._sequence + 1) % 256
        return encode(frame)

    def _count_sequence(self, sequence: int) -> None:
        if self._have_sequence and sequence != self.last_sequence:
            self.dropped_frames = (self.dropped_frames + (sequence - self.last_sequence - 1) % 256) % 65536
        self._have_sequence = True
        self.last_sequence = sequence

    def receive(self, data: bytes, now_ms: int) -> bytes:
        """Take host bytes at ``now_ms`` [ms]; returns the acknowledgements to send back."""
        replies = b""
        for frame in self.decoder.feed(data):
            if not isinstance(frame, (MotorCommand, Arm, Disarm, Led, Ping)):
                continue  # gateway-to-host frames are not for us
            self._count_sequence(frame.sequence)
            if isinstance(frame, MotorCommand):
                if self.flags & StatusFlags.ARMED:
                    self.pulse_us = frame.pulse_us
                    self._last_motor_ms = now_ms
                    self.last_motor_ms = now_ms
                continue
            if isinstance(frame, Arm) and not self.flags & StatusFlags.ARMED:
                # Minimum until a motor frame after this arm; the failsafe clock starts now.
                self.flags = (self.flags | StatusFlags.ARMED) & ~StatusFlags.FAILSAFE
                self._last_motor_ms = now_ms
                self.pulse_us = (PULSE_MIN_US,) * MOTORS
            elif isinstance(frame, Disarm):
                self.flags &= ~StatusFlags.ARMED
                self.pulse_us = (PULSE_MIN_US,) * MOTORS
            elif isinstance(frame, Led):
                self.flags = self.flags | StatusFlags.LED if frame.on else self.flags & ~StatusFlags.LED
            kind = {Arm: 0x02, Disarm: 0x03, Led: 0x04, Ping: 0x05}[type(frame)]
            replies += self._frame(Ack, acked_type=kind, acked_sequence=frame.sequence, flags=self.flags)
        return replies

    def failsafe_due_ms(self) -> Optional[int]:
        """When the failsafe trips if no motor frame comes first [ms], or None while not armed."""
        return self._last_motor_ms + self.failsafe_timeout_ms if self.flags & StatusFlags.ARMED else None

    def next_event_ms(self) -> int:
        """The gateway clock's next instant [ms] at which :meth:`tick` has something to do."""
        due = self.failsafe_due_ms()
        return self._next_telemetry_ms if due is None else min(due, self._next_telemetry_ms)

    def tick(self, now_ms: int) -> bytes:
        """Advance the gateway's clock to ``now_ms`` [ms]: the failsafe check, then telemetry if due."""
        due = self.failsafe_due_ms()
        if due is not None and now_ms >= due:
            self.flags = (self.flags & ~StatusFlags.ARMED) | StatusFlags.FAILSAFE
            self.pulse_us = (PULSE_MIN_US,) * MOTORS
            self.failsafe_tripped_ms = due
        if now_ms < self._next_telemetry_ms:
            return b""
        self._next_telemetry_ms = max(self._next_telemetry_ms + self.telemetry_period_ms, now_ms)
        c = self.decoder.counters
        return self._frame(Telemetry, uptime_ms=now_ms % 2**32, battery_mv=battery_mv_of_adc(self.battery_adc),
                           battery_adc=self.battery_adc, flags=self.flags, last_sequence=self.last_sequence,
                           crc_errors=c.crc_errors % 65536, header_errors=c.header_errors % 65536,
                           rejected_frames=c.rejected_frames % 65536, dropped_frames=self.dropped_frames,
                           rx_overruns=0, pulse_us=self.pulse_us)


def _raw_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line discipline, before any driver opens it
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


class PtyGateway:
    """A :class:`GatewayEmulator` behind a real pty, stepped by its owner's (simulated) clock.

    Parameters
    ----------
    emulator : GatewayEmulator, optional
    link_path : str, optional
        A symlink to create to the pty's slave; the driver opens it, and
        :meth:`unplug` / :meth:`plug` remove and re-create it as a USB device
        vanishes and comes back.
    lockstep_wait_s : float
        Wall time [s], 0..1, to wait for bytes the other end has in flight
        (default 0.01): in lockstep, simulated time moves as fast as the machine,
        and the kernel hands pty bytes over asynchronously; waiting this much at
        most keeps every frame in the period it was sent in. 0 never waits.

    Attributes
    ----------
    device : str
        The driver's path: ``link_path`` if given, else the slave's ``/dev/pts/N``.
    silent : bool
        True makes the gateway deaf and mute (a hung or unpowered board; the
        outputs still follow its own clock).
    """

    def __init__(self, emulator: GatewayEmulator | None = None, link_path: str | None = None,
                 lockstep_wait_s: float = 0.01) -> None:
        if not 0.0 <= lockstep_wait_s <= 1.0:
            raise ValueError(f"lockstep_wait_s = {lockstep_wait_s!r} is invalid: allowed 0..1")
        self.emulator = emulator or GatewayEmulator()
        self.link_path = link_path
        self.lockstep_wait_s = lockstep_wait_s
        self.silent = False
        self._master: Optional[int] = None
        self._slave: Optional[int] = None
        self.pts = ""
        self.plug()

    @property
    def device(self) -> str:
        return self.link_path or self.pts

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def plug(self) -> None:
        """Create a fresh pty (and the symlink): the USB device appears."""
        if self.plugged:
            return
        self._master, self._slave, self.pts = _raw_pty()
        if self.link_path:
            try:
                os.unlink(self.link_path)
            except FileNotFoundError:
                pass
            os.symlink(self.pts, self.link_path)

    def unplug(self) -> None:
        """Remove the symlink and destroy the pty: the USB device vanishes."""
        if self.link_path:
            try:
                os.unlink(self.link_path)
            except FileNotFoundError:
                pass
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None

    def _wait(self, fd: Optional[int]) -> None:
        if fd is not None and self.lockstep_wait_s > 0:
            select.select([fd], [], [], self.lockstep_wait_s)

    def receive(self, now_ms: int, wait: bool = False) -> None:
        """Take what the host sent, stamped ``now_ms`` [ms]; ``wait`` first waits for bytes in flight."""
        if not self.plugged or self.silent:
            return
        if wait:
            self._wait(self._master)
        data = b""
        while True:
            try:
                chunk = os.read(self._master, 4096)
            except (BlockingIOError, OSError):
                break
            if not chunk:
                break
            data += chunk
        if data:
            self._write(self.emulator.receive(data, now_ms))

    def tick(self, now_ms: int, wait: bool = False) -> None:
        """Advance the gateway's clock; telemetry due goes out (``wait``: until the host can read it)."""
        out = self.emulator.tick(now_ms)
        if out and self.plugged and not self.silent:
            self._write(out)
            if wait:
                self._wait(self._slave)

    def inject(self, data: bytes) -> None:
        """Send raw bytes to the host: garbage, a cut or a corrupt frame."""
        self._write(data)

    def _write(self, data: bytes) -> None:
        if data and self.plugged:
            try:
                os.write(self._master, data)
            except (BlockingIOError, OSError):
                pass  # a full pty drops bytes, as a disconnected USB port would

    def close(self) -> None:
        self.unplug()


# -- the real-time process: gwsim --pty's interface --------------------------------------------


def _serve(out: Callable[[str], None]) -> int:
    master, slave, name = _raw_pty()
    out(f"pty {name}")
    gateway = GatewayEmulator()
    start = time.monotonic()
    stdin_open, orphaned_at, line = True, None, b""
    reported = None
    os.set_blocking(sys.stdin.fileno(), False)

    def now_us() -> int:
        return int((time.monotonic() - start) * 1e6)

    while True:
        # Sleep until host bytes, a stdin line or the gateway's next event (its clock ticks every 1 ms).
        wait_s = min(max((gateway.next_event_ms() + 1) / 1000.0 - (time.monotonic() - start), 0.0), 0.01)
        readable, _, _ = select.select([master] + ([sys.stdin.fileno()] if stdin_open else []), [], [], wait_s)
        t_us = now_us()
        if master in readable:
            try:
                data = os.read(master, 4096)
            except OSError:
                data = b""
            if data:
                out(f"rx t_us={t_us} n={len(data)}")
                _write_all(master, gateway.receive(data, t_us // 1000))
        if stdin_open and sys.stdin.fileno() in readable:
            chunk = os.read(sys.stdin.fileno(), 4096)
            if not chunk:
                stdin_open, orphaned_at = False, time.monotonic()
            line += chunk
            while b"\n" in line:
                command, line = line.split(b"\n", 1)
                words = command.decode(errors="replace").split()
                if words[:1] == ["adc"] and len(words) == 2:
                    gateway.battery_adc = max(0, min(1023, round(int(words[1]) * 1023 / 5000)))
                elif words[:1] == ["inject"] and len(words) == 2:  # raw bytes to the host: garbage, bad frames
                    _write_all(master, bytes.fromhex(words[1]))
                elif words[:1] == ["quit"]:
                    return 0
        _write_all(master, gateway.tick(now_us() // 1000))
        state = (gateway.pulse_us, int(bool(gateway.flags & StatusFlags.LED)))
        if state != reported:
            reported = state
            out(f"state t_us={now_us()} pulse_us={','.join(map(str, state[0]))} led={state[1]}")
        if orphaned_at is not None and time.monotonic() - orphaned_at > ORPHAN_LINGER_S:
            return 0


def _write_all(fd: int, data: bytes) -> None:
    if data:
        try:
            os.write(fd, data)
        except OSError:
            pass  # a full pty drops bytes, as the harness does


def main(argv: list[str] | None = None) -> int:
    """``python -m sitl.gateway.emulator --pty``: the emulator on a fresh pty, in real time."""
    parser = argparse.ArgumentParser(prog="python -m sitl.gateway.emulator", description=__doc__.split("\n")[0])
    parser.add_argument("--pty", action="store_true", required=True, help="serve on a fresh pseudo-terminal")
    parser.parse_args(argv)

    def out(text: str) -> None:
        try:
            print(text, flush=True)
        except BrokenPipeError:
            pass

    try:
        return _serve(out)
    except KeyboardInterrupt:
        return 0


def emulator_process(battery_pin_mv: int = 0, record_path=None):
    """``python -m sitl.gateway.emulator --pty`` as a child process, driven as the simulated sketch is.

    Returns
    -------
    sitl.gateway.mcu.PtyMcu
        With the emulator's command line instead of ``gwsim``'s; see its parameters.
    """
    from sitl.gateway.mcu import PtyMcu

    return PtyMcu.from_command([sys.executable, "-m", "sitl.gateway.emulator", "--pty"],
                               battery_pin_mv=battery_pin_mv, record_path=record_path)


if __name__ == "__main__":
    sys.exit(main())
