"""The daemon's shell: a dedicated control thread and an asyncio I/O loop, and how they meet.

Why a thread, not the event loop, and not a process
    The control period must not wait for I/O.  On the event loop it would share
    its turn with every datagram and log write (a flood of MAVLink frames delays
    it by the whole backlog).  In its own thread, the only coupling is the GIL:
    CPython hands it over at least every ``sys.getswitchinterval()``, which the
    daemon lowers to :data:`SWITCH_INTERVAL_S`, so a busy I/O thread delays the
    control thread's wake-up by about that much, far below the period.  A
    separate process would remove even that, at the price of serializing every
    command, parameter and telemetry record across a pipe; the loop-jitter
    benchmark (``fcd bench loop-jitter``) measures the thread's jitter under a
    flood, which is what decides it (figures in docs/daemon.md).
Threads and queues
    The control thread owns the :class:`~fcd.flight.core.FlightCore` and the
    hardware; nothing else touches them.  The I/O side calls
    :meth:`Daemon.call`, which queues a function for the control thread and
    returns a future: the control thread runs queued calls at the start of a
    period (at most :data:`MAX_CALLS_PER_PERIOD`).  Each period's output goes
    the other way through a queue to the flight log and telemetry.
Start
    Before the loop starts, the flight core runs once what only flight reaches
    (:meth:`~fcd.flight.core.FlightCore.warm_up`: numba loads a kernel on its first
    call, tens of milliseconds), and the objects start-up made are frozen out of the
    garbage collector's scans (``gc.freeze``); the control thread then takes
    SCHED_FIFO when :attr:`Pacing.rt_priority` asks for it.  Its first period has
    no deadline (it loads the estimator's and the hardware's kernels); the clock
    starts when it ends.
Time
    Real time paces periods by absolute deadlines on the monotonic clock (sleep,
    then a short spin); ``speedup`` divides the wall period; ``lockstep`` runs
    periods back to back.  A period that starts more than a period late skips
    ahead rather than bursting to catch up; both are counted.
Exits
    On SIGTERM or SIGINT on the ground the vehicle disarms and the daemon exits;
    in the air it switches to Land and exits once disarmed (at most
    :data:`LAND_ON_EXIT_TIMEOUT_S` of the hardware's time); a second signal exits
    at once.  Every exit path commands the motors to stop.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import gc
import logging
import os
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fcd.flight.core import CoreOutput, FlightCore
from fcd.flight.hardware import Hardware
from fcd.daemon.notify import Notifier, watchdog_interval_s
from fcd.flight.period import run_period
from fcd.daemon.scheduler import PeriodStats, format_tasks, task_named

__all__ = ["Daemon", "Pacing", "SWITCH_INTERVAL_S", "MAX_CALLS_PER_PERIOD", "LAND_ON_EXIT_TIMEOUT_S"]

log = logging.getLogger(__name__)

#: The interpreter's thread switch interval while the daemon runs [s] (CPython's default is 5 ms; at
#: 0.5 ms a flooded I/O thread doubled the control thread's p99 wake-up delay in fcd bench loop-jitter).
SWITCH_INTERVAL_S = 0.0001
#: Queued calls run at the start of one period, at most.
MAX_CALLS_PER_PERIOD = 32
#: Longest wait for a landing after SIGTERM in the air [s of hardware time].
LAND_ON_EXIT_TIMEOUT_S = 180.0
#: The last wall-clock instant of the spin before a deadline [s]: sleep until this much before it.
_SPIN_S = 0.0003
#: The control loop counts as healthy while its last period ended within this many periods.
_HEALTHY_PERIODS = 20


@dataclass(frozen=True)
class Pacing:
    """How periods are paced: ``speedup`` x real time, or ``lockstep`` (as fast as possible).

    ``rt_priority`` > 0 runs the control thread under SCHED_FIFO at that priority
    in real time (``speedup`` 1), so that no ordinary process on the machine
    delays its wake-up; never in lockstep or sped up, where the thread would be
    busy most of the time and would take a core for itself.  0 leaves it an
    ordinary thread.
    """

    speedup: float = 1.0
    lockstep: bool = False
    rt_priority: int = 0

    def wall_period_s(self, period_s: float) -> float:
        return 0.0 if self.lockstep else period_s / self.speedup


@dataclass
class _Call:
    function: Callable
    args: tuple
    future: concurrent.futures.Future = field(default_factory=concurrent.futures.Future)


class Daemon:
    """Runs a :class:`FlightCore` against a :class:`Hardware` until stopped.

    Parameters
    ----------
    core : FlightCore
    hardware : Hardware
    pacing : Pacing
    on_output : callable, optional
        Called on the I/O loop with each period's :class:`CoreOutput` and each event (flight log,
        telemetry); what it raises is counted in :attr:`output_errors` and logged, never raised.
    notifier : Notifier, optional
        systemd notifications (default: from ``$NOTIFY_SOCKET``).
    clock : callable, optional
        The clock of the health judgement [s]: the end of each period is stamped
        with it and :attr:`healthy` compares the stamp with its time now (default
        ``time.perf_counter``).  Pacing does not read it; a test passes a clock it
        moves itself, so that "stalled" does not depend on the machine's speed.
    """

    def __init__(self, core: FlightCore, hardware: Hardware, pacing: Pacing = Pacing(),
                 on_output: Callable[[CoreOutput], None] | None = None, notifier: Notifier | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.core = core
        self.hardware = hardware
        self.pacing = pacing
        self.on_output = on_output
        self.notifier = notifier or Notifier()
        self.clock = clock
        self.stats = PeriodStats()
        self.latest: CoreOutput | None = None
        self._calls: queue.SimpleQueue[_Call] = queue.SimpleQueue()
        self._outputs: queue.SimpleQueue[CoreOutput] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_period_end: float | None = None  # on self.clock; None until the first period ended
        self._failure: BaseException | None = None
        self.exit_reason = ""
        self._signals = 0
        self.events: list[tuple[float, int, str]] = []
        #: Outputs whose consumer (``on_output``) raised: counted, the first of each kind logged.
        self.output_errors = 0
        self._output_error_kinds: set[str] = set()

    # -- the control thread ---------------------------------------------------------------

    def call(self, function: Callable, *args) -> concurrent.futures.Future:
        """Run ``function(*args)`` on the control thread at the start of the next period."""
        item = _Call(function, args)
        self._calls.put(item)
        return item.future

    def _run_calls(self) -> None:
        for _ in range(MAX_CALLS_PER_PERIOD):
            try:
                item = self._calls.get_nowait()
            except queue.Empty:
                return
            if not item.future.set_running_or_notify_cancel():
                continue
            try:
                item.future.set_result(item.function(*item.args))
            except Exception as error:  # a failing command must not stop the loop
                log.exception("command %s failed", getattr(item.function, "__name__", item.function))
                item.future.set_exception(error)

    def _control_loop(self) -> None:
        period = self.core.period_s
        wall_period = self.pacing.wall_period_s(period)
        if self.pacing.rt_priority > 0 and not self.pacing.lockstep and self.pacing.speedup == 1.0:
            _make_realtime(self.pacing.rt_priority)
        # The first period has no deadline: it loads the kernels the estimator and the
        # hardware compiled (tens of ms, once); the clock starts when it ends.
        deadline: float | None = None
        try:
            while not self._stop.is_set():
                if wall_period > 0 and deadline is not None:
                    _sleep_until(deadline)
                start = time.perf_counter()
                self._run_calls()
                out = run_period(self.core, self.hardware)
                for event in self.core.take_events():
                    self._outputs.put(event)
                self._outputs.put(out)
                self.latest = out
                end = time.perf_counter()
                self._last_period_end = self.clock()
                overruns = self.stats.overruns
                paced = wall_period > 0 and deadline is not None
                self.stats.record(start - deadline if paced else 0.0, end - start, wall_period if paced else 0.0)
                if self.stats.overruns > overruns:
                    log.debug("period %d overran: started %.0f us late, took %.0f us (mode %s)",
                              self.stats.periods, (start - deadline) * 1e6, (end - start) * 1e6, out.mode)
                if wall_period > 0:
                    deadline = end if deadline is None else deadline + wall_period
                    if end - deadline > wall_period:  # more than a period behind: skip ahead, do not burst
                        self.stats.skipped += 1
                        deadline = end
        except BaseException as error:  # the loop died: stop the motors below, report, exit non-zero
            self._failure = error
            log.critical("control loop failed: %r", error)
        finally:
            self._stop_motors()
            self._stop.set()

    def _stop_motors(self) -> None:
        try:
            self.hardware.write(np.zeros(4), False)
        finally:
            self.hardware.close()

    # -- the I/O side ----------------------------------------------------------------------

    @property
    def healthy(self) -> bool:
        """The control loop ran a period recently (on :attr:`clock`; never before its first period)."""
        limit = max(_HEALTHY_PERIODS * self.pacing.wall_period_s(self.core.period_s), 0.5)
        last = self._last_period_end
        return last is not None and self._thread is not None and self._thread.is_alive() and \
            self.clock() - last <= limit

    def request_stop(self, reason: str) -> None:
        """SIGTERM's action: disarm on the ground and exit, or land and exit once disarmed."""
        self._signals += 1
        if self._signals > 1:
            log.warning("second stop request: exiting now")
            self.exit_reason = "second signal"
            self._stop.set()
            return
        log.info("stop requested (%s)", reason)
        self.exit_reason = reason

        def begin_exit() -> None:
            core = self.core
            if core.armed and not core.land_detector.landed:
                if core.modes.name != "land":
                    core.set_mode("land", reason)
                self._land_deadline_s = self.hardware.now_s() + LAND_ON_EXIT_TIMEOUT_S
            else:
                self._disarm_and_stop(reason)

        self.call(begin_exit)

    _land_deadline_s: float | None = None

    def _disarm_and_stop(self, reason: str) -> None:
        self.core.disarm(reason, force=True)
        self._stop.set()

    def _check_exit(self) -> None:
        if self._land_deadline_s is None or self._stop.is_set():
            return
        out = self.latest
        if out is not None and not out.armed:
            self._stop.set()
        elif out is not None and out.t_s > self._land_deadline_s:
            log.error("no landing within %g s after the stop request: disarming", LAND_ON_EXIT_TIMEOUT_S)
            self.call(self._disarm_and_stop, "stop timeout")

    async def _drain_outputs(self) -> None:
        while True:
            try:
                item = self._outputs.get_nowait()
            except queue.Empty:
                return
            if isinstance(item, tuple):
                self.events.append(item)
            if self.on_output is None:
                continue
            try:
                self.on_output(item)
            except Exception as error:  # a consumer's bug (log, telemetry) must not end the flight
                self.output_errors += 1
                kind = type(error).__name__
                if kind not in self._output_error_kinds:
                    self._output_error_kinds.add(kind)
                    log.exception("period output consumer failed (%s); counting the others", kind)

    async def run(self, tasks: list[Callable[["Daemon"], "asyncio.Future"]] = ()) -> int:
        """Run until stopped; returns the exit status (0 clean, 1 the control loop failed)."""
        previous_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        loop = asyncio.get_running_loop()
        installed = []
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self.request_stop, signal.Signals(sig).name)
                installed.append(sig)
        watchdog = watchdog_interval_s()
        log.info("periodic tasks:\n%s", format_tasks(1.0 / self.core.period_s, watchdog))
        self.core.warm_up()
        # What start-up built (modules, designs, numba's caches) is moved out of the
        # collector's reach, so that a full collection during a period stays short.
        gc.collect()
        gc.freeze()
        self._thread = threading.Thread(target=self._control_loop, name="fcd-control", daemon=True)
        self._thread.start()
        extra = [asyncio.ensure_future(task(self)) for task in tasks]
        next_watchdog = time.monotonic()
        tick_s, status_s = task_named("outputs").period_s, task_named("status").period_s
        next_status = time.monotonic() + status_s
        ready = False
        try:
            while not self._stop.is_set():
                await asyncio.sleep(tick_s)
                await self._drain_outputs()
                self._check_exit()
                now = time.monotonic()
                if not ready and self.stats.periods > 0:
                    ready = True
                    self.notifier.ready("control loop running")
                if watchdog is not None and now >= next_watchdog and self.healthy:
                    self.notifier.watchdog()
                    next_watchdog = now + watchdog
                if now >= next_status:
                    next_status = now + status_s
                    s = self.stats.summary()
                    log.info("mode %s armed %s | periods %d overruns %d jitter p99 %.0f us",
                             self.latest.mode if self.latest else "-", self.latest.armed if self.latest else False,
                             s["periods"], s["overruns"], s["jitter_p99_us"])
        finally:
            self.notifier.stopping()
            self._stop.set()
            self._thread.join(timeout=5.0)
            await self._drain_outputs()
            for task in extra:
                task.cancel()
            await asyncio.gather(*extra, return_exceptions=True)
            for sig in installed:
                loop.remove_signal_handler(sig)
            sys.setswitchinterval(previous_interval)
        return 1 if self._failure is not None else 0


def _make_realtime(priority: int) -> None:
    """SCHED_FIFO at ``priority`` for the calling thread (on Linux, pid 0 is the thread), or a warning."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        log.info("control thread: SCHED_FIFO priority %d", priority)
    except (OSError, AttributeError) as error:  # no CAP_SYS_NICE or RLIMIT_RTPRIO, or not Linux
        log.warning("control thread stays an ordinary thread (SCHED_FIFO %d refused: %s); "
                    "allow it with LimitRTPRIO= or CAP_SYS_NICE", priority, error)


def _sleep_until(deadline: float) -> None:
    remaining = deadline - time.perf_counter()
    if remaining > _SPIN_S:
        time.sleep(remaining - _SPIN_S)
    while time.perf_counter() < deadline:
        pass

