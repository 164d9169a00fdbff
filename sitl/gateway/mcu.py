"""The ESC gateway sketch on a simulated ATmega2560: drivers for the simavr harness ``gwsim``.

Two ways to run it (``firmware/arduino/sim/gwsim.c``):

- :class:`ScriptedMcu`, for deterministic tests: simulated time moves only when
  told to, UART bytes enter at the simulated baud rate, the outputs' pulse widths
  are measured from pin changes in simulated cycles.
- :class:`PtyMcu`, for end-to-end runs: the sketch's UART0 on a fresh
  pseudo-terminal, in real time, so that a real serial driver can open
  :attr:`PtyMcu.device`; the harness reports every change of the outputs.

:func:`build_firmware` builds the ELF and the harness with ``make firmware``
(avr-gcc, libsimavr; ``make toolchain`` installs them).
"""

from __future__ import annotations

import pathlib
import queue
import re
import subprocess
import threading
import time
from dataclasses import dataclass
from sitl.loopback import stop_process

__all__ = ["ROOT", "FAILSAFE_BOUND_US", "FirmwareBuild", "build_firmware", "Pulses", "ScriptedMcu", "McuState",
           "PtyMcu", "drop_after_last_rx"]

ROOT = pathlib.Path(__file__).resolve().parents[2]
#: The failsafe bound the tests check in the gateway's own time [us]: the sketch's 100 ms without a
#: motor frame, its 1 ms tick and one PWM period (2.04 ms), with margin.
FAILSAFE_BOUND_US = 120_000


@dataclass(frozen=True)
class FirmwareBuild:
    """Paths of the built sketch and harness.

    Parameters
    ----------
    elf : pathlib.Path
        The sketch at the default pulse rate (490 Hz).
    elf_50hz : pathlib.Path
        The sketch at 50 Hz.
    elf_arduino : pathlib.Path
        The sketch built as the Arduino IDE does, on Debian's Arduino core.
    harness : pathlib.Path
        The ``gwsim`` executable.
    host_tests : pathlib.Path
        The sanitized host tests of the C codec and state machine.
    """

    elf: pathlib.Path
    elf_50hz: pathlib.Path
    elf_arduino: pathlib.Path
    harness: pathlib.Path
    host_tests: pathlib.Path


def build_firmware(root: pathlib.Path = ROOT) -> FirmwareBuild:
    """Run ``make firmware`` (a no-op when up to date) and return what it built.

    Parameters
    ----------
    root : pathlib.Path
        The repository, whose ``build/`` receives the outputs.

    Raises
    ------
    RuntimeError
        With make's output, when the build fails (for example with no avr-gcc:
        ``make toolchain`` installs it).
    """
    result = subprocess.run(["make", "-s", "firmware"], cwd=root, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"make firmware failed:\n{result.stdout}{result.stderr}")
    build = root / "build"
    return FirmwareBuild(build / "esc_gateway.elf", build / "esc_gateway_50hz.elf",
                         build / "esc_gateway_arduino.elf",
                         build / "gwsim", build / "gw_host_tests")


@dataclass(frozen=True)
class Pulses:
    """The last complete pulse of each output, measured from simulated pin changes.

    Parameters
    ----------
    t_us : float
        Simulated time of the measurement [us].
    high_us : tuple of 4 float
        High time of M1..M4 [us]; 0 before the first complete pulse.
    period_us : tuple of 4 float
        Rising edge to rising edge [us].
    last_fall_us : tuple of 4 float
        Simulated time of each output's last falling edge [us].
    """

    t_us: float
    high_us: tuple[float, ...]
    period_us: tuple[float, ...]
    last_fall_us: tuple[float, ...]


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(","))


