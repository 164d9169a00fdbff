"""The runtime shell in process: the control thread, its queue of calls, the watchdog, failure exits."""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from daemon_helpers import ready_vehicle
from fcd.daemon.notify import Notifier
from fcd.daemon.runtime import Daemon, Pacing
from fcd.daemon.scheduler import TASKS, format_tasks

pytestmark = pytest.mark.e2e


class Faulty:
    """SITL hardware that hangs or raises on demand."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.hang = threading.Event()
        self.hanging = threading.Event()  # the control thread is held in read()
        self.release = threading.Event()
        self.explode = False
        self.writes = []
        self.closed = False

    def read(self):
        if self.hang.is_set():
            self.hanging.set()
            self.release.wait(120.0)  # only a failed test leaves it held that long
        if self.explode:
            raise OSError("sensor bus gone")
        return self.inner.read()

    def write(self, commands, armed):
        self.writes.append((np.array(commands), armed))
        self.inner.write(commands, armed)

    def now_s(self):
        return self.inner.now_s()

    def gateway_heard_s(self):
        return self.inner.gateway_heard_s()

    def close(self):
        self.closed = True
        self.inner.close()


class ManualClock:
    """A clock that only the test moves, counting its reads [s]."""

    def __init__(self) -> None:
        self.now_s = 1000.0
        self.reads = 0

    def __call__(self) -> float:
        self.reads += 1
        return self.now_s


async def until(condition, what: str, timeout_s: float = 30.0) -> None:
    """Wait on the event loop until ``condition()`` holds; only a hang reaches the timeout."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout_s} s: {what}"
        await asyncio.sleep(0.01)


@pytest.mark.unit
def test_the_task_table_lists_every_periodic_task_with_rate_and_budget():
    text = format_tasks(100)
    for task in TASKS:
        assert task.name in text and task.budget_us > 0
    assert {t.thread for t in TASKS} == {"control", "io"}
    rates = {line.split()[0]: line.split()[2] for line in text.splitlines()[1:]}
    assert rates["estimator"] == "100" and rates["outputs"] == "50" and rates["watchdog"] == "off"
    under_systemd = {line.split()[0]: line.split()[2] for line in format_tasks(400, 1.0).splitlines()[1:]}
    assert under_systemd["mixer"] == "400" and under_systemd["watchdog"] == "1"  # WatchdogSec=2s: fed each second


@pytest.mark.unit
def test_docs_state_the_task_table_as_the_daemon_runs_it():
    doc = (Path(__file__).resolve().parent.parent / "docs" / "daemon.md").read_text()
    rows = [line.strip("| ").split(" | ")[:4] for line in doc.splitlines()
            if line.startswith("| ") and (" | control | " in line or " | io | " in line)]
    assert rows == [
        [t.name, t.thread, t.rate_hz if isinstance(t.rate_hz, str) else f"{t.rate_hz:g}", f"{t.budget_us:g}"]
        for t in TASKS]


async def test_calls_run_on_the_control_thread_and_answer_through_futures():
    core, hw = ready_vehicle()
    daemon = Daemon(core, hw, Pacing(lockstep=True))
    runner = asyncio.ensure_future(daemon.run())
    thread_name = await asyncio.wrap_future(daemon.call(lambda: threading.current_thread().name))
    assert thread_name == "fcd-control"
    assert (await asyncio.wrap_future(daemon.call(core.set_mode, "loiter"))).ok
    assert (await asyncio.wrap_future(daemon.call(core.arm))).ok
    daemon.request_stop("test")
    assert await asyncio.wait_for(runner, 30) == 0
    assert not core.armed and not np.any(hw.commands)


