"""The campaign spec: what to fly, how often, and how uncertain each parameter is.

A spec is a TOML file (read with :mod:`tomllib`)::

    [campaign]
    name = "default"
    scenarios = ["althold-step"]
    controllers = ["lqi", "hinf"]
    designs = ["tuned"]
    samples = 20
    seed = 1
    sampling = "lhs"          # Latin hypercube (scipy.stats.qmc); or "random"
    duration_s = 20.0         # optional: fly only each scenario's first 20 s

    [uncertainty]
    mass_kg = { relative = 0.3 }              # uniform on nominal * (1 +- 0.3)
    motor_time_constant_s = { low = 0.0, high = 0.05 }
    cg_offset_x_m = { low = -0.02, high = 0.02 }   # nominal 0: absolute bounds only
    noise = ["ideal", "thesis-phone"]         # one profile drawn per sample
    motor_thrust_spread = 0.05                # each motor's own thrust scale on 1 +- 0.05
    motor_time_constant_each_s = { low = 0.02, high = 0.04 }   # each motor's own lag
    imu_offset_m = 0.03                       # each lever-arm component on +- 0.03 m
    imu_misalignment_deg = 1.0                # each IMU axis angle on +- 1 deg
    sensor_biases = true                      # the profile's turn-on biases (default)

Every uncertain parameter is uniform on its interval; ``relative`` is a fraction
of the thesis's nominal value (refused for the centre-of-gravity offsets, whose
nominal is zero); a bare number fixes the parameter.  The controller
is always designed for the nominal vehicle; the plant flies the sampled one.
The keys of :data:`PER_PART_PARAMETERS` are drawn differently: independently
for each motor or axis, uniformly, from a generator seeded by the sample's
noise seed (:func:`sitl.campaign.sampling.draw_samples`), not from the design
of the other parameters; ``motor_time_constant_each_s`` and the common
``motor_time_constant_s`` exclude each other.  ``sensor_biases = false`` flies
without the noise profile's turn-on biases (with them, each sample's seed draws
its own).  Every problem raises :class:`SpecError` naming the key.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

__all__ = ["SpecError", "Interval", "CampaignSpec", "UNCERTAIN_PARAMETERS", "PER_PART_PARAMETERS", "NOMINAL",
           "SPECS_DIR", "shipped_specs", "load_spec", "parse_spec"]


class SpecError(ValueError):
    """A campaign spec is invalid; ``key`` names the offending key (``uncertainty.mass_kg``)."""

    def __init__(self, key: str, problem: str) -> None:
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


#: The parameters a spec may make uncertain, with what they mean to the plant.
UNCERTAIN_PARAMETERS: dict[str, str] = {
    "mass_kg": "the plant's mass [kg]",
    "jxx_kgm2": "the plant's inertia about x [kg m^2]",
    "jyy_kgm2": "the plant's inertia about y [kg m^2]",
    "jzz_kgm2": "the plant's inertia about z [kg m^2]",
    "arm_length_m": "the plant's arm length L [m]",
    "yaw_torque_constant_m": "the plant's K_m [m]",
    "thrust_scale": "factor on the plant's thrust curve (eq. 3.5) [1]",
    "motor_time_constant_s": "every motor's first-order lag, 0..0.2 [s] (one value for all four)",
    "gust_scale": "factor on the scenario's gusts and pushes [1]",
    "gust_period_s": "period of the scenario's gusts [s] (scenarios with gusts)",
    "cg_offset_x_m": "the plant's centre of mass ahead of the motors' centre, body x [m]",
    "cg_offset_y_m": "the plant's centre of mass left of the motors' centre, body y [m]",
    "cg_offset_z_m": "the plant's centre of mass above the motors' centre, body z [m] (no effect on thrust moments)",
}
#: Parameters whose nominal is zero and may be negative: given as { low, high } only, in their unit.
SIGNED_PARAMETERS = ("cg_offset_x_m", "cg_offset_y_m", "cg_offset_z_m")
#: Nominal values: the thesis's prototype (fcd.models.vehicle), unit factors, no lag, the
#: gnss-square's 12 s gust period, the centre of mass at the motors' centre.
NOMINAL: dict[str, float] = {
    "mass_kg": 1.568, "jxx_kgm2": 0.0135, "jyy_kgm2": 0.0124, "jzz_kgm2": 0.0336,
    "arm_length_m": 0.244, "yaw_torque_constant_m": 0.021, "thrust_scale": 1.0,
    "motor_time_constant_s": 0.0, "gust_scale": 1.0, "gust_period_s": 12.0,
    "cg_offset_x_m": 0.0, "cg_offset_y_m": 0.0, "cg_offset_z_m": 0.0,
}
SAMPLINGS = ("lhs", "random")
#: Keys drawn per motor or per axis for each sample, with what they mean (ranges: _per_part).
PER_PART_PARAMETERS: dict[str, str] = {
    "motor_thrust_spread": "each motor's thrust scale uniform on 1 +- this fraction, 0..0.5 [1]",
    "motor_time_constant_each_s": "each motor's own lag uniform on { low, high }, 0..0.2 [s]",
    "imu_offset_m": "each component of the IMU's lever arm uniform on +- this, 0..the shortest arm [m]",
    "imu_misalignment_deg": "each IMU axis angle (roll, pitch, yaw) uniform on +- this, 0..2 [deg]",
}


@dataclass(frozen=True)
class Interval:
    """A uniform interval [low, high] (equal ends: a fixed value)."""

    low: float
    high: float


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec (see the module's docstring for the file)."""

    name: str
    scenarios: tuple[str, ...]
    controllers: tuple[str, ...]
    designs: tuple[str, ...]
    samples: int
    seed: int
    sampling: str
    uncertainty: tuple[tuple[str, Interval], ...]
    noise_profiles: tuple[str, ...] = ("ideal",)
    duration_s: float | None = None
    estimator: str | None = None
    #: The :data:`PER_PART_PARAMETERS` given: a bound, or an :class:`Interval` for the lags.
    per_part: tuple[tuple[str, object], ...] = ()
    sensor_biases: bool = True

    @property
    def token(self) -> str:
        """A short hash of everything that decides the runs: a restart must present the same one."""
        fields = asdict(self)
        # Left out at their defaults, so that specs written before them keep their tokens.
        for name, default in (("per_part", ()), ("sensor_biases", True)):
            if fields[name] == default:
                del fields[name]
        text = json.dumps(fields, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    @property
    def total_runs(self) -> int:
        """Samples times scenarios, controllers and designs."""
        return self.samples * len(self.scenarios) * len(self.controllers) * len(self.designs)


def _names(table: dict, key: str, valid: tuple[str, ...]) -> tuple[str, ...]:
    value = table.get(key)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise SpecError(f"campaign.{key}", f"a non-empty list of names from {', '.join(valid)}")
    for v in value:
        if v not in valid:
            raise SpecError(f"campaign.{key}", f"unknown {v!r}; valid: {', '.join(valid)}")
    if len(set(value)) != len(value):
        raise SpecError(f"campaign.{key}", "names repeated")
    return tuple(value)


def _number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def _interval(name: str, value: object) -> Interval:
    key = f"uncertainty.{name}"
    if _number(value):
        return Interval(float(value), float(value))
    if not isinstance(value, dict):
        raise SpecError(key, "a number, { relative = r } or { low = a, high = b }")
    if set(value) == {"relative"}:
        if name in SIGNED_PARAMETERS:
            raise SpecError(key, "relative is a fraction of a nominal of 0: give { low = a, high = b } in metres")
        r = value["relative"]
        if not _number(r) or not 0.0 <= r < 1.0:
            raise SpecError(key, f"relative must be a number in [0, 1), got {r!r}")
        nominal = NOMINAL[name]
        return Interval(nominal * (1.0 - r), nominal * (1.0 + r))
    if set(value) == {"low", "high"}:
        low, high = value["low"], value["high"]
        if not (_number(low) and _number(high)) or low > high:
            raise SpecError(key, f"low <= high, both numbers, got {low!r} and {high!r}")
        if name in SIGNED_PARAMETERS:
            return Interval(float(low), float(high))
        if name == "motor_time_constant_s":
            from fcd.models.vehicle import VECTOR_FIELDS

            high_s = VECTOR_FIELDS["motor_time_constant_s"][2]
            if high > high_s:
                raise SpecError(key, f"high <= {high_s:g} s, got {high!r}")
        if low < 0.0 or (low <= 0.0 and name != "motor_time_constant_s"):
            raise SpecError(key, f"must be positive, got low = {low!r}")
        return Interval(float(low), float(high))
    raise SpecError(key, f"keys must be 'relative' or 'low' and 'high', got {', '.join(sorted(value))}")


def _per_part(name: str, value: object, intervals: dict[str, Interval]) -> object:
    """A :data:`PER_PART_PARAMETERS` value validated: its bound [unit], or the lags' :class:`Interval`."""
    from fcd.models.vehicle import VECTOR_FIELDS

    key = f"uncertainty.{name}"
    if name == "motor_time_constant_each_s":
        if "motor_time_constant_s" in intervals:
            raise SpecError(key, "give either motor_time_constant_s (one lag for all) or this (one per motor)")
        high_s = VECTOR_FIELDS["motor_time_constant_s"][2]
        if not (isinstance(value, dict) and set(value) == {"low", "high"}):
            raise SpecError(key, f"{{ low = a, high = b }} in seconds, 0 <= a <= b <= {high_s:g}")
        low, high = value["low"], value["high"]
        if not (_number(low) and _number(high) and 0.0 <= low <= high <= high_s):
            raise SpecError(key, f"0 <= low <= high <= {high_s:g} s, got {low!r} and {high!r}")
        return Interval(float(low), float(high))
    if name == "motor_thrust_spread":
        scale_high = VECTOR_FIELDS["motor_thrust_scale"][2]
        limit, unit = scale_high - 1.0, " (a fraction of the nominal thrust)"
    elif name == "imu_misalignment_deg":
        limit, unit = VECTOR_FIELDS["imu_misalignment_deg"][2], " deg"
    else:
        arm = intervals.get("arm_length_m", Interval(NOMINAL["arm_length_m"], NOMINAL["arm_length_m"]))
        limit, unit = arm.low, " m (the shortest arm length)"
    if not (_number(value) and 0.0 <= value <= limit):
        raise SpecError(key, f"a number 0 <= value <= {limit:g}{unit}, got {value!r}")
    return float(value)


def _check_cg_offsets(intervals: dict[str, Interval]) -> None:
    """Refuse an offset interval the shortest sampled arm cannot carry (|offset| <= 0.5 L)."""
    from fcd.models.vehicle import CG_OFFSET_MAX_ARM_FRACTION

    arm = intervals.get("arm_length_m", Interval(NOMINAL["arm_length_m"], NOMINAL["arm_length_m"]))
    limit_m = CG_OFFSET_MAX_ARM_FRACTION * arm.low
    for name in SIGNED_PARAMETERS:
        if name in intervals:
            iv = intervals[name]
            if max(abs(iv.low), abs(iv.high)) > limit_m:
                raise SpecError(f"uncertainty.{name}", f"|offset| <= {CG_OFFSET_MAX_ARM_FRACTION:g} x the shortest "
                                f"arm length = {limit_m:.4g} m, got [{iv.low:g}, {iv.high:g}]")


def parse_spec(document: dict) -> CampaignSpec:
    """Validate a parsed TOML document into a :class:`CampaignSpec`.

    Examples
    --------
    >>> spec = parse_spec({"campaign": {"scenarios": ["althold-step"], "controllers": ["lqi", "hinf"],
    ...                                 "designs": ["tuned"], "samples": 4, "seed": 1},
    ...                    "uncertainty": {"mass_kg": {"relative": 0.1}}})
    >>> spec.total_runs, spec.sampling, spec.uncertainty[0][1].high
    (8, 'lhs', 1.7248...)
    >>> parse_spec({"campaign": {"samples": 0}})
    Traceback (most recent call last):
    ...
    sitl.campaign.spec.SpecError: campaign.scenarios: a non-empty list of names from ...
    """
    from fcd.control.design import CONTROLLERS
    from fcd.control.designer import DESIGNS
    from sitl.sensors.noise import PROFILE_NAMES
    from sitl.scenarios.library import SCENARIO_SPECS
    from sitl.scenarios.flights import ESTIMATORS

    unknown = sorted(set(document) - {"campaign", "uncertainty"})
    if unknown:
        raise SpecError(unknown[0], "unknown table; a spec has [campaign] and [uncertainty]")
    campaign = document.get("campaign")
    if not isinstance(campaign, dict):
        raise SpecError("campaign", "a [campaign] table is required")
    allowed = {"name", "scenarios", "controllers", "designs", "samples", "seed", "sampling", "duration_s",
               "estimator"}
    unknown = sorted(set(campaign) - allowed)
    if unknown:
        raise SpecError(f"campaign.{unknown[0]}", "unknown key; known: " + ", ".join(sorted(allowed)))
    scenarios = _names(campaign, "scenarios", tuple(SCENARIO_SPECS))
    controllers = _names(campaign, "controllers", tuple(CONTROLLERS))
    designs = _names(campaign, "designs", tuple(DESIGNS))
    samples = campaign.get("samples")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise SpecError("campaign.samples", f"a whole number >= 1, got {samples!r}")
    seed = campaign.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError("campaign.seed", f"a whole number >= 0, got {seed!r}")
    sampling = campaign.get("sampling", "lhs")
    if sampling not in SAMPLINGS:
        raise SpecError("campaign.sampling", f"'lhs' (Latin hypercube) or 'random', got {sampling!r}")
    name = campaign.get("name", "campaign")
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in "-_" for c in name):
        raise SpecError("campaign.name", f"letters, digits, '-' and '_' (it names the CSV), got {name!r}")
    duration = campaign.get("duration_s")
    if duration is not None and (not _number(duration) or duration <= 0.0):
        raise SpecError("campaign.duration_s", f"a number of seconds > 0, got {duration!r}")
    estimator = campaign.get("estimator")
    if estimator is not None and estimator not in ESTIMATORS:
        raise SpecError("campaign.estimator", f"one of {', '.join(ESTIMATORS)}, got {estimator!r}")

    table = document.get("uncertainty", {})
    if not isinstance(table, dict):
        raise SpecError("uncertainty", "a table of parameters")
    intervals = []
    per_part = []
    sensor_biases = True
    noise: tuple[str, ...] = ("ideal",)
    for key, value in table.items():
        if key == "sensor_biases":
            if not isinstance(value, bool):
                raise SpecError("uncertainty.sensor_biases", f"true or false, got {value!r}")
            sensor_biases = value
            continue
        if key in PER_PART_PARAMETERS:
            per_part.append((key, value))
            continue
        if key == "noise":
            values = [value] if isinstance(value, str) else value
            if not isinstance(values, list) or not values or any(v not in PROFILE_NAMES for v in values):
                raise SpecError("uncertainty.noise",
                                f"a profile name or a list of them from {', '.join(PROFILE_NAMES)}, got {value!r}")
            noise = tuple(values)
            continue
        if key not in UNCERTAIN_PARAMETERS:
            raise SpecError(f"uncertainty.{key}", "unknown parameter; known: "
                            + ", ".join(list(UNCERTAIN_PARAMETERS) + list(PER_PART_PARAMETERS)
                                        + ["noise", "sensor_biases"]))
        intervals.append((key, _interval(key, value)))
    _check_cg_offsets(dict(intervals))
    per_part = [(key, _per_part(key, value, dict(intervals))) for key, value in per_part]
    return CampaignSpec(name=name, scenarios=scenarios, controllers=controllers, designs=designs,
                        samples=samples, seed=seed, sampling=sampling, uncertainty=tuple(intervals),
                        noise_profiles=noise, duration_s=None if duration is None else float(duration),
                        estimator=estimator, per_part=tuple(per_part), sensor_biases=sensor_biases)


#: The campaign specs fcd ships (``fcd campaign NAME`` flies ``NAME.toml`` from here).
SPECS_DIR = Path(__file__).resolve().parent / "specs"


def shipped_specs() -> tuple[str, ...]:
    """The names of the campaign specs fcd ships."""
    return tuple(sorted(path.stem for path in SPECS_DIR.glob("*.toml")))


def load_spec(path: str) -> CampaignSpec:
    """Read and validate a campaign spec: a file, or the name of a shipped one; raises :class:`SpecError`.

    Examples
    --------
    >>> load_spec("realistic").samples
    200
    """
    if not Path(path).exists() and path in shipped_specs():
        path = str(SPECS_DIR / f"{path}.toml")
    try:
        with open(path, "rb") as handle:
            document = tomllib.load(handle)
    except OSError as exc:
        raise SpecError("spec file", f"cannot read {path} ({exc.strerror}); fcd ships "
                        + ", ".join(shipped_specs())) from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError("spec file", f"not valid TOML ({exc})") from None
    return parse_spec(document)
