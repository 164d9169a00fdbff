"""The command line: fcd sim, fcd bench and the gcs-tui placeholder, through the installed scripts too."""

import json
import shutil
import subprocess
import sys

import pytest

from fcd.cli import main

pytestmark = pytest.mark.unit


def test_bench_lists_its_benchmarks(capsys):
    assert main(["bench", "--list"]) == 0
    assert "plant" in capsys.readouterr().out


def test_bench_plant_prints_one_json_object_with_units_in_keys(capsys):
    assert main(["bench", "plant", "--json", "--seconds", "0.2"]) == 0
    figures = json.loads(capsys.readouterr().out)["plant"]
    for key in ("rtf", "step_p50_us", "step_p99_us", "el_rtf", "target_rtf", "met"):
        assert key in figures
    assert figures["rtf"] > 0 and figures["step_p99_us"] >= figures["step_p50_us"] > 0


@pytest.mark.parametrize("argv, message", [
    (["bench", "nope"], "unknown benchmark nope; valid: plant"),
    (["bench"], "name at least one benchmark"),
    (["bench", "plant", "--seconds", "-1"], "--seconds must be > 0"),
    (["sim", "nope"], "unknown scenario 'nope'; valid: stabilize-steps, althold-step, gnss-square"),
    (["sim", "gnss-square", "--controller", "pid"], "unknown controller 'pid'; valid: lqi, hinf"),
    (["sim", "gnss-square", "--design", "best"], "unknown design 'best'; valid: thesis, tuned"),
    (["sim", "gnss-square", "--noise", "loud"], "unknown noise profile 'loud'; valid: ideal, thesis-phone, gnss-module"),
    (["sim", "gnss-square", "--estimator", "ekf"], "unknown estimator 'ekf'"),
    (["sim", "althold-step", "--frame", "H"], "frame"),
    (["sim", "althold-step", "--model", "rk4"], "model"),
])
def test_bad_usage_exits_2_with_one_line(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


@pytest.mark.scenario
def test_sim_flies_a_scenario_and_writes_a_plot(tmp_path, capsys):
    plot = tmp_path / "square.png"
    assert main(["sim", "gnss-square", "--json", "--plot", str(plot), "--seed", "3"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["passed"] and summary["scenario"] == "gnss-square" and summary["seed"] == 3
    assert summary["controller"] == "lqi" and summary["design"] == "tuned" and summary["noise"] == "ideal"
    assert summary["position_error_mean_m"] < 0.15
    assert plot.stat().st_size > 10_000 and plot.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.scenario
def test_sim_table_for_people(capsys):
    assert main(["sim", "althold-step", "--model", "euler-lagrange", "--frame", "+"]) == 0
    out = capsys.readouterr().out
    assert "settling_s" in out and "PASS" in out


def _script(name: str) -> str:
    path = shutil.which(name) or str((__import__("pathlib").Path(sys.executable).parent / name))
    return path


@pytest.mark.e2e
def test_console_scripts_are_installed():
    out = subprocess.run([_script("fcd"), "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("fcd ")
    gcs = subprocess.run([_script("gcs-tui"), "--help"], capture_output=True, text=True, timeout=60)
    assert gcs.returncode == 0 and "--connect" in gcs.stdout and "--sitl" in gcs.stdout


def test_sim_refuses_a_bad_vehicle_file_in_one_line(tmp_path, capsys):
    path = tmp_path / "v.toml"
    path.write_text("[vehicle]\narm_length_m = 0\n")
    assert main(["sim", "althold-step", "--vehicle", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "vehicle.arm_length_m" in err[0]


def test_design_prints_the_design_as_json(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path))
    assert main(["design", "--mode", "althold", "--controller", "lqi", "--design", "thesis", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["order"] == 4 and out["closed_loop_pole_max_abs"] < 1
    assert out["model_checks"]["controllability_rank"] == 8
    assert out["report"]["cached"] is False


@pytest.mark.parametrize("argv, word", [
    (["design", "--mode", "hover", "--controller", "lqi"], "mode"),
    (["design", "--mode", "gnss", "--controller", "pid"], "controller"),
    (["design", "--mode", "gnss", "--controller", "lqi", "--design", "best"], "design"),
])
def test_design_refuses_unknown_names(capsys, argv, word):
    assert main(argv) == 2
    assert word in capsys.readouterr().err


def test_design_exits_1_with_one_line_when_the_design_fails(capsys, tmp_path, monkeypatch):
    # A valid vehicle file the design cannot serve: with g ~ 0 the hover thrust is ~ 0, so tilting
    # gives no horizontal force and the GNSS mode's x, y integrals cannot be held (PBH rank < n).
    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path))
    vehicle = tmp_path / "weightless.toml"
    vehicle.write_text("[vehicle]\ngravity_mps2 = 1e-30\n")
    assert main(["design", "--mode", "gnss", "--controller", "lqi", "--vehicle", str(vehicle), "--no-cache"]) == 1
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and captured.out == ""
    assert err[0].startswith("fcd design: lqi design for gnss failed: the augmented system is not stabilizable")


@pytest.mark.slow  # every mode's and controller's design, cold
def test_control_benchmarks_report_figures_with_units(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path))
    assert main(["bench", "control-step", "design", "--json", "--seconds", "0.2"]) == 0
    figures = json.loads(capsys.readouterr().out)
    step, design = figures["control-step"], figures["design"]
    for mode in ("stabilize", "althold", "gnss"):
        for kind in ("lqi", "hinf"):
            assert step[f"{mode}_{kind}_p99_us"] >= step[f"{mode}_{kind}_p50_us"] > 0
            assert design[f"{mode}_{kind}_cold_s"] > 0
    assert {"worst_p99_us", "target_p99_us", "met"} <= set(step)
    assert design["cached_total_ms"] > 0 and isinstance(design["met"], bool)


@pytest.mark.e2e
def test_the_gateway_benchmark_reports_codec_round_trip_size_and_simavr_speed(capsys):
    assert main(["bench", "gateway", "--json", "--seconds", "0.2"]) == 0
    figures = json.loads(capsys.readouterr().out)["gateway"]
    for name in ("encode_motor", "decode_telemetry"):
        assert figures[f"{name}_p99_us"] >= figures[f"{name}_p50_us"] > 0
    assert figures["round_trip_p99_ms"] >= figures["round_trip_p50_ms"] > 1.0  # 19 bytes at 115200 baud
    assert figures["round_trip_lost"] == 0
    assert 1000 < figures["flash_bytes"] < 64 * 1024 and 0 < figures["ram_bytes"] < 8192
    assert figures["simavr_rtf"] > 0 and isinstance(figures["met"], bool)


def _parsers():
    """(command, parser) for ``fcd`` and every sub-command, nested ones too."""
    import argparse

    from fcd.cli import build_parser

    stack = [("fcd", build_parser())]
    while stack:
        name, parser = stack.pop()
        yield name, parser
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                stack.extend((f"{name} {sub}", p) for sub, p in action.choices.items())


def test_every_help_is_plain_text():
    """reST markup is for the docs: ``--help`` shows none (the module docstrings feed some descriptions)."""
    names = []
    for name, parser in _parsers():
        names.append(name)
        assert "`" not in parser.format_help(), name
    assert {"fcd", "fcd run", "fcd design", "fcd identify thrust", "fcd params-metadata"} <= set(names)


def _choices_shown():
    """(command, option, its valid names where the code keeps them)."""
    import typing

    from fcd.control.design import CONTROLLERS
    from fcd.control.designer import DESIGNS
    from fcd.models import rigid_body
    from fcd.models.reduced import MODES
    from fcd.models.vehicle import Frame
    from sitl.sensors.noise import PROFILE_NAMES
    from sitl.scenarios.flights import ESTIMATORS, SCENARIOS

    return [("fcd sim", "scenario", SCENARIOS), ("fcd sim", "--controller", CONTROLLERS),
            ("fcd sim", "--design", DESIGNS), ("fcd sim", "--noise", PROFILE_NAMES),
            ("fcd sim", "--estimator", ESTIMATORS), ("fcd sim", "--model", rigid_body.MODEL_NAMES),
            ("fcd sim", "--frame", typing.get_args(Frame)), ("fcd design", "--mode", MODES),
            ("fcd design", "--controller", CONTROLLERS), ("fcd design", "--design", DESIGNS)]


def test_help_shows_the_choices_the_code_accepts():
    parsers = dict(_parsers())
    for command, option, valid in _choices_shown():
        [action] = [a for a in parsers[command]._actions if option in (a.dest, *a.option_strings)]
        shown = "{" + ",".join(valid) + "}"
        assert action.metavar == shown, (command, option)
        assert shown in parsers[command].format_help()
