"""Parameters changed in flight: re-designed off the control path, swapped only when the design passes, stored."""

from __future__ import annotations

import asyncio
import json
import threading
import time

import numpy as np
import pytest

from daemon_helpers import airborne, truth_position
from fcd.daemon import parameter_service
from fcd.flight.commands import CommandResult
from fcd.flight.core import CoreOutput, design_bank
from fcd.daemon.parameter_service import ParameterService
from fcd.daemon.runtime import Daemon, Pacing

pytestmark = pytest.mark.e2e


async def _flying_daemon(tmp_path):
    core, hardware = airborne(altitude_m=5.0)
    daemon = Daemon(core, hardware, Pacing(lockstep=True))
    runner = asyncio.ensure_future(daemon.run())
    service = ParameterService(daemon, tmp_path / "params.json")
    return core, hardware, daemon, runner, service


async def _stop(daemon, runner, service):
    service.close()
    daemon.request_stop("test")
    daemon.request_stop("test")  # the second request exits without landing
    assert await asyncio.wait_for(runner, 60) == 0


async def test_a_physical_change_redesigns_while_flying_and_swaps_in_bumplessly(tmp_path, monkeypatch):
    core, hardware, daemon, runner, service = await _flying_daemon(tmp_path)
    designs = []  # (the thread it ran on, whether the control loop ran periods before it returned)

    def design_uncached(params):  # the real design, from scratch, returning only once the loop has flown on
        before = daemon.stats.periods
        bank = design_bank(params, use_cache=False)
        deadline = time.monotonic() + 30.0  # a design on the control thread would stop the loop: never met
        while daemon.stats.periods <= before and time.monotonic() < deadline:
            time.sleep(0.01)
        designs.append((threading.current_thread().name, daemon.stats.periods > before))
        return bank

    positions = []  # every period's (time, true position): the bump is judged in simulated time

    def record(item):
        if isinstance(item, CoreOutput):
            positions.append((item.t_s, np.array(item.sim_truth.position_enu_m)))

    monkeypatch.setattr(parameter_service, "design_bank", design_uncached)
    try:
        hold = truth_position(hardware).copy()  # the control thread has not started yet
        daemon.on_output = record
        bank = core.bank
        mass = core.params["VEH_MASS"] * 1.1
        outcome = await service.set("VEH_MASS", mass)
        assert outcome.result == CommandResult.ACCEPTED, outcome.reason
        (thread, flew_on), = designs
        assert thread.startswith("fcd-design") and flew_on  # off the control thread, which flew on meanwhile
        assert core.bank is not bank and core.params["VEH_MASS"] == mass
        stored = json.loads((tmp_path / "params.json").read_text())
        assert stored["values"] == {"VEH_MASS": mass}
        t_end = hardware.now_s() + 3.0  # the swap is behind us: 3 s of flight after it
        deadline = time.monotonic() + 60.0
        while not positions or positions[-1][0] < t_end:
            assert time.monotonic() < deadline, "the loop stopped flying"
            await asyncio.sleep(0.01)
        worst = max(float(np.linalg.norm(p - hold)) for t, p in positions if t <= t_end)
        assert worst < 0.5, f"the swap moved the vehicle {worst:.2f} m"
        assert core.armed and not core.land_detector.landed
    finally:
        await _stop(daemon, runner, service)


async def test_a_design_that_fails_its_checks_is_refused_with_its_reason_and_changes_nothing(tmp_path):
    core, hardware, daemon, runner, service = await _flying_daemon(tmp_path)
    try:
        bank, before = core.bank, core.params["WHI_A_MK"]
        outcome = await service.set("WHI_A_MK", 1e-9)  # in range, but no design passes its checks
        assert outcome.result == CommandResult.DENIED
        assert "WHI_A_MK" in outcome.reason and "althold" in outcome.reason and "hinf" in outcome.reason
        assert core.bank is bank and core.params["WHI_A_MK"] == before
        assert not (tmp_path / "params.json").exists()
        assert core.armed
    finally:
        await _stop(daemon, runner, service)


async def test_out_of_range_and_wrong_type_values_are_refused_before_any_design(tmp_path):
    core, hardware, daemon, runner, service = await _flying_daemon(tmp_path)
    try:
        too_heavy = await service.set("VEH_MASS", 1000.0)
        assert too_heavy.result == CommandResult.DENIED and "VEH_MASS" in too_heavy.reason
        wrong_type = await service.set("LOOP_RATE_HZ", "fast")
        assert wrong_type.result == CommandResult.DENIED and "LOOP_RATE_HZ" in wrong_type.reason
        unknown = await service.set("NO_SUCH_PARAM", 1.0)
        assert unknown.result == CommandResult.DENIED and "NO_SUCH_PARAM" in unknown.reason
        assert core.params.changed_from_defaults() == {}
        assert not (tmp_path / "params.json").exists()
    finally:
        await _stop(daemon, runner, service)


async def test_a_runtime_parameter_takes_effect_without_a_redesign_and_is_stored(tmp_path):
    core, hardware, daemon, runner, service = await _flying_daemon(tmp_path)
    try:
        bank = core.bank
        outcome = await service.set("RTL_ALT", 25.0)
        assert outcome.result == CommandResult.ACCEPTED
        assert core.bank is bank and core.params["RTL_ALT"] == 25.0
        assert json.loads((tmp_path / "params.json").read_text())["values"] == {"RTL_ALT": 25.0}
        restart = await service.set("LOOP_RATE_HZ", 200)  # kept for the next start, not applied in flight
        assert restart.result == CommandResult.ACCEPTED and core.period_s == 0.01
    finally:
        await _stop(daemon, runner, service)
