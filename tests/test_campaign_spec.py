"""Campaign specs, sampling and single runs: no cluster needed."""

import math

import pytest

from fcd.cli import main
from sitl.campaign.runner import METRIC_COLUMNS, run_job
from sitl.campaign.sampling import draw_samples, jobs
from sitl.campaign.spec import SpecError, parse_spec
from sitl.scenarios.flights import ScenarioResult

pytestmark = pytest.mark.scenario

BASE = {"scenarios": ["althold-step"], "controllers": ["lqi", "hinf"], "designs": ["tuned"], "samples": 5,
        "seed": 3}


def spec_of(campaign=None, uncertainty=None):
    return parse_spec({"campaign": {**BASE, **(campaign or {})}, "uncertainty": uncertainty or {}})


@pytest.mark.unit
@pytest.mark.parametrize("text, key", [
    ('[campaign]\nscenarios=["althold-step"]\ncontrollers=["lqi"]\ndesigns=["tuned"]\nsamples=0\n',
     "campaign.samples"),
    ('[campaign]\nscenarios=["hover"]\ncontrollers=["lqi"]\ndesigns=["tuned"]\nsamples=2\n', "campaign.scenarios"),
    ('[campaign]\nscenarios=["althold-step"]\ncontrollers=["pid"]\ndesigns=["tuned"]\nsamples=2\n',
     "campaign.controllers"),
    ('[campaign]\nscenarios=["althold-step"]\ncontrollers=["lqi"]\ndesigns=["tuned"]\nsamples=2\nsampling="sobol"\n',
     "campaign.sampling"),
    ('[campaign]\nscenarios=["althold-step"]\ncontrollers=["lqi"]\ndesigns=["tuned"]\nsamples=2\n'
     '[uncertainty]\nmass_kg={relative=1.5}\n', "uncertainty.mass_kg"),
    ('[campaign]\nscenarios=["althold-step"]\ncontrollers=["lqi"]\ndesigns=["tuned"]\nsamples=2\n'
     '[uncertainty]\ncg_offset_m={low=0.0,high=0.01}\n', "uncertainty.cg_offset_m"),
    ('[campaign]\nscenarios=["althold-step"]\ncontrollers=["lqi"]\ndesigns=["tuned"]\nsamples=2\n'
     '[uncertainty]\ncg_offset_x_m={relative=0.1}\n', "uncertainty.cg_offset_x_m"),
    ('[campaign]\nscenarios=["althold-step"]\ncontrollers=["lqi"]\ndesigns=["tuned"]\nsamples=2\n'
     '[uncertainty]\narm_length_m={low=0.2,high=0.3}\ncg_offset_y_m={low=-0.02,high=0.11}\n',
     "uncertainty.cg_offset_y_m"),
    ('[campaign]\nscenarios=["althold-step"]\ncontrollers=["lqi"]\ndesigns=["tuned"]\nsamples=2\n'
     '[uncertainty]\nnoise=["loud"]\n', "uncertainty.noise"),
    ('[campaign]\nscenarios=["althold-step"]\ncontrollers=["lqi"]\ndesigns=["tuned"]\nsamples=2\nwind=3\n',
     "campaign.wind"),
    ('[campaign\n', "spec file"),
])
def test_a_bad_spec_exits_2_with_one_line_naming_the_key(tmp_path, capsys, text, key):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"fcd campaign: {key}: ")
    assert not (tmp_path / "out").exists()


@pytest.mark.unit
def test_lhs_samples_are_stratified_reproducible_and_within_bounds():
    spec = spec_of({"samples": 10}, {"mass_kg": {"relative": 0.3}, "motor_time_constant_s": {"low": 0.0, "high": 0.05},
                                     "noise": ["ideal", "thesis-phone"]})
    samples = draw_samples(spec)
    assert samples == draw_samples(spec)
    masses = sorted(s["mass_kg"] for s in samples)
    low, high = 1.568 * 0.7, 1.568 * 1.3
    strata = [int((m - low) / (high - low) * 10) for m in masses]
    assert strata == list(range(10))
    assert {s["noise"] for s in samples} == {"ideal", "thesis-phone"}
    assert draw_samples(spec_of({"samples": 10, "seed": 4}, {"mass_kg": {"relative": 0.3}})) != \
        draw_samples(spec_of({"samples": 10}, {"mass_kg": {"relative": 0.3}}))


@pytest.mark.unit
def test_random_sampling_is_reproducible_too():
    spec = spec_of({"sampling": "random"}, {"mass_kg": {"relative": 0.3}})
    assert draw_samples(spec) == draw_samples(spec)


@pytest.mark.unit
def test_every_controller_flies_the_same_samples_with_the_same_noise_seed():
    spec = spec_of({"designs": ["thesis", "tuned"]}, {"mass_kg": {"relative": 0.3}, "gust_scale": {"low": 0.5, "high": 2.0}})
    all_jobs = jobs(spec)
    assert len(all_jobs) == spec.total_runs == 20
    assert len({j.run_id for j in all_jobs}) == 20
    for sample in range(5):
        mine = [j for j in all_jobs if j.sample == sample]
        assert len(mine) == 4
        assert len({j.inputs for j in mine}) == 1 and len({j.noise_seed for j in mine}) == 1