async def test_the_watchdog_is_fed_only_while_the_loop_runs(tmp_path, monkeypatch):
    address = str(tmp_path / "notify.sock")
    sink = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sink.bind(address)
    sink.setblocking(False)
    monkeypatch.setenv("WATCHDOG_USEC", "100000")  # feed every 50 ms
    core, hw = ready_vehicle()
    faulty = Faulty(hw)
    clock = ManualClock()  # "stalled" is judged on it, so a slow machine never looks stalled
    daemon = Daemon(core, faulty, Pacing(speedup=1.0), notifier=Notifier(address), clock=clock)
    runner = asyncio.ensure_future(daemon.run())
    datagrams = []

    def feeds() -> int:
        # The notifier sends synchronously from this event loop: the sink holds every feed sent so far.
        while True:
            try:
                datagrams.append(sink.recv(4096))
            except BlockingIOError:
                return sum(d.count(b"WATCHDOG=1") for d in datagrams)

    await until(lambda: feeds() > 0, "the first feed")
    assert datagrams[0].startswith(b"READY=1")  # never fed before the loop ran its first period
    fed = feeds()
    await until(lambda: feeds() >= fed + 3, "feeds while the loop runs")

    faulty.hang.set()  # the control thread stops in the middle of a period
    await asyncio.get_running_loop().run_in_executor(None, faulty.hanging.wait, 30.0)
    assert faulty.hanging.is_set()
    clock.now_s += 0.4  # the loop counts as healthy for 0.5 s after its last period
    fed = feeds()
    await until(lambda: feeds() > fed, "a feed during a short stall")

    clock.now_s += 0.2  # 0.6 s since the last period: stalled
    fed, reads = feeds(), clock.reads
    await until(lambda: clock.reads >= reads + 5, "five health judgements during the stall")
    assert feeds() == fed

    faulty.hang.clear()
    faulty.release.set()
    await until(lambda: feeds() >= fed + 3, "feeds once the loop runs again")
    daemon.request_stop("test")
    await asyncio.wait_for(runner, 30)
    sink.close()


async def test_a_failing_control_loop_stops_the_motors_and_exits_1():
    core, hw = ready_vehicle()
    faulty = Faulty(hw)
    daemon = Daemon(core, faulty, Pacing(lockstep=True))
    runner = asyncio.ensure_future(daemon.run())
    await asyncio.wrap_future(daemon.call(core.set_mode, "guided"))
    await asyncio.wrap_future(daemon.call(core.arm))
    await asyncio.wrap_future(daemon.call(core.takeoff, 5.0))
    await until(lambda: daemon.latest is not None and daemon.latest.armed and not daemon.latest.landed
                and faulty.writes[-1][0].any(), "the motors spinning in the air")
    faulty.explode = True
    assert await asyncio.wait_for(runner, 30) == 1
    commands, armed = faulty.writes[-1]
    assert not armed and not commands.any() and faulty.closed


async def test_a_failing_command_is_reported_and_the_loop_keeps_flying():
    core, hw = ready_vehicle()
    daemon = Daemon(core, hw, Pacing(lockstep=True))
    runner = asyncio.ensure_future(daemon.run())
    with pytest.raises(ZeroDivisionError):
        await asyncio.wrap_future(daemon.call(lambda: 1 / 0))
    periods = daemon.stats.periods
    await until(lambda: daemon.stats.periods > periods, "a period after the failed command")
    daemon.request_stop("test")
    assert await asyncio.wait_for(runner, 30) == 0


async def _control_thread_policy(pacing) -> int:
    core, hw = ready_vehicle()
    daemon = Daemon(core, hw, pacing)
    runner = asyncio.ensure_future(daemon.run())
    policy = await asyncio.wrap_future(daemon.call(lambda: os.sched_getscheduler(0)))
    daemon.request_stop("test")
    assert await asyncio.wait_for(runner, 30) == 0
    return policy


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE")
async def test_the_control_thread_runs_sched_fifo_in_real_time_and_never_in_lockstep():
    assert await _control_thread_policy(Pacing(speedup=1.0, rt_priority=10)) == os.SCHED_FIFO
    assert await _control_thread_policy(Pacing(lockstep=True, rt_priority=10)) == os.SCHED_OTHER
    assert await _control_thread_policy(Pacing(speedup=1.0, rt_priority=0)) == os.SCHED_OTHER


