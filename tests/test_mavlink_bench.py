"""The MAVLink benchmarks run and report their figures with units in their keys."""

from bench.registry import registry


def test_params_and_mission_upload_benchmarks_report_figures():
    benches = registry()
    params = benches["params"].run(seconds=0.1)
    assert params["parameters"] > 100 and params["download_p50_ms"] > 0 and isinstance(params["met"], bool)
    upload = benches["mission-upload"].run(seconds=0.1)
    assert upload["items"] == 200 and upload["upload_p50_s"] > 0 and upload["client"] in ("mavsdk", "pymavlink")
