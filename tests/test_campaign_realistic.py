"""The realistic campaign's hardest samples (docs/robustness.md, "The realistic campaign").

The whole campaign is 1200 runs; these are the four of its samples on which a tuned design
lost control (the H-infinity, `thesis-phone` noise: two in gnss-square, two in althold-step),
flown exactly as the campaign flies them (same spec, same draws), so that the campaign's
figures have a test that says where they stand.
"""

from __future__ import annotations

import pytest

from sitl.campaign.runner import run_job
from sitl.campaign.sampling import jobs
from sitl.campaign.spec import SPECS_DIR, load_spec

pytestmark = pytest.mark.scenario

SPEC = SPECS_DIR / "realistic.toml"
HARDEST_SAMPLES = {"gnss-square": (27, 190), "althold-step": (71, 77)}


def _rows(controller: str) -> list[dict]:
    spec = load_spec(SPEC)
    return [run_job(job) for job in jobs(spec)
            if job.sample in HARDEST_SAMPLES.get(job.scenario, ()) and job.controller == controller]


def test_the_lqi_flies_the_hardest_samples_of_the_realistic_campaign():
    rows = _rows("lqi")
    assert len(rows) == 4
    assert [row["status"] for row in rows] == ["ok"] * 4, [row["reason"] for row in rows]


@pytest.mark.xfail(strict=True, reason=(
    "measured: the 99 % target holds (198 of 200 in althold-step and in gnss-square), and these are the "
    "four runs it loses. In gnss-square (samples 27, 190) a thesis-phone barometer jump of about 2.4 m, "
    "while flying the square at 2 m, puts the vehicle into the ground at 2.7 m/s; it then tips over on "
    "the ground. The LQI hits the ground at 2.1 to 2.3 m/s on the same samples and stays upright. In "
    "althold-step (samples 71, 77) two heavy vehicles (1.90 and 2.01 kg) with CG offsets of 2.5 and 2.3 cm "
    "and one motor lagging 47 to 50 ms saturate the motors for 20 to 60 s of the 60 s flight"))
def test_the_hinf_flies_the_hardest_samples_of_the_realistic_campaign():
    rows = _rows("hinf")
    assert len(rows) == 4
    assert [row["status"] for row in rows] == ["ok"] * 4, [row["reason"] for row in rows]
