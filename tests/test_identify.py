"""Tests of the chapter-3 identification tools: bifilar inertia, thrust fit, ``fcd identify``."""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fcd.errors import ParameterError
from fcd.identify import cli as identify_cli
from fcd.identify.inertia import (
    THESIS_GRAVITY_MPS2,
    THESIS_MASS_KG,
    THESIS_TABLE_3_4,
    bifilar_inertia_kgm2,
)
from fcd.identify.thrust_fit import (
    ThrustCsvError,
    ThrustFitError,
    fit_thrust_csv,
    fit_thrust_curve,
    parse_thrust_csv,
)
from fcd.models.thrust import ThrustCurve

pytestmark = pytest.mark.unit

G = THESIS_GRAVITY_MPS2
EQ_3_5 = (5.441e-5, 0.01586, 0.014808)  # F = a PWM^2 + b PWM + c [N]
EQ_3_6 = (-1.983, 47.84, 3.835)  # PWM = a F^2 + b F + c
THESIS_COMMANDS = np.arange(0.0, 251.0, 10.0)  # 3.2.3: 0..255 in steps of 10



def quadratic(coefficients, x):
    a, b, c = coefficients
    return (a * x + b) * x + c


def write_csv(path: Path, commands, readings_kg, header: str | None = "command,scale_reading_kg"):
    lines = [header] if header else []
    # repr keeps every digit, so noise-free data fits exactly.
    lines += [f"{float(c):g},{float(m)!r}" for c, m in zip(commands, readings_kg)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def run_identify(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="fcd")
    identify_cli.add_parser(parser.add_subparsers(dest="command", required=True), "identify")
    args = parser.parse_args(argv)
    return args.handler(args)


# --- bifilar pendulum (eq. 3.3, Table 3.4) -------------------------------------------

# Recomputed from the table's inputs: each rounds to the printed 4 decimals.
COMPUTED_TABLE_3_4 = {"x": 0.0134778, "y": 0.0123615, "z": 0.0335951}


@pytest.mark.parametrize("trial", THESIS_TABLE_3_4, ids=lambda t: t.axis)
def test_table_3_4_reproduced_from_its_inputs(trial):
    j = bifilar_inertia_kgm2(THESIS_MASS_KG, trial.rope_length_m, trial.half_separation_m,
                             trial.period_s, G)
    assert j == pytest.approx(COMPUTED_TABLE_3_4[trial.axis], abs=1e-7)
    assert round(j, 4) == trial.printed_inertia_kgm2
    assert abs(j - trial.printed_inertia_kgm2) <= 5e-5
    assert trial.inertia_kgm2() == j


def test_bifilar_scaling():
    # J is linear in m and g, quadratic in T and l, inverse in r.
    base = bifilar_inertia_kgm2(1.0, 1.0, 0.2, 1.0, 9.807)
    assert bifilar_inertia_kgm2(2.0, 1.0, 0.2, 1.0, 9.807) == pytest.approx(2 * base)
    assert bifilar_inertia_kgm2(1.0, 2.0, 0.2, 1.0, 9.807) == pytest.approx(base / 2)
    assert bifilar_inertia_kgm2(1.0, 1.0, 0.4, 1.0, 9.807) == pytest.approx(4 * base)
    assert bifilar_inertia_kgm2(1.0, 1.0, 0.2, 2.0, 9.807) == pytest.approx(4 * base)
    assert base == pytest.approx(9.807 * 0.04 / (4 * math.pi**2))


GOOD_INERTIA_ARGS = {"mass_kg": 1.568, "rope_length_m": 1.18, "half_separation_m": 0.173,
                     "period_s": 1.168, "gravity_mps2": 9.807}


@pytest.mark.parametrize("name", list(GOOD_INERTIA_ARGS))
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, -math.inf, "1.0", None, True])
def test_bifilar_rejects_bad_input_naming_it(name, bad):
    with pytest.raises(ParameterError) as info:
        bifilar_inertia_kgm2(**{**GOOD_INERTIA_ARGS, name: bad})
    assert info.value.name == name
    assert name in str(info.value)


