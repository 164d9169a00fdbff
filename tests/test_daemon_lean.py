"""The flight controller's process holds only what it flies with.

``fcd run`` runs under ``python -X importtime``, which names every module the
interpreter imports, while a pymavlink client changes a design parameter (a
redesign), arms, takes off and lands it.  The ground station (textual), the
campaign engine (dask, distributed), the plots (matplotlib) and the design
libraries (python-control, slycot, scipy.signal, scipy.stats) must be among none
of them: designs the cache lacks are made in a short-lived process
(:mod:`fcd.control.design_process`).  With the kernels compiled ahead of time
(``FCD_KERNELS=aot``, :mod:`fcd.kernels`) numba and llvmlite are not loaded either,
and the process stays within the issue's 150 MB.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from mavlink_helpers import VehicleProcess, mavutil

pytestmark = pytest.mark.e2e

GUIDED, LAND = 4, 9
#: Packages a vehicle's process must never load.
NEVER_IN_FLIGHT = ("matplotlib", "dask", "distributed", "textual", "textual_plotext", "control", "slycot",
                   "scipy.signal", "scipy.stats", "PIL")
#: And with the kernels compiled ahead of time (fcd.kernels): numba's JIT and its LLVM.
AOT_NEVER_IN_FLIGHT = ("numba", "llvmlite")


def _imported(stderr_text: str) -> set[str]:
    """Every module ``-X importtime`` reported, with each of its parent packages."""
    names = set()
    for line in stderr_text.splitlines():
        if line.startswith("import time:") and "|" in line:
            name = line.rsplit("|", 1)[1].strip()
            parts = name.split(".")
            names.update(".".join(parts[:i]) for i in range(1, len(parts) + 1))
    return names


def _param(v: VehicleProcess, name: str, value: float | None = None):
    """PARAM_SET ``name`` to ``value`` (None: PARAM_REQUEST_READ); the PARAM_VALUE answer."""
    v.drain()
    if value is None:
        v.mav.param_request_read_send(1, 1, name.encode(), -1)
    else:
        v.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    return v.recv("PARAM_VALUE", lambda m: m.param_id == name, timeout=120.0)


def test_a_flying_daemon_imports_no_ground_plot_campaign_or_design_library(tmp_path, monkeypatch):
    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path / "designs"))  # empty: every design is made, twice
    monkeypatch.setenv("FCD_KERNELS", "aot")  # the kernels compiled ahead of time: no numba, no LLVM
    with VehicleProcess(tmp_path, params={"FS_GCS_ENABLE": 0, "DISARM_DELAY": 127.0},
                        python_flags=("-X", "importtime")) as v:
        default = _param(v, "WLQ_G_Q1")
        assert default is not None
        echoed = _param(v, "WLQ_G_Q1", 2.0 * default.param_value)  # a redesign, in the design process
        assert echoed is not None and echoed.param_value == 2.0 * default.param_value, v.log_tail()
        assert v.command(176, 1, GUIDED) == 0
        v.arm_when_ready()
        assert v.command(22, 0, 0, 0, 0, 0, 0, 3.0) == 0
        assert v.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2500, timeout=60.0) is not None
        assert v.command(176, 1, LAND) == 0
        assert v.recv("HEARTBEAT", lambda m: not m.base_mode & 128, timeout=90.0) is not None
    imported = _imported((tmp_path / "stderr.log").read_text())
    assert "fcd.daemon.runtime" in imported and "pymavlink" in imported  # the report is the daemon's
    assert sorted(set(NEVER_IN_FLIGHT + AOT_NEVER_IN_FLIGHT) & imported) == []


def test_fcd_help_and_a_command_s_help_import_no_command_module():
    run = subprocess.run([sys.executable, "-X", "importtime", "-m", "fcd", "--help"], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0 and "run the flight controller daemon" in run.stdout
    imported = _imported(run.stderr)
    assert not imported & {"numpy", "sitl", "bench", "fcd.daemon", "fcd.control"}
    run = subprocess.run([sys.executable, "-X", "importtime", "-m", "fcd", "run", "--help"], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0 and "--sitl" in run.stdout
    assert "sitl.cli" not in _imported(run.stderr) and "numpy" not in _imported(run.stderr)


def test_the_design_process_answers_designs_and_failures_as_this_process_would(tmp_path, monkeypatch):
    import numpy as np

    from fcd.control import design_process
    from fcd.control.design import DesignError
    from fcd.control.design_process import design_isolated
    from fcd.control.designer import DesignRequest, design_controller
    from fcd.control.weights import LqiWeights
    from fcd.errors import ParameterError

    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path / "designs"))
    request = DesignRequest("althold", "lqi")
    (made,) = design_isolated([request])
    assert not made.report["cached"] and len(list((tmp_path / "designs").glob("*.npz"))) == 1
    here = design_controller("althold", "lqi", use_cache=False)
    for name, array in made.arrays().items():
        np.testing.assert_array_equal(array, here.arrays()[name], err_msg=name)
    (again,) = design_isolated([request])  # from the cache, with no process
    assert again.report["cached"]
    wrong_length = LqiWeights(q_diag=(1.0,) * 3, r_diag=(1.0,) * 4)
    with pytest.raises(DesignError, match="Q needs") as failed:
        design_isolated([DesignRequest("althold", "lqi", weights=wrong_length)])
    assert (failed.value.mode, failed.value.controller) == ("althold", "lqi")
    with pytest.raises(ParameterError) as refused:
        design_isolated([DesignRequest("hover", "lqi")])
    assert refused.value.name == "mode"
    monkeypatch.setattr(design_process, "DESIGN_PROCESS_TIMEOUT_S", 0.01)
    with pytest.raises(DesignError, match="ran past"):
        design_isolated([DesignRequest("gnss", "hinf")])


def test_where_no_design_process_can_start_the_designs_are_made_here(tmp_path, monkeypatch, caplog):
    from fcd.control.design_process import design_isolated
    from fcd.control.designer import DesignRequest

    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path / "designs"))
    interpreter = tmp_path / "python"
    interpreter.write_text("")  # not executable: Permission denied, as an interpreter the service user cannot reach
    monkeypatch.setattr(sys, "executable", str(interpreter))
    (made,) = design_isolated([DesignRequest("stabilize", "lqi")])
    assert made.mode == "stabilize" and not made.report["cached"]
    assert "the design process did not start" in caplog.text and "designing in this process" in caplog.text


def _without(modules: tuple[str, ...], code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a Python in which ``modules`` cannot be imported (as if not installed)."""
    hide = "import sys\n" + "".join(f"sys.modules[{name!r}] = None\n" for name in modules)
    return subprocess.run([sys.executable, "-c", hide + code], capture_output=True, text=True, timeout=60)