class ScriptedMcu:
    """The sketch in simulated time, driven one command at a time.

    Parameters
    ----------
    elf : pathlib.Path
        The sketch to load.
    harness : pathlib.Path
        The ``gwsim`` executable.

    Examples
    --------
    ::

        build = build_firmware()
        with ScriptedMcu(build.elf, build.harness) as mcu:
            mcu.run_us(20_000)
            mcu.pulses().high_us      # about (1000.0, 1000.0, 1000.0, 1000.0)
    """

    def __init__(self, elf: pathlib.Path, harness: pathlib.Path) -> None:
        self._process = subprocess.Popen([str(harness), str(elf)], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, text=True, bufsize=1)

    def _ask(self, line: str) -> str:
        assert self._process.stdin is not None and self._process.stdout is not None
        self._process.stdin.write(line + "\n")
        self._process.stdin.flush()
        answer = self._process.stdout.readline().strip()
        if not answer or answer.startswith("error"):
            raise RuntimeError(f"gwsim: {line!r} -> {answer or 'no answer'}")
        return answer

    def run_us(self, duration_us: int) -> float:
        """Advance simulated time by ``duration_us`` [us], >= 0; returns the new time [us]."""
        return float(self._ask(f"run {int(duration_us)}").split("t_us=")[1])

    def time_us(self) -> float:
        """Simulated time since reset [us]."""
        return float(self._ask("time").split("t_us=")[1])

    def send(self, data: bytes) -> None:
        """Queue bytes for UART0; they enter at 115200 baud as simulated time moves."""
        self._ask(f"send {data.hex()}")

    def set_battery_pin_mv(self, mv: int) -> None:
        """Voltage on A0 (ADC0) [mV], 0..5000 (AVcc)."""
        self._ask(f"adc {int(mv)}")

    def received(self) -> bytes:
        """Bytes the sketch sent since the last call."""
        return bytes.fromhex(self._ask("rx")[3:])

    def pulses(self) -> Pulses:
        """The last complete pulse of M1..M4."""
        fields = dict(item.split("=") for item in self._ask("pulses").split()[1:])
        return Pulses(float(fields["t_us"]), _floats(fields["high_us"]), _floats(fields["period_us"]),
                      _floats(fields["last_fall_us"]))

    def led(self) -> tuple[int, int]:
        """Pin 13 (PB7): its level (0 or 1) and how many times it changed."""
        level, changes = self._ask("pin B7").split()[1:]
        return int(level), int(changes)

    def hang(self) -> None:
        """Make the sketch's main code spin where it is, as a hung MCU would; only the watchdog ends it."""
        self._ask("hang")

    def close(self) -> None:
        """Stop the harness."""
        if self._process.poll() is None:
            try:
                assert self._process.stdin is not None
                self._process.stdin.write("quit\n")
                self._process.stdin.close()
                self._process.wait(timeout=5)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self._process.kill()
                self._process.wait()
        if self._process.stdout is not None:
            self._process.stdout.close()

    def __enter__(self) -> "ScriptedMcu":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class McuState:
    """One change of the outputs reported by the harness in pty mode.

    Parameters
    ----------
    t_us : float
        Simulated time [us] (real time since the harness started, within its pacing).
    pulse_us : tuple of 4 int
        High time of M1..M4, rounded to whole microseconds [us].
    led : int
        Pin 13, 0 or 1.
    wall_s : float
        ``time.monotonic()`` when the line was read [s].
    """

    t_us: float
    pulse_us: tuple[int, ...]
    led: int
    wall_s: float


_STATE = re.compile(r"state t_us=(\d+) pulse_us=([\d,]+) led=(\d)")
_MINIMUM_US = (1000,) * 4


def drop_after_last_rx(history: list[McuState], rx_us: list[float]) -> tuple[float, McuState]:
    """The first fall of every output to the minimum in ``history``, and the host bytes before it.

    Both in the gateway's time, which the wall clock cannot stretch: a loaded
    machine slows the harness and the host alike, but not the simulated
    microseconds between the last bytes in and the outputs' fall.

    Parameters
    ----------
    history : list of McuState
        Reported states (:attr:`PtyMcu.history`, or a tail of it); the fall is the
        first minimum that follows a state with any output above it.
    rx_us : list of float
        Arrivals of host bytes (:attr:`PtyMcu.rx_us`) [us].

    Returns
    -------
    tuple of (float, McuState)
        The last arrival of host bytes at or before the fall [us], and the fall.

    Raises
    ------
    StopIteration
        When ``history`` holds no such fall.
    ValueError
        When no host bytes arrived before it.

    Notes
    -----
    The harness reports an arrival before any state of the same step, and
    :class:`PtyMcu` reads its lines in order, so every arrival before a fall it
    has read is already in ``rx_us``.
    """
    history, rx_us = list(history), list(rx_us)  # the reader thread appends to both
    drop = next(s for k, s in enumerate(history)
                if s.pulse_us == _MINIMUM_US and any(p.pulse_us != _MINIMUM_US for p in history[:k]))
    last_rx = max(t for t in rx_us if t <= drop.t_us)
    return last_rx, drop