# --- thrust fit (eq. 3.4-3.6) ----------------------------------------------------------

def test_thesis_grid_from_eq_3_5_gives_eq_3_5(tmp_path):
    readings_kg = quadratic(EQ_3_5, THESIS_COMMANDS) / G
    fit = fit_thrust_csv(write_csv(tmp_path / "eq35.csv", THESIS_COMMANDS, readings_kg))
    assert fit.point_count == 26
    assert (fit.forward.a, fit.forward.b, fit.forward.c) == pytest.approx(EQ_3_5, rel=1e-9)
    assert fit.forward.max_abs_residual < 1e-12
    assert isinstance(fit.curve, ThrustCurve)
    assert (fit.curve.a_n, fit.curve.b_n, fit.curve.c_n) == pytest.approx(EQ_3_5, rel=1e-9)
    assert (fit.curve.inv_a, fit.curve.inv_b, fit.curve.inv_c) == (
        fit.inverse.a, fit.inverse.b, fit.inverse.c)


def test_inverse_fit_of_eq_3_5_is_consistent_with_it_and_with_eq_3_6():
    # A quadratic cannot invert a quadratic exactly.  On the thesis grid the least-squares
    # inverse is (-2.044, 47.80, 4.72), residual rms 2.22 / max 5.43 commands; the thesis's
    # own eq. 3.6, fitted to its measured points, misses eq. 3.5 by rms 2.48 / max 4.54.
    forces_n = quadratic(EQ_3_5, THESIS_COMMANDS)
    fit = fit_thrust_curve(THESIS_COMMANDS, forces_n / G)
    miss = fit.inverse.evaluate(forces_n) - THESIS_COMMANDS
    assert fit.inverse.rms_residual == pytest.approx(np.sqrt(np.mean(miss**2)))
    assert fit.inverse.max_abs_residual == pytest.approx(np.max(np.abs(miss)))
    assert fit.inverse.rms_residual == pytest.approx(2.224, abs=1e-3)
    assert fit.inverse.max_abs_residual < 6.0
    thesis_miss = quadratic(EQ_3_6, forces_n) - THESIS_COMMANDS
    assert np.max(np.abs(thesis_miss)) < 5.0
    # Least squares cannot do worse on its own points than the thesis's coefficients.
    assert fit.inverse.rms_residual <= np.sqrt(np.mean(thesis_miss**2))


def test_linear_thrust_gives_exact_inverse():
    # With a = 0 the inverse is itself a (degenerate) quadratic, so both fits are exact.
    commands = np.arange(0.0, 256.0, 5.0)
    fit = fit_thrust_curve(commands, (0.02 * commands + 0.01) / G)
    assert fit.forward.a == pytest.approx(0.0, abs=1e-12)
    assert (fit.inverse.a, fit.inverse.b, fit.inverse.c) == pytest.approx(
        (0.0, 50.0, -0.5), abs=1e-7)
    assert fit.inverse.max_abs_residual < 1e-8


def test_fit_recovers_other_known_coefficients(tmp_path):
    truth = (4.0e-5, 0.02, 0.03)
    commands = np.arange(0.0, 256.0, 5.0)
    path = write_csv(tmp_path / "known.csv", commands, quadratic(truth, commands) / G, header=None)
    fit = fit_thrust_csv(path)
    assert (fit.forward.a, fit.forward.b, fit.forward.c) == pytest.approx(truth, rel=1e-9)
    assert fit.forward.rms_residual < 1e-12


