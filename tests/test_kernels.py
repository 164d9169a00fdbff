"""The kernels run ahead of time as they do in numba's JIT (fcd.kernels).

One flight script (the AHRS and the Kalman filter in the daemon's core on the
SITL plant, then the althold-step scenario with the thesis phone's noise) runs in
a fresh interpreter twice: with ``FCD_KERNELS=jit``, where it reports what numba
compiled for every entry point, and with ``FCD_KERNELS=aot``, where it must not
load numba.  The two write the scenario's histories; they must be the same bits.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fcd import kernels

pytestmark = pytest.mark.e2e

TESTS = Path(__file__).resolve().parent

_FLIGHT = """
import json, sys
import numpy as np
from fcd import kernels
from test_sensors_health import ahrs_vehicle, airborne
from daemon_helpers import airborne as kalman_airborne, fly
from fcd.models.thrust import ThrustCurve
from sitl.scenarios.flights import run_scenario

ThrustCurve().command_exact(2.0)  # public, called from Python (bench plant); the flight mixes by eq. 3.6
core, hardware = ahrs_vehicle()  # [sensors] attitude = "ahrs"
airborne(core, hardware)
core, hardware = kalman_airborne(5.0)
result = run_scenario("althold-step", noise="thesis-phone", seed=3)
np.savez(sys.argv[1], t_s=result.t_s, state=result.state, estimate=result.estimate,
         motor_command=result.motor_command)
report = {"mode": kernels.mode(), "numba": "numba" in sys.modules, "llvmlite": "llvmlite" in sys.modules}
if kernels.mode() == "jit":
    from numba.core import sigutils, typing
    report["entries"] = {}
    for entry in kernels.entries():
        args, ret = sigutils.normalize_signature(entry.signature)
        report["entries"][entry.symbol] = [str(typing.signature(ret, *args)),
                                           [str(s) for s in entry.function.nopython_signatures]]
print(json.dumps(report))
"""

#: Every entry point, by module: what Python calls in a flight, SITL's included.
ENTRY_POINTS = {
    "fcd.models.rigid_body": {"rotation_body_to_world", "derivative", "thesis_state", "internal_from_thesis"},
    "fcd.models.thrust": {"command_from_fit", "command_from_root"},
    "fcd.control.runtime": {"_step"},
    "fcd.mixing.mixer": {"_mix"},
    "fcd.estimation.kalman_kernels": {"step_kernel", "fill_output"},
    "fcd.estimation.ahrs": {"_triad", "_step"},
    "sitl.plant.dynamics": {"_step_n", "_truth_row", "_step_recording"},
    "sitl.sensors.suite": {"_take_due", "_take_due_on_grid"},
}


def _fly(mode: str, out: Path) -> dict:
    run = subprocess.run([sys.executable, "-c", _FLIGHT, str(out)], capture_output=True, text=True, cwd=TESTS,
                         env={**os.environ, "PYTHONPATH": str(TESTS), "FCD_KERNELS": mode}, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """The flight script's report and histories in each mode."""
    folder = tmp_path_factory.mktemp("kernels")
    return {mode: (_fly(mode, folder / f"{mode}.npz"), np.load(folder / f"{mode}.npz")) for mode in ("jit", "aot")}


def test_every_entry_point_declares_the_one_signature_a_flight_compiles(flights):
    report, _ = flights["jit"]
    assert report["mode"] == "jit"
    declared = {f"{module.replace('.', '_')}__{name}" for module, names in ENTRY_POINTS.items() for name in names}
    assert set(report["entries"]) == declared
    for symbol, (signature, compiled) in report["entries"].items():
        assert compiled == [signature], symbol


