"""The table of periodic tasks, and the control period's timing statistics.

The control period runs on its own thread (:mod:`fcd.daemon.runtime`); every
other task runs on the I/O event loop and never inside the control period.  The
table below is the one statement of what runs, how often and within what budget;
``fcd run`` logs it at start and the loop-jitter benchmark measures it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LOOP_RATE", "WATCHDOG_RATE", "Task", "TASKS", "task_named", "format_tasks", "PeriodStats",
           "format_loop_statistics", "parse_loop_statistics"]

#: A task's rate is the control loop's.
LOOP_RATE = "loop"
#: A task's rate is twice per systemd's ``WatchdogSec`` (:func:`fcd.daemon.notify.watchdog_interval_s`).
WATCHDOG_RATE = "watchdog"


@dataclass(frozen=True)
class Task:
    """One periodic task: where it runs, its rate and its time budget.

    ``rate_hz`` is a rate [Hz], :data:`LOOP_RATE` or :data:`WATCHDOG_RATE`.
    """

    name: str
    thread: str
    rate_hz: float | str
    budget_us: float
    does: str

    @property
    def period_s(self) -> float:
        """1 / ``rate_hz`` [s], for a task with a rate of its own."""
        if isinstance(self.rate_hz, str):
            raise ValueError(f"task {self.name!r} runs at the {self.rate_hz} rate, not one of its own")
        return 1.0 / self.rate_hz


#: In data-flow order (the control period's parts first).
TASKS = (
    Task("commands", "control", LOOP_RATE, 50.0, "apply queued commands from the links (arm, mode, mission, ...)"),
    Task("sensors", "control", LOOP_RATE, 100.0, "read the samples that arrived since the last period"),
    Task("estimator", "control", LOOP_RATE, 150.0, "Kalman filter predict + fresh updates (eq. 4.47-4.53)"),
    Task("failsafes", "control", LOOP_RATE, 30.0, "failsafe monitor and its actions"),
    Task("mode", "control", LOOP_RATE, 60.0, "the flight mode's setpoint"),
    Task("controller", "control", LOOP_RATE, 40.0, "LQI or H-infinity period, leash, bumpless transfer"),
    Task("mixer", "control", LOOP_RATE, 20.0, "thrust compensation (eq. 2.49) and mixing to 0..255"),
    Task("actuators", "control", LOOP_RATE, 400.0, "motor frame to the ESC gateway and its telemetry read, both "
         "without waiting (fcd.gateway.driver; measured p99 0.39 ms of CPU)"),
    Task("outputs", "io", 50.0, 2000.0, "the periods' outputs queued since the last tick to their consumers "
         "(the .tlog, telemetry)"),
    Task("mavlink", "io", LOOP_RATE, 2000.0, "links read and written (telemetry streams at their own rates)"),
    Task("watchdog", "io", WATCHDOG_RATE, 100.0, "systemd watchdog, fed only while the control loop is healthy"),
    Task("status", "io", 0.1, 500.0, "a status line with the loop statistics in the log"),
)


def task_named(name: str) -> Task:
    """The row of :data:`TASKS` named ``name`` (:class:`KeyError` if none is)."""
    for row in TASKS:
        if row.name == name:
            return row
    raise KeyError(name)


def format_tasks(loop_rate_hz: float, watchdog_interval_s: float | None = None) -> str:
    """The table as text, with the loop rate and the watchdog's (None: not under a watchdog) filled in."""
    rates = {LOOP_RATE: f"{loop_rate_hz:g}",
             WATCHDOG_RATE: "off" if watchdog_interval_s is None else f"{1.0 / watchdog_interval_s:g}"}
    rows = [f"{'task':<11} {'thread':<8} {'rate Hz':>8} {'budget us':>10}  does"]
    for t in TASKS:
        rate = rates.get(t.rate_hz, t.rate_hz) if isinstance(t.rate_hz, str) else f"{t.rate_hz:g}"
        rows.append(f"{t.name:<11} {t.thread:<8} {rate:>8} {t.budget_us:>10g}  {t.does}")
    return "\n".join(rows)


class PeriodStats:
    """Start-time jitter and compute time of the control periods, over a sliding window.

    Parameters
    ----------
    window : int
        Periods kept for the percentiles.
    """

    def __init__(self, window: int = 60_000) -> None:
        self._jitter = np.zeros(window)
        self._compute = np.zeros(window)
        self._n = 0
        self.periods = 0
        self.overruns = 0
        self.skipped = 0

    def record(self, jitter_s: float, compute_s: float, period_s: float) -> None:
        """One period: how late it started and how long it took; counts an overrun past the period."""
        i = self._n % self._jitter.size
        self._jitter[i] = jitter_s
        self._compute[i] = compute_s
        self._n += 1
        self.periods += 1
        if period_s > 0 and jitter_s + compute_s > period_s:
            self.overruns += 1

    def summary(self) -> dict:
        """p50 / p99 / max of |jitter| and of the compute time [us], and the counts."""
        n = min(self._n, self._jitter.size)
        jitter = np.abs(self._jitter[:n]) * 1e6
        compute = self._compute[:n] * 1e6
        if n == 0:
            jitter = compute = np.zeros(1)
        return {
            "periods": self.periods, "overruns": self.overruns, "skipped": self.skipped,
            "jitter_p50_us": float(np.percentile(jitter, 50)), "jitter_p99_us": float(np.percentile(jitter, 99)),
            "jitter_max_us": float(jitter.max()),
            "compute_p50_us": float(np.percentile(compute, 50)), "compute_p99_us": float(np.percentile(compute, 99)),
            "compute_max_us": float(compute.max()),
        }


def format_loop_statistics(summary: dict) -> str:
    """:meth:`PeriodStats.summary` as ``key=value`` words, as ``fcd run`` logs it at exit."""
    return " ".join(f"{key}={value:.0f}" for key, value in summary.items())


def parse_loop_statistics(text: str) -> dict[str, float]:
    """The last ``loop statistics:`` line in a daemon's log, as a dict (empty if there is none)."""
    lines = [line for line in text.splitlines() if "loop statistics: " in line]
    if not lines:
        return {}
    words = lines[-1].split("loop statistics: ", 1)[1].split()
    return {key: float(value) for key, value in (word.split("=", 1) for word in words)}
