"""The vehicle's install, made for real: ``make .venv/.installed-daemon`` (docs/daemon.md) in a new environment.

It installs fcd without extras, then builds the kernels ahead of time; numba, which
the build needs and the flight does not, is fetched into a temporary folder for the
build alone.  The environment that results holds neither numba nor llvmlite (over
200 MB), and a daemon started from it flies.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mavlink_helpers import VehicleProcess

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parent.parent
GUIDED, LAND = 4, 9
#: Issue 16's target for the vehicle's environment [MB].
TARGET_INSTALL_MB = 400.0


def _environment(**extra: str) -> dict[str, str]:
    """This process's environment without fcd's own settings (the install's defaults apply), plus ``extra``."""
    return {**{k: v for k, v in os.environ.items() if not k.startswith(("FCD_KERNELS", "PIP_"))}, **extra}


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory) -> dict:
    """The install: its interpreter, and the temporary folder its build ran with."""
    root = tmp_path_factory.mktemp("vehicle-install")
    venv, scratch = root / "venv", root / "tmp"
    scratch.mkdir()
    make = subprocess.run(["make", f"{venv}/.installed-daemon", f"VENV={venv}", f"PYTHON={sys._base_executable}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=1800, env=_environment(TMPDIR=str(scratch)))
    assert make.returncode == 0, make.stdout[-3000:] + make.stderr[-3000:]
    return {"python": str(venv / "bin" / "python"), "scratch": scratch, "log": make.stdout + make.stderr}


def _in(vehicle: dict, code: str) -> subprocess.CompletedProcess:
    return subprocess.run([vehicle["python"], "-c", code], capture_output=True, text=True, timeout=300,
                          env=_environment())


def test_the_vehicle_s_install_holds_no_numba_and_its_build_left_nothing_behind(vehicle):
    assert "numba is not installed here: pip fetches it for this build alone" in vehicle["log"]
    for package in ("numba", "llvmlite"):
        absent = _in(vehicle, f"import {package}")
        assert absent.returncode == 1 and f"No module named '{package}'" in absent.stderr
    built = _in(vehicle, "from fcd import kernels; import sys; print(kernels.built_module(), sys.prefix)")
    module, prefix = built.stdout.split()
    assert Path(module).is_relative_to(Path(prefix) / "share" / "fcd" / "kernels"), built.stdout
    assert list(vehicle["scratch"].glob("fcd-kernels-numba-*")) == []  # the fetched numba is gone


def test_a_daemon_from_the_vehicle_s_install_takes_off_and_lands(vehicle, tmp_path, monkeypatch):
    monkeypatch.delenv("FCD_KERNELS_DIR", raising=False)
    monkeypatch.setenv("FCD_KERNELS", "aot")  # the install's module, or no start at all
    with VehicleProcess(tmp_path, params={"FS_GCS_ENABLE": 0}, python=vehicle["python"]) as v:
        assert v.command(176, 1, GUIDED) == 0
        v.arm_when_ready()
        assert v.command(22, 0, 0, 0, 0, 0, 0, 3.0) == 0
        assert v.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2500, timeout=60.0) is not None
        assert v.command(176, 1, LAND) == 0
        assert v.recv("HEARTBEAT", lambda m: not m.base_mode & 128, timeout=90.0) is not None, v.log_tail()


def test_without_its_kernels_the_vehicle_s_daemon_refuses_to_start_naming_the_build(vehicle, tmp_path):
    """No module for this source and no numba to compile one: exit 2 before anything flies, in one line."""
    run = subprocess.run([vehicle["python"], "-m", "fcd", "run", "--sitl", "--lockstep"], capture_output=True,
                         text=True, timeout=120, env=_environment(FCD_KERNELS_DIR=str(tmp_path / "none")))
    assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert run.stderr.startswith("fcd run: no ahead-of-time kernels built for this source (digest ")
    assert run.stderr.strip().endswith(", and no numba for the JIT; build them with: python -m fcd.kernels build")
    jit = subprocess.run([vehicle["python"], "-m", "fcd", "run", "--sitl", "--lockstep"], capture_output=True,
                         text=True, timeout=120, env=_environment(FCD_KERNELS="jit"))
    assert jit.returncode == 2, jit.stderr
    assert jit.stderr.strip() == "fcd run: FCD_KERNELS=jit: numba is not installed (pip install 'fcd[jit]')"


@pytest.mark.xfail(strict=True, reason="516 MB measured (2026-12-21): scipy 143, pymavlink 96, numpy 71, slycot 47, "
                                       "python-control's required matplotlib with fonttools, pillow, kiwisolver and "
                                       "contourpy about 100, pyproj 33; the chosen dependencies alone exceed 400 MB")
def test_the_vehicle_s_install_is_within_400_mb(vehicle):
    measured = _in(vehicle, "import json; from bench.footprint import install_size; print(json.dumps(install_size()))")
    assert json.loads(measured.stdout)["install_mb"] <= TARGET_INSTALL_MB


def test_a_build_that_cannot_fetch_numba_says_so_in_one_line(vehicle, tmp_path):
    """No package index (``PIP_NO_INDEX``): exit 2, the reason pip gave, and nothing written."""
    run = subprocess.run([vehicle["python"], "-m", "fcd.kernels", "build", "--into", str(tmp_path / "kernels")],
                         capture_output=True, text=True, timeout=300, env=_environment(PIP_NO_INDEX="1"))
    assert run.returncode == 2, run.stderr
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("fcd.kernels build: numba is not installed here and pip could not fetch it for the "
                           "build: "), run.stderr
    assert "numba" in last.split("for the build: ", 1)[1]
    assert not (tmp_path / "kernels").exists()
