"""``fcd campaign report`` on a synthetic table: the paired test states which controller is better."""

import csv
import json

import pytest

from fcd.cli import main
from sitl.campaign.report import paired_comparison, rank_biserial
from sitl.campaign.runner import row_columns

pytestmark = pytest.mark.unit


def write_campaign(folder, samples=10):
    folder.mkdir()
    (folder / "campaign.json").write_text(json.dumps({
        "name": "synthetic", "token": "x", "table": "synthetic.csv", "scenarios": ["althold-step"],
        "controllers": ["lqi", "hinf"], "designs": ["tuned"], "samples": samples, "seed": 0, "sampling": "lhs",
        "uncertainty": {"mass_kg": [1.0, 2.0]}, "noise_profiles": ["ideal"], "duration_s": None}))
    columns = row_columns(["mass_kg", "noise"])
    with open(folder / "synthetic.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, columns)
        writer.writeheader()
        for s in range(samples):
            for controller in ("lqi", "hinf"):
                failed = s >= samples - 2   # the two heaviest samples: neither is stable
                writer.writerow({"run_id": f"s{s:05d}-althold-step-{controller}-tuned", "sample": s,
                                 "scenario": "althold-step", "controller": controller, "design": "tuned",
                                 "status": "failed" if failed else "ok", "reason": "diverged" if failed else "",
                                 "in_mass_kg": 1.0 + s / samples, "in_noise": "ideal",
                                 "settling_s": "" if failed else (2.0 + s * 0.1 + (0.5 if controller == "lqi" else 0.0)),
                                 "overshoot_pct": "" if failed else 1.0 + (s % 3),
                                 "saturation_s": 0.0, "settled": "" if failed else "True"})


def test_rank_biserial_is_plus_one_when_every_difference_is_positive():
    assert rank_biserial([0.5, 0.2, 0.1, 0.0]) == 1.0


def test_the_report_states_which_is_better_and_where_neither_is_stable(tmp_path, capsys):
    folder = tmp_path / "c"
    write_campaign(folder)
    assert main(["campaign", "report", str(folder)]) == 0
    text = (folder / "report.md").read_text()
    assert "| althold-step | hinf | tuned | 10 | 80 % | 100 % |" in text
    assert "H-infinity better" in text
    assert "no significant difference" in text      # overshoot is identical on every pair
    assert "neither on 2 (samples 8, 9)" in text
    for figure in ("success_rate.png", "settling_s.png", "overshoot_pct.png"):
        assert (folder / figure).stat().st_size > 0
    rows = list(csv.DictReader(open(folder / "synthetic.csv")))
    c = paired_comparison(rows, "althold-step", "tuned", "settling_s")
    assert c.pairs == 8 and c.rank_biserial == 1.0 and c.p_value < 0.05


def test_a_folder_without_a_campaign_exits_2(tmp_path, capsys):
    assert main(["campaign", "report", str(tmp_path)]) == 2
    assert "no campaign" in capsys.readouterr().err