_WARM_UP = """
import numpy as np
from daemon_helpers import ready_vehicle
from fcd.control.runtime import _step
from fcd.mixing.mixer import _mix
core, _ = ready_vehicle()  # on the ground, disarmed: no controller or mixer period ran yet
assert not _step.signatures and not _mix.signatures
states = {key: c.state.copy() for key, c in core.bank.items()}
core.warm_up()
assert _step.signatures and _mix.signatures
assert all(np.array_equal(core.bank[key].state, state) for key, state in states.items())
assert not core.armed
"""


_WARM_UP_BEFORE_THE_FIRST_PERIOD = """
import numpy as np
from fcd.flight.core import FlightCore
from fcd.estimation.kalman_kernels import step_kernel
from fcd.params.registry import ParameterSet
from sitl.plant.dynamics import _step_n
from sitl.vehicle import make_sitl_vehicle
core = FlightCore(ParameterSet())  # not a period yet
assert not step_kernel.signatures
before = core.kalman.state.copy()
core.warm_up()
assert len(step_kernel.signatures) == 1  # one compiled form: a read-only du no longer makes a second
assert np.array_equal(core.kalman.state, before)  # the filter warmed was a copy
make_sitl_vehicle(core.vehicle, core.period_s)
assert _step_n.signatures  # the plant's kernel, compiled as the first plant was built
"""


@pytest.mark.parametrize("script", [_WARM_UP, _WARM_UP_BEFORE_THE_FIRST_PERIOD], ids=["flight-only", "first-period"])
def test_warming_up_loads_the_flight_only_kernels_and_changes_nothing(script):
    """In a fresh interpreter (in this one, earlier tests have loaded the kernels already): the
    kernels load before the loop starts, so its first periods, where a new install's empty cache
    would compile them for seconds, answer commands in time."""
    tests = os.path.dirname(os.path.abspath(__file__))
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tests,
                            env={**os.environ, "PYTHONPATH": tests, "FCD_KERNELS": "jit"})  # numba's dispatchers
    assert result.returncode == 0, result.stderr[-2000:]


async def test_a_failing_output_consumer_is_counted_and_the_vehicle_flies_on():
    # The flight log and telemetry consume each period on the I/O loop: what they raise must not end Daemon.run,
    # whose exit stops the motors, in the air too.
    core, hw = ready_vehicle()
    seen = []

    def consumer(item):
        seen.append(item)
        if len(seen) % 2:
            raise ValueError("a consumer's bug")

    daemon = Daemon(core, hw, Pacing(lockstep=True), on_output=consumer)
    runner = asyncio.ensure_future(daemon.run())
    await asyncio.wrap_future(daemon.call(core.set_mode, "guided"))
    assert (await asyncio.wrap_future(daemon.call(core.arm))).ok
    assert (await asyncio.wrap_future(daemon.call(core.takeoff, 5.0))).ok
    await until(lambda: daemon.output_errors > 50 and daemon.latest.estimate[4] > 4.0, "a climb to 5 m")
    assert not runner.done() and daemon.latest.armed
    daemon.request_stop("test")
    assert await asyncio.wait_for(runner, 60) == 0
    assert daemon.output_errors == (len(seen) + 1) // 2


async def test_a_parameter_store_the_core_asks_for_that_fails_is_an_event_not_an_exception(tmp_path):
    from fcd.daemon.parameter_service import ParameterService

    (tmp_path / "blocker").write_text("a file where the store's directory should be")
    core, hw = ready_vehicle()
    daemon = Daemon(core, hw, Pacing(lockstep=True))
    daemon.parameters = ParameterService(daemon, tmp_path / "blocker" / "params.json")
    runner = asyncio.ensure_future(daemon.run())
    await asyncio.wrap_future(daemon.call(daemon.parameters.store_soon))  # as a calibration does, on the control thread
    await until(lambda: any("parameters not stored" in text for _, _, text in daemon.events), "the event")
    assert not runner.done()
    daemon.request_stop("test")
    assert await asyncio.wait_for(runner, 30) == 0