def test_fit_with_scale_noise():
    # Eight runs of the thesis grid (two per motor, four motors) with 2 g of scale noise.
    noise_kg = 0.002
    commands = np.tile(THESIS_COMMANDS, 8)
    rng = np.random.default_rng(1)
    readings_kg = quadratic(EQ_3_5, commands) / G + rng.normal(0.0, noise_kg, commands.size)
    fit = fit_thrust_curve(commands, np.clip(readings_kg, 0.0, None))
    grid = np.linspace(0.0, 255.0, 256)
    assert np.max(np.abs(fit.forward.evaluate(grid) - quadratic(EQ_3_5, grid))) < 0.03
    assert fit.forward.a == pytest.approx(EQ_3_5[0], rel=0.04)
    assert fit.forward.b == pytest.approx(EQ_3_5[1], rel=0.04)
    assert 0.8 < fit.forward.rms_residual / (noise_kg * G) < 1.2
    assert fit.curve.command_fit(fit.curve.force_n(158.0)) == pytest.approx(158.0, abs=8.0)


def test_csv_accepts_header_comments_blank_lines_and_bom(tmp_path):
    text = "\ufeffcommand , reading_kg\n# motor 1, run 1\n\n  0, 0.0015 \n#10,9\n10,0.0185\r\n20,0.040\n"
    path = tmp_path / "ok.csv"
    path.write_text(text, encoding="utf-8")
    samples = parse_thrust_csv(path.read_text(encoding="utf-8-sig"))
    assert [(s.line_number, s.command, s.scale_reading_kg) for s in samples] == [
        (4, 0.0, 0.0015), (6, 10.0, 0.0185), (7, 20.0, 0.040)]
    assert fit_thrust_csv(path).point_count == 3


def test_malformed_rows_are_all_reported_by_line_number():
    text = "\n".join([
        "command,scale_reading_kg",  # 1 header
        "10,0.02",                   # 2 ok
        "20",                        # 3 one column
        "30,0.05,x",                 # 4 three columns
        "forty,0.06",                # 5 not a number
        "50,nan",                    # 6 not finite
        "inf,0.1",                   # 7 not finite
        "# 300,1",                   # 8 comment
        "300,0.1",                   # 9 command out of range
        "-1,0.1",                    # 10 command out of range
        "60,-0.01",                  # 11 negative reading
        "256,-1",                    # 12 both problems on one line
        "command,kg",                # 13 a header after data is a bad row
    ])
    with pytest.raises(ThrustCsvError) as info:
        parse_thrust_csv(text)
    problems = {p.line_number: p.problem for p in info.value.problems}
    assert sorted(problems) == [3, 4, 5, 6, 7, 9, 10, 11, 12, 13]
    assert "got 1" in problems[3] and "got 3" in problems[4]
    assert "not a number" in problems[5] and "not finite" in problems[6]
    assert "not finite" in problems[7]
    assert "outside 0..255" in problems[9] and "outside 0..255" in problems[10]
    assert "negative" in problems[11]
    assert "outside" in problems[12] and "negative" in problems[12]
    assert "not a number" in problems[13]
    assert "line 3:" in str(info.value) and "line 13:" in str(info.value)


def test_too_few_distinct_points():
    with pytest.raises(ThrustFitError, match="3 distinct commands, got 2"):
        fit_thrust_curve([10, 10, 20, 20], [0.01, 0.011, 0.03, 0.031])
    with pytest.raises(ThrustFitError, match="distinct forces"):
        fit_thrust_curve([10, 20, 30], [0.05, 0.05, 0.05])
    assert parse_thrust_csv("command,kg\n# nothing yet\n") == ()
    with pytest.raises(ThrustFitError, match="got 0"):
        fit_thrust_curve([], [])


def test_fit_rejected_by_thrust_curve_surfaces_its_parameter_error():
    # A motor that starts only at command 30: its zero readings bend the fit downwards.
    commands = [0, 10, 20, 30, 40, 50]
    readings_kg = [0.0, 0.0, 0.0, 0.05, 0.15, 0.30]
    with pytest.raises(ThrustFitError, match="valid thrust curve") as info:
        fit_thrust_curve(commands, readings_kg)
    assert isinstance(info.value.parameter_error, ParameterError)
    assert info.value.__cause__ is info.value.parameter_error
    assert info.value.parameter_error.name.startswith("thrust.")
    assert info.value.forward is not None and info.value.inverse is not None