def test_a_run_that_raises_is_recorded_as_failed_with_its_reason():
    (job, *_) = jobs(spec_of({"samples": 1}, {"mass_kg": 3.5}))   # more than four motors lift
    row = run_job(job)
    assert row["status"] == "failed"
    assert row["reason"].startswith("raised ParameterError") and "thrust" in row["reason"]
    assert row["in_mass_kg"] == 3.5


def _result(passed=True, failure=None, saturation_s=0.0):
    import numpy as np

    return ScenarioResult("althold-step", np.zeros(1), np.zeros((1, 12)), np.zeros((1, 12)), np.zeros((1, 4)),
                          {}, saturation_s, passed=passed, failure=failure)


def test_divergence_and_nan_are_failures_with_their_reasons():
    (job, *_) = jobs(spec_of({"samples": 1}))
    diverged = run_job(job, simulate=lambda *a, **k: _result(False, "diverged"))
    assert (diverged["status"], diverged["reason"]) == ("failed", "diverged")
    nan = run_job(job, simulate=lambda *a, **k: _result(saturation_s=math.nan))
    assert (nan["status"], nan["reason"]) == ("failed", "NaN in saturation_s")


def test_a_sampled_plant_is_flown_with_the_nominal_controller():
    (job, *_) = jobs(spec_of({"samples": 1, "duration_s": 12.0},
                             {"mass_kg": 1.7, "thrust_scale": 0.95, "motor_time_constant_s": 0.03}))
    seen = {}

    def simulate(name, **kw):
        seen.update(kw)
        return _result()

    assert run_job(job, simulate=simulate)["status"] == "ok"
    assert seen["plant_vehicle"].mass_kg == 1.7
    assert seen["plant_vehicle"].thrust.b_n == pytest.approx(0.01586 * 0.95)
    assert seen["plant_vehicle"].motor_time_constant_s == (0.03,) * 4 and seen["duration_s"] == 12.0
    assert "vehicle" not in seen   # the controller keeps the thesis's prototype


def test_a_heavier_plant_really_flies_differently():
    (light, *_) = jobs(spec_of({"samples": 1, "controllers": ["lqi"], "duration_s": 13.0}, {"mass_kg": 1.3}))
    (heavy, *_) = jobs(spec_of({"samples": 1, "controllers": ["lqi"], "duration_s": 13.0}, {"mass_kg": 2.0}))
    a, b = run_job(light), run_job(heavy)
    assert a["status"] == b["status"] == "ok"
    figures = [column for column in METRIC_COLUMNS if column != "wall_s"]
    assert [a[column] for column in figures] != [b[column] for column in figures]  # the trim shows somewhere


def test_cg_offsets_are_signed_intervals_sampled_with_the_others_and_recorded_as_inputs():
    spec = spec_of({"samples": 8}, {"mass_kg": {"relative": 0.1}, "cg_offset_x_m": {"low": -0.02, "high": 0.02},
                                    "cg_offset_y_m": {"low": -0.01, "high": 0.03}, "cg_offset_z_m": -0.01})
    samples = draw_samples(spec)
    xs = sorted(s["cg_offset_x_m"] for s in samples)
    assert [int((x + 0.02) / 0.04 * 8) for x in xs] == list(range(8))   # a stratum each: Latin hypercube
    assert all(-0.01 <= s["cg_offset_y_m"] <= 0.03 for s in samples)
    assert {s["cg_offset_z_m"] for s in samples} == {-0.01}
    for sample in range(8):
        assert len({j.inputs for j in jobs(spec) if j.sample == sample}) == 1   # paired across controllers
    seen = {}

    def simulate(name, **kw):
        seen.update(kw)
        return _result()

    (job, *_) = jobs(spec)
    row = run_job(job, simulate=simulate)
    inputs = dict(job.inputs)
    assert (row["in_cg_offset_x_m"], row["in_cg_offset_y_m"], row["in_cg_offset_z_m"]) == \
        (inputs["cg_offset_x_m"], inputs["cg_offset_y_m"], -0.01)
    assert seen["plant_vehicle"].cg_offset_flu_m == (inputs["cg_offset_x_m"], inputs["cg_offset_y_m"], -0.01)


def test_a_cg_offset_really_changes_the_flight():
    base = {"samples": 1, "controllers": ["lqi"], "duration_s": 13.0}
    (centred, *_) = jobs(spec_of(base, {"cg_offset_x_m": 0.0}))
    (forward, *_) = jobs(spec_of(base, {"cg_offset_x_m": 0.03}))
    a, b = run_job(centred), run_job(forward)
    assert a["status"] == b["status"] == "ok"
    figures = [column for column in METRIC_COLUMNS if column != "wall_s"]
    assert [a[column] for column in figures] != [b[column] for column in figures]  # the trim shows somewhere
