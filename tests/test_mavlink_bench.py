"""The MAVLink benchmarks run and report their figures with units in their keys.

What the figures are is the benchmark's to print, never a test's to judge: a loaded
machine's timings are its own.  Only the structure is checked here.
"""

import math

import pytest

from bench.registry import registry

pytestmark = pytest.mark.e2e


def _timings(figures: dict, *keys: str) -> None:
    for key in keys:
        assert key.endswith(("_ms", "_s")), key  # the unit in the key
        assert isinstance(figures[key], float) and math.isfinite(figures[key]), (key, figures[key])


def test_params_and_mission_upload_benchmarks_report_figures():
    benches = registry()
    params = benches["params"].run(seconds=0.1)
    assert params["parameters"] > 100 and params["downloads"] >= 3  # the whole table, each time
    _timings(params, "download_p50_ms", "download_max_ms", "target_download_s")
    assert isinstance(params["met"], bool)
    upload = benches["mission-upload"].run(seconds=0.1)
    assert upload["items"] == 200 and upload["uploads"] >= 2 and upload["client"] in ("mavsdk", "pymavlink")
    _timings(upload, "upload_p50_s", "upload_max_s", "target_upload_s",
             *(("download_p50_s", "download_max_s") if upload["client"] == "mavsdk" else ()))
    assert isinstance(upload["met"], bool)