@pytest.mark.parametrize("kwargs, name, match", [
    ({"commands": [0, 10, 300]}, "commands", r"^commands = 300\.0 .* finite values in 0\.\.255$"),
    ({"commands": [0, 10, math.nan]}, "commands", r"^commands = nan .* finite values in 0\.\.255$"),
    ({"scale_readings_kg": [0.0, -0.1, 0.1]}, "scale_readings_kg", r"^scale_readings_kg = -0\.1 .* >= 0 kg$"),
    ({"scale_readings_kg": [0.0, 0.1]}, "scale_readings_kg",
     r"^scale_readings_kg = \(2,\) .* same length as commands \(3,\)$"),
    # ndim != 1: a table of rows, or a single number, is not a list of points.
    ({"commands": [[0, 10, 20]], "scale_readings_kg": [[0.0, 0.02, 0.05]]}, "commands",
     r"^commands = \(1, 3\) .* a 1-D array$"),
    ({"commands": 10.0, "scale_readings_kg": 0.02}, "commands", r"^commands = \(\) .* a 1-D array$"),
    ({"gravity_mps2": 0.0}, "gravity_mps2", r"^gravity_mps2 = 0\.0 .* a finite number > 0$"),
    ({"gravity_mps2": math.inf}, "gravity_mps2", r"^gravity_mps2 = inf .* a finite number > 0$"),
])
def test_fit_rejects_bad_arrays_naming_them(kwargs, name, match):
    args = {"commands": [0, 10, 20], "scale_readings_kg": [0.0, 0.02, 0.05], **kwargs}
    with pytest.raises(ParameterError, match=match) as info:
        fit_thrust_curve(**args)
    assert info.value.name == name


def test_a_short_dead_band_fits_a_negative_constant_and_a_long_one_a_falling_curve():
    readings_kg = quadratic(EQ_3_5, THESIS_COMMANDS) / G
    # Stopped at 0, 10 and 20: the constant goes negative, ThrustCurve accepts it as a dead band.
    fit = fit_thrust_curve(THESIS_COMMANDS, np.where(THESIS_COMMANDS <= 20.0, 0.0, readings_kg))
    assert fit.forward.c == pytest.approx(-0.1093, abs=1e-4)
    assert fit.curve.force_n(5.0) == 0.0 and fit.forward.max_abs_residual == pytest.approx(0.2618, abs=1e-4)
    # Stopped up to 120 still fits; up to 130 the parabola falls at command 0 and is refused.
    fit_thrust_curve(THESIS_COMMANDS, np.where(THESIS_COMMANDS <= 120.0, 0.0, readings_kg))
    with pytest.raises(ThrustFitError, match=r"thrust\.a_n/b_n = .* increasing on 0\.\.255 "
                                             r"\(2 a c \+ b > 0 at c = 0 and 255\)") as info:
        fit_thrust_curve(THESIS_COMMANDS, np.where(THESIS_COMMANDS <= 130.0, 0.0, readings_kg))
    assert info.value.forward.b <= 0.0  # dF/dc = b at command 0


# --- fcd identify ----------------------------------------------------------------------

INERTIA_X = ["--mass", "1.568", "--rope-length", "1.18", "--half-separation", "0.173",
             "--period", "1.168"]


