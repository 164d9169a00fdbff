"""The realistic campaign's hardest samples (docs/robustness.md, "The realistic campaign").

The whole campaign is 1200 runs; these are the three of its samples on which a tuned design
lost control (gnss-square, H-infinity, thesis-phone noise), flown exactly as the campaign
flies them (same spec, same draws), so that the 99 % target has a test that says where it stands.
"""

from __future__ import annotations


import pytest

from sitl.campaign.runner import run_job
from sitl.campaign.sampling import jobs
from sitl.campaign.spec import SPECS_DIR, load_spec

SPEC = SPECS_DIR / "realistic.toml"
HARDEST_SAMPLES = (27, 109, 190)


def _rows(controller: str) -> list[dict]:
    spec = load_spec(SPEC)
    return [run_job(job) for job in jobs(spec)
            if job.sample in HARDEST_SAMPLES and job.scenario == "gnss-square" and job.controller == controller]


def test_the_lqi_flies_the_hardest_samples_of_the_realistic_campaign():
    rows = _rows("lqi")
    assert len(rows) == len(HARDEST_SAMPLES)
    assert [row["status"] for row in rows] == ["ok"] * len(HARDEST_SAMPLES), [row["reason"] for row in rows]


@pytest.mark.xfail(strict=True, reason=(
    "measured: 197 of 200 gnss-square runs in control (98.5 %, target 99 %); these three lighter vehicles "
    "(1.35 to 1.58 kg) with thesis-phone GNSS saturate the motors for up to 40 s of the 60 s flight and tilt "
    "beyond 1 rad"))
def test_the_hinf_flies_the_hardest_samples_of_the_realistic_campaign():
    rows = _rows("hinf")
    assert len(rows) == len(HARDEST_SAMPLES)
    assert [row["status"] for row in rows] == ["ok"] * len(HARDEST_SAMPLES), [row["reason"] for row in rows]