def test_a_command_whose_extra_is_missing_names_the_extra_in_one_line(tmp_path):
    gcs = _without(("textual", "textual_plotext"), "import gcs_tui; sys.exit(gcs_tui.main([]))")
    assert gcs.returncode == 2
    assert gcs.stderr.strip() == ("gcs-tui: needs fcd's 'gcs' extra (textual, textual_plotext is not installed): "
                                  "pip install 'fcd[gcs]'")
    spec = tmp_path / "c.toml"
    spec.write_text('[campaign]\nname = "c"\nscenarios = ["althold-step"]\ncontrollers = ["lqi"]\n'
                    'designs = ["tuned"]\nsamples = 1\n')
    campaign = _without(("dask", "distributed"),
                        f"from fcd.cli import main; sys.exit(main(['campaign', {str(spec)!r}, '--out', "
                        f"{str(tmp_path / 'out')!r}]))")
    assert campaign.returncode == 2, campaign.stderr
    assert campaign.stderr.strip().splitlines()[-1].endswith("pip install 'fcd[campaign]'")


#: The issue's bound on the daemon's memory in flight [MB] (fcd bench startup and loop-jitter report it).
TARGET_RSS_MB = 150.0


def test_the_daemon_in_flight_stays_within_150_mb(tmp_path, monkeypatch):
    """With the kernels compiled ahead of time (91 MB measured; 226 MB with numba's JIT, whose LLVM alone
    maps 108 MB): the process a vehicle runs once ``make`` has built them."""
    monkeypatch.setenv("FCD_KERNELS", "aot")
    with VehicleProcess(tmp_path, params={"FS_GCS_ENABLE": 0, "DISARM_DELAY": 127.0}) as v:
        assert v.command(176, 1, GUIDED) == 0
        v.arm_when_ready()
        assert v.command(22, 0, 0, 0, 0, 0, 0, 3.0) == 0
        assert v.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2500, timeout=60.0) is not None
        status = dict(line.split(":", 1) for line in open(f"/proc/{v.process.pid}/status").read().splitlines())
        peak_mb = int(status["VmHWM"].split()[0]) / 1024.0
    assert peak_mb <= TARGET_RSS_MB