def test_cli_inertia_json(capsys):
    assert run_identify(["identify", "inertia", *INERTIA_X, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert round(out["inertia_kgm2"], 4) == 0.0135
    assert out["gravity_mps2"] == 9.807


def test_cli_inertia_human(capsys):
    assert run_identify(["identify", "inertia", *INERTIA_X, "--gravity", "9.81"]) == 0
    assert capsys.readouterr().out.strip() == "J = 0.013482 kg m^2"


def test_cli_thesis_table(capsys):
    assert run_identify(["identify", "inertia", "--thesis-table", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {k: round(v, 4) for k, v in out["inertia_kgm2"].items()} == out["printed_inertia_kgm2"]
    assert out["printed_inertia_kgm2"] == {"x": 0.0135, "y": 0.0124, "z": 0.0336}
    assert run_identify(["identify", "inertia", "--thesis-table"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines[2:]] == ["x", "y", "z"]
    assert "0.013478" in lines[2] and "0.0135" in lines[2]


@pytest.mark.parametrize("argv, option", [
    (["--mass", "-1", "--rope-length", "1.18", "--half-separation", "0.173", "--period", "1.1"],
     "--mass"),
    (["--mass", "1.5", "--rope-length", "nan", "--half-separation", "0.173", "--period", "1.1"],
     "--rope-length"),
    (INERTIA_X + ["--gravity", "0"], "--gravity"),
    (["--mass", "1.5", "--rope-length", "1.18", "--period", "1.1"], "--half-separation"),
    (["--thesis-table", "--period", "1.1"], "--period"),
])
def test_cli_inertia_bad_arguments(capsys, argv, option):
    assert run_identify(["identify", "inertia", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    err_lines = captured.err.splitlines()
    assert len(err_lines) == 1 and option in err_lines[0]


def test_cli_thrust_table_and_json(tmp_path, capsys):
    path = write_csv(tmp_path / "eq35.csv", THESIS_COMMANDS, quadratic(EQ_3_5, THESIS_COMMANDS) / G)
    assert run_identify(["identify", "thrust", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["point_count"] == 26
    assert [out["forward"][k] for k in "abc"] == pytest.approx(EQ_3_5, rel=1e-9)
    assert out["inverse"]["rms_residual_command"] == pytest.approx(2.224, abs=1e-3)
    assert set(out["thrust_curve"]) == {"a_n", "b_n", "c_n", "inv_a", "inv_b", "inv_c"}
    assert run_identify(["identify", "thrust", str(path)]) == 0
    text = capsys.readouterr().out
    assert "5.44100e-05" in text and "F(command) [N]" in text and "command(F [N])" in text


def test_cli_thrust_bad_rows_one_line_each(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("command,kg\n10,0.02\n20,x\n\n300,0.1\n40,0.1,7\n", encoding="utf-8")
    assert run_identify(["identify", "thrust", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert [line.split(": ")[0] for line in captured.err.splitlines()] == [
        f"{path}:3", f"{path}:5", f"{path}:6"]


def test_cli_thrust_missing_file_and_unusable_fit(tmp_path, capsys):
    assert run_identify(["identify", "thrust", str(tmp_path / "absent.csv")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "absent.csv" in err[0] and "cannot read" in err[0]
    path = tmp_path / "two.csv"
    path.write_text("0,0\n10,0.01\n", encoding="utf-8")
    assert run_identify(["identify", "thrust", str(path)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "3 distinct commands" in err[0]


def test_fcd_main_identify(capsys):
    from fcd.cli import main

    assert main(["identify", "inertia", "--thesis-table", "--json"]) == 0
    assert set(json.loads(capsys.readouterr().out)["inertia_kgm2"]) == {"x", "y", "z"}
    assert main(["identify", "inertia", "--mass", "0", *INERTIA_X[2:]]) == 2
    assert "--mass" in capsys.readouterr().err


@pytest.mark.e2e
def test_installed_console_script_inertia_json():
    script = shutil.which("fcd", path=str(Path(sys.executable).parent)) or shutil.which("fcd")
    assert script is not None, "the fcd console script is not installed"
    done = subprocess.run([script, "identify", "inertia", *INERTIA_X, "--json"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert round(json.loads(done.stdout)["inertia_kgm2"], 4) == 0.0135
