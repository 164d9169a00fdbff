"""Reproducible samples of the uncertain parameters, and the paired job list.

The samples depend only on the spec's seed, sampling method and uncertainty, so a
restart draws the same ones.  ``lhs`` is a Latin hypercube
(:class:`scipy.stats.qmc.LatinHypercube`, one stratum per sample in every
dimension); ``random`` is plain uniform sampling (:func:`numpy.random.default_rng`).
The sensor noise profile, when several are given, takes one more dimension of the
same design, cut into equal parts.

The design is paired: sample ``i`` is flown by every (scenario, controller,
design) with the same inputs and the same sensor-noise seed, so controllers can be
compared on identical samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.campaign.spec import CampaignSpec

__all__ = ["Job", "draw_samples", "jobs", "run_id"]


@dataclass(frozen=True)
class Job:
    """One closed-loop run of a campaign: which flight, with which sampled inputs."""

    run_id: str
    sample: int
    scenario: str
    controller: str
    design: str
    #: Sampled parameters (names of :data:`sitl.campaign.spec.UNCERTAIN_PARAMETERS`) and ``noise``.
    inputs: tuple[tuple[str, object], ...]
    #: Seeds the sensor noise; the same for every run of one sample.
    noise_seed: int
    duration_s: float | None = None
    estimator: str | None = None


def run_id(sample: int, scenario: str, controller: str, design: str) -> str:
    """The run's deterministic id.

    Examples
    --------
    >>> run_id(7, "althold-step", "hinf", "tuned")
    's00007-althold-step-hinf-tuned'
    """
    return f"s{sample:05d}-{scenario}-{controller}-{design}"


def draw_samples(spec: CampaignSpec) -> list[dict[str, object]]:
    """One dict of inputs per sample, drawn reproducibly from the spec's seed.

    Examples
    --------
    >>> from sitl.campaign.spec import parse_spec
    >>> spec = parse_spec({"campaign": {"scenarios": ["althold-step"], "controllers": ["lqi"],
    ...                                 "designs": ["tuned"], "samples": 3, "seed": 5},
    ...                    "uncertainty": {"mass_kg": {"low": 1.0, "high": 2.0}}})
    >>> masses = sorted(s["mass_kg"] for s in draw_samples(spec))
    >>> [int(m * 3) - 3 for m in masses]   # one sample in each third: a Latin hypercube
    [0, 1, 2]
    >>> draw_samples(spec) == draw_samples(spec)
    True
    """
    varying = [(name, iv) for name, iv in spec.uncertainty if iv.high > iv.low]
    dims = len(varying) + (1 if len(spec.noise_profiles) > 1 else 0)
    if dims == 0:
        unit = np.zeros((spec.samples, 0))
    elif spec.sampling == "lhs":
        from scipy.stats import qmc

        unit = qmc.LatinHypercube(d=dims, seed=np.random.default_rng(spec.seed)).random(spec.samples)
    else:
        unit = np.random.default_rng(spec.seed).random((spec.samples, dims))
    samples = []
    for i in range(spec.samples):
        inputs: dict[str, object] = {name: iv.low for name, iv in spec.uncertainty}
        for j, (name, iv) in enumerate(varying):
            inputs[name] = float(iv.low + unit[i, j] * (iv.high - iv.low))
        if len(spec.noise_profiles) > 1:
            k = min(int(unit[i, -1] * len(spec.noise_profiles)), len(spec.noise_profiles) - 1)
            inputs["noise"] = spec.noise_profiles[k]
        else:
            inputs["noise"] = spec.noise_profiles[0]
        samples.append(inputs)
    return samples


def jobs(spec: CampaignSpec) -> list[Job]:
    """Every run of the campaign, sample-major, each with its sample's inputs."""
    out = []
    for i, inputs in enumerate(draw_samples(spec)):
        frozen = tuple(sorted(inputs.items()))
        for scenario in spec.scenarios:
            for controller in spec.controllers:
                for design in spec.designs:
                    out.append(Job(run_id(i, scenario, controller, design), i, scenario, controller, design,
                                   frozen, noise_seed=spec.seed * 1_000_003 + i, duration_s=spec.duration_s,
                                   estimator=spec.estimator))
    return out
