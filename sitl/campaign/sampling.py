"""Reproducible samples of the uncertain parameters, and the paired job list.

The samples depend only on the spec's seed, sampling method and uncertainty, so a
restart draws the same ones.  ``lhs`` is a Latin hypercube
(:class:`scipy.stats.qmc.LatinHypercube`, one stratum per sample in every
dimension); ``random`` is plain uniform sampling (:func:`numpy.random.default_rng`).
The sensor noise profile, when several are given, takes one more dimension of the
same design, cut into equal parts.

Per-motor and per-axis parts (:data:`sitl.campaign.spec.PER_PART_PARAMETERS`:
each motor's thrust scale and lag, the IMU's lever arm and misalignment) are
drawn for each sample from a generator seeded by the sample's noise seed
(:func:`sample_seed`), uniformly and independently per part, always all of them
in the order of :data:`PER_PART_INPUTS` so that one key does not move another's
draws; they land in the inputs as :data:`PER_PART_INPUTS` names.

The design is paired: sample ``i`` is flown by every (scenario, controller,
design) with the same inputs and the same sensor-noise seed, so controllers can be
compared on identical samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.campaign.spec import CampaignSpec

__all__ = ["Job", "PER_PART_INPUTS", "draw_samples", "jobs", "run_id", "sample_seed"]

#: The vehicle fields the per-part keys set, and the inputs (CSV ``in_`` columns) holding their parts.
PER_PART_INPUTS: dict[str, tuple[str, ...]] = {
    "motor_thrust_scale": tuple(f"motor_{i}_thrust_scale" for i in range(1, 5)),
    "motor_time_constant_s": tuple(f"motor_{i}_time_constant_s" for i in range(1, 5)),
    "imu_offset_m": ("imu_offset_x_m", "imu_offset_y_m", "imu_offset_z_m"),
    "imu_misalignment_deg": ("imu_misalignment_roll_deg", "imu_misalignment_pitch_deg", "imu_misalignment_yaw_deg"),
}
#: Which vehicle field each per-part spec key draws.
_PART_OF_KEY = {"motor_thrust_spread": "motor_thrust_scale", "motor_time_constant_each_s": "motor_time_constant_s",
                "imu_offset_m": "imu_offset_m", "imu_misalignment_deg": "imu_misalignment_deg"}
#: Tells the per-part generator's seed from the sensor noise's, which uses the same sample seed.
_PER_PART_STREAM = 0x70617274


@dataclass(frozen=True)
class Job:
    """One closed-loop run of a campaign: which flight, with which sampled inputs."""

    run_id: str
    sample: int
    scenario: str
    controller: str
    design: str
    #: Sampled parameters (names of :data:`sitl.campaign.spec.UNCERTAIN_PARAMETERS` and
    #: :data:`PER_PART_INPUTS`), ``noise``, and ``sensor_biases`` when false.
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


def sample_seed(spec: CampaignSpec, sample: int) -> int:
    """The seed of sample ``sample``: its sensor noise, and its per-part draws.

    Examples
    --------
    >>> from sitl.campaign.spec import parse_spec
    >>> sample_seed(parse_spec({"campaign": {"scenarios": ["althold-step"], "controllers": ["lqi"],
    ...                                      "designs": ["tuned"], "samples": 3, "seed": 2}}), 1)
    2000007
    """
    return spec.seed * 1_000_003 + sample


def _per_part_inputs(spec: CampaignSpec, sample: int) -> dict[str, float]:
    """The per-part inputs of one sample (:data:`PER_PART_INPUTS` names), drawn from its seed."""
    rng = np.random.default_rng([sample_seed(spec, sample), _PER_PART_STREAM])
    unit = {field: rng.random(len(names)).tolist() for field, names in PER_PART_INPUTS.items()}
    out: dict[str, float] = {}
    for key, value in spec.per_part:
        field = _PART_OF_KEY[key]
        if key == "motor_time_constant_each_s":
            parts = [value.low + u * (value.high - value.low) for u in unit[field]]
        elif key == "motor_thrust_spread":
            parts = [1.0 + value * (2.0 * u - 1.0) for u in unit[field]]
        else:
            parts = [value * (2.0 * u - 1.0) for u in unit[field]]
        out.update(zip(PER_PART_INPUTS[field], parts))
    return out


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
        inputs.update(_per_part_inputs(spec, i))
        if not spec.sensor_biases:
            inputs["sensor_biases"] = False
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
                                   frozen, noise_seed=sample_seed(spec, i), duration_s=spec.duration_s,
                                   estimator=spec.estimator))
    return out