def test_ahead_of_time_kernels_fly_the_same_bits_as_the_jit_without_numba(flights):
    """Bit for bit: neither build lets LLVM reorder or fuse floating-point operations (no fastmath), and both
    call the same libm, so the CPU pycc targets (generic x86-64) changes instructions, not results."""
    (aot, aot_log), (jit, jit_log) = flights["aot"], flights["jit"]
    assert aot == {"mode": "aot", "numba": False, "llvmlite": False}
    assert len(jit_log["t_s"]) > 500
    for name in jit_log.files:
        np.testing.assert_array_equal(aot_log[name], jit_log[name], err_msg=name)


def _fcd_run(tmp_path: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fcd", "run", "--sitl", "--lockstep"], capture_output=True,
                          text=True, timeout=60, env={**os.environ, "FCD_CACHE_DIR": str(tmp_path / "designs"), **env})


def test_fcd_run_refuses_an_unknown_mode_and_aot_without_a_build(tmp_path):
    unknown = _fcd_run(tmp_path, FCD_KERNELS="fast")
    assert unknown.returncode == 2
    assert unknown.stderr.strip() == "fcd run: FCD_KERNELS='fast': expected one of auto, jit, aot"
    unbuilt = _fcd_run(tmp_path, FCD_KERNELS="aot", FCD_KERNELS_DIR=str(tmp_path / "none"))
    assert unbuilt.returncode == 2 and len(unbuilt.stderr.strip().splitlines()) == 1, unbuilt.stderr
    assert unbuilt.stderr.startswith("fcd run: FCD_KERNELS=aot: no ahead-of-time kernels built")
    assert unbuilt.stderr.strip().endswith("python -m fcd.kernels build")


def test_a_missing_module_is_built_at_start_or_its_reason_told(tmp_path, monkeypatch):
    """What ``fcd run`` does in ``auto`` mode before it imports the flight core (and logs; it flies either way)."""
    monkeypatch.setenv("FCD_KERNELS", "auto")
    monkeypatch.setenv("FCD_KERNELS_DIR", str(tmp_path / "kernels"))
    with monkeypatch.context() as no_compiler:
        no_compiler.setenv("PATH", str(tmp_path))
        level, message = kernels.ensure_built()
    assert kernels.built_module() is None and level == logging.WARNING
    assert message.startswith("kernels: no ahead-of-time module (no C compiler ('")
    assert message.endswith("): flying with numba's JIT")
    level, message = kernels.ensure_built()
    assert level == logging.INFO and message.startswith("kernels: built the ahead-of-time module in ")
    assert kernels.built_module().parent.parent == tmp_path / "kernels"
    assert kernels.ensure_built() is None  # built: nothing to do


@pytest.mark.unit
def test_checked_ahead_of_time_kernels_refuse_arguments_they_would_misread():
    """The suite runs with FCD_KERNELS_CHECK=1 (conftest): a strided, read-only, mistyped or misshaped array,
    or a float for an integer, is refused naming the argument, where the unchecked module would misread it."""
    from fcd.models import rigid_body as rb

    assert kernels.mode() == "aot" and os.environ["FCD_KERNELS_CHECK"] == "1"
    state, out = np.arange(24.0), np.zeros(12)
    rb.thesis_state(0, state[:12], out)
    assert out[0] == 0.0 and out[2] == 1.0 and out[4] == 2.0
    frozen = state[:12].copy()
    frozen.flags.writeable = False
    for args, complaint in (((0, state[::2], out), "argument 2 is float64[1d, strided], declared f8[::1]"),
                            ((0, state[:12].astype(np.int64), out), "argument 2 is int64[1d, C], declared f8[::1]"),
                            ((0, state[:12].reshape(3, 4), out), "argument 2 is float64[2d, C], declared f8[::1]"),
                            ((0, frozen, out), "argument 2 is float64[1d, C, read-only], declared f8[::1]"),
                            ((0.0, state[:12], out), "argument 1 is float, declared i8"),
                            ((0, state[:12]), "2 arguments, declared 3")):
        with pytest.raises(TypeError) as refused:
            rb.thesis_state(*args)
        assert str(refused.value) == f"fcd.models.rigid_body.thesis_state: {complaint}"