class PtyMcu:
    """The sketch in real time with its UART0 on a pseudo-terminal.

    Parameters
    ----------
    elf : pathlib.Path
        The sketch to load.
    harness : pathlib.Path
        The ``gwsim`` executable.
    battery_pin_mv : int
        Voltage on A0 [mV], 0..5000, from the start.
    record_path : pathlib.Path, optional
        Write the harness's reports to this file instead of a pipe, and follow
        it there. The record outlives this process: a parent killed with SIGKILL
        leaves the harness running (for ``ORPHAN_LINGER_S``, 5 s, after its stdin
        closes) and the file still tells what the board did after the host died.

    Attributes
    ----------
    device : str
        The pty's slave path (``/dev/pts/N``), for a serial driver to open.
    history : list of McuState
        Every change of the outputs reported so far.
    latest : McuState or None
        The newest of them.
    rx_us : list of float
        Simulated time [us] of each arrival of host bytes.

    Notes
    -----
    The harness keeps the slave open itself, so the device survives a client
    that closes it or is killed; each instance has its own pty, so tests can run
    in parallel.  :meth:`from_command` runs another program with the same
    interface (``python -m sitl.gateway.emulator --pty``).
    """

    def __init__(self, elf: pathlib.Path, harness: pathlib.Path, battery_pin_mv: int = 0,
                 record_path: pathlib.Path | None = None) -> None:
        self._start([str(harness), "--pty", str(elf)], battery_pin_mv, record_path)

    @classmethod
    def from_command(cls, argv: list[str], battery_pin_mv: int = 0,
                     record_path: pathlib.Path | None = None) -> "PtyMcu":
        """Run ``argv`` instead of ``gwsim --pty``: any program that speaks its stdin and stdout lines."""
        self = cls.__new__(cls)
        self._start(argv, battery_pin_mv, record_path)
        return self

    def _start(self, argv: list[str], battery_pin_mv: int, record_path: pathlib.Path | None) -> None:
        self._record = open(record_path, "w") if record_path is not None else None
        self._process = subprocess.Popen(argv, stdin=subprocess.PIPE,
                                         stdout=self._record if self._record else subprocess.PIPE,
                                         text=True, bufsize=1)
        self._lines = self._follow(record_path) if record_path is not None else iter(self._process.stdout)
        first = next(self._lines, "").split()
        if len(first) != 2 or first[0] != "pty":
            self.close()
            raise RuntimeError(f"{argv[0]} --pty did not name its pty: {first!r}")
        self.device = first[1]
        self._states: queue.Queue[McuState] = queue.Queue()
        self.history: list[McuState] = []
        self.latest: McuState | None = None
        self.rx_us: list[float] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        if battery_pin_mv:
            self.set_battery_pin_mv(battery_pin_mv)

    def _follow(self, path: pathlib.Path):
        """The lines of a file another process is writing, as they come, until that process ends."""
        with open(path) as record:
            partial = ""
            while True:
                chunk = record.readline()
                if chunk:
                    partial += chunk
                    if partial.endswith("\n"):
                        yield partial
                        partial = ""
                elif self._process.poll() is not None:
                    return
                else:
                    time.sleep(0.001)  # the plant reads the outputs once a 10 ms period

    def _read(self) -> None:
        for line in self._lines:
            match = _STATE.match(line)
            if match:
                state = McuState(float(match[1]), tuple(int(v) for v in match[2].split(",")),
                                 int(match[3]), time.monotonic())
                self.history.append(state)
                self.latest = state
                self._states.put(state)
            elif line.startswith("rx t_us="):
                self.rx_us.append(float(line.split()[1][5:]))

    def set_battery_pin_mv(self, mv: int) -> None:
        """Voltage on A0 [mV], 0..5000."""
        assert self._process.stdin is not None
        try:
            self._process.stdin.write(f"adc {int(mv)}\n")
            self._process.stdin.flush()
        except (BrokenPipeError, ValueError):
            pass  # the harness has gone; the caller sees it in its outputs

    def command(self, line: str) -> None:
        """Send one command line to the harness's stdin (``pulses``, ``pin B7``; the emulator's ``inject HEX``)."""
        assert self._process.stdin is not None
        self._process.stdin.write(line + "\n")
        self._process.stdin.flush()

    @property
    def pid(self) -> int:
        """The harness's process id."""
        return self._process.pid

    def wait_for(self, predicate, timeout_s: float = 5.0) -> McuState:
        """Wait for a reported state that satisfies ``predicate(state)``.

        Parameters
        ----------
        predicate : callable
            ``McuState -> bool``.
        timeout_s : float
            Wall-clock limit [s], > 0.

        Raises
        ------
        TimeoutError
            With the last state seen.
        """
        deadline = time.monotonic() + timeout_s
        last = self.history[-1] if self.history else None
        if last is not None and predicate(last):
            return last
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no such state within {timeout_s} s; last {last}")
            try:
                last = self._states.get(timeout=remaining)
            except queue.Empty:
                continue
            if predicate(last):
                return last

    def close(self) -> None:
        """Stop the harness."""
        stop_process(self._process, 5.0)
        for stream in (self._process.stdin, self._process.stdout, self._record):
            if stream is not None:
                try:
                    stream.close()
                except OSError:
                    pass

    def __enter__(self) -> "PtyMcu":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
