"""``fcd compare``: the thesis comparison page, the thesis's numbers next to ours.

It writes where ``--out`` and ``--images`` say (default ``out/``, as the other
commands' results); ``make thesis-comparison`` writes the repository's
``docs/thesis-comparison.md`` and ``docs/img``.

Every scenario is flown with both controllers and both designs on ideal sensors,
and the tuned designs again with the phone's noise; the page is written from
those runs and the thesis's figures (THESIS-NOTES: chapter 4 simulations, chapter 5
flight tests), with one plot per run.
"""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["add_parser", "THESIS_SIMULATION", "THESIS_FLIGHT", "write_comparison"]

#: Chapter 4, simulated on the non-linear plant: (settling_s, overshoot_pct) or recovery_s.
THESIS_SIMULATION = {
    ("stabilize-steps", "lqi"): "settling < 1.5 s, overshoot < 5 %",
    ("stabilize-steps", "hinf"): "settling < 1.1 s, overshoot < 3 %",
    ("althold-step", "lqi"): "settling 11.5 s, overshoot 6 %",
    ("althold-step", "hinf"): "settling 10.7 s, overshoot 4.5 %",
    ("gnss-square", "lqi"): "recovers track < 3.5 s after a gust",
    ("gnss-square", "hinf"): "recovers track < 2.8 s after a gust",
}
#: Chapter 5, flight tests (Tables 5.1-5.3).
THESIS_FLIGHT = {
    ("stabilize-steps", "lqi"): "psi 1.39 s / 10.52 %, theta 1.16 s / 17.39 %, phi 1.12 s / 13.81 %",
    ("stabilize-steps", "hinf"): "psi 1.18 s / 9.84 %, theta 1.03 s / 8.40 %, phi 1.29 s / 5.67 %",
    ("althold-step", "lqi"): "z 5.21 s / 8.71 %",
    ("althold-step", "hinf"): "z 4.49 s / 5.36 %",
    ("gnss-square", "lqi"): "mean position error 0.234 m",
    ("gnss-square", "hinf"): "mean position error 0.177 m",
}
SCENARIO_NAMES = ("stabilize-steps", "althold-step", "gnss-square")


def _ours(result) -> str:
    parts = []
    for name, m in result.steps.items():
        settle = "never" if m.settling_s is None else f"{m.settling_s:.2f} s"
        parts.append(f"{name} {settle} / {m.overshoot_pct:.1f} %")
    if result.position_error_mean_m is not None:
        parts.append(f"mean error {result.position_error_mean_m:.3f} m (vs estimate {result.estimate_error_mean_m:.3f} m)")
    if result.recovery_s is not None:
        parts.append(f"recovery {result.recovery_s:.2f} s")
    elif result.steps == {} or result.name == "gnss-square":
        parts.append("recovery: not within the band before the next gust")
    if not result.passed:
        parts.append(f"**{result.failure}**")
    return "; ".join(parts)


def write_comparison(out_path: str = "out/thesis-comparison.md", image_dir: str = "out/img") -> str:
    """Fly every run, write the page and its plots; return the page's path."""
    from fcd.models.vehicle import VehicleParameters
    from sitl.scenarios.flights import plot_result, run_scenario

    # The thesis's prototype as the thesis numbers its motors: the same physics as ArduCopter's numbering,
    # whose mirrored spins only reorder the mixer's sums, and these pages stay what they were to the bit.
    prototype = VehicleParameters(motor_order="thesis")
    os.makedirs(image_dir, exist_ok=True)
    rows = []
    for name in SCENARIO_NAMES:
        for controller in ("lqi", "hinf"):
            for design, noise in (("thesis", "ideal"), ("tuned", "ideal"), ("tuned", "thesis-phone")):
                result = run_scenario(name, controller, design, noise=noise, vehicle=prototype)
                image = os.path.join(image_dir, f"{name}-{controller}-{design}-{noise}.png")
                plot_result(result, image)
                rows.append((name, controller, design, noise, result, image))
    rel = os.path.relpath(image_dir, os.path.dirname(out_path) or ".")
    lines = [
        "# The thesis's results next to ours",
        "",
        "Regenerate with `make thesis-comparison` (about a minute). Non-linear plant (Newton-Euler), the Kalman",
        "filter in the loop (the thesis's filter for `thesis` designs, the IMU-aided one for `tuned`), X frame with",
        "the thesis's motor numbering (`motor_order = \"thesis\"`, docs/frames.md), seed 0.",
        "Settling is the 2 % settling time; recovery is the time from a disturbance's start until the",
        "deviation from an identical run without it stays inside 5 cm (position) or 0.01 rad (attitude).",
        "Scenario definitions: `sitl/scenarios/library.py`; in stabilize-steps a simulated pilot holds the",
        "height with the throttle (`sitl/scenarios/pilot.py`): Stabilize leaves the thrust to the pilot.",
        "With the phone's noise the true position",
        "wanders with the GNSS error (about 6 m in 60 s, Fig. 4.18): the error against the estimate is",
        "the one the thesis's flight logs could show.",
        "",
        "| scenario | controller | thesis, simulated | thesis, flight test | design | sensors | ours |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, controller, design, noise, result, image in rows:
        lines.append(f"| {name} | {controller} | {THESIS_SIMULATION[(name, controller)]} | "
                     f"{THESIS_FLIGHT[(name, controller)]} | {design} | {noise} | {_ours(result)} |")
    lines += ["", "## Plots", ""]
    for name, controller, design, noise, result, image in rows:
        lines.append(f"### {name}, {controller}, {design}, {noise}")
        lines.append("")
        lines.append(f"![{name} {controller} {design} {noise}]({os.path.join(rel, os.path.basename(image))})")
        lines.append("")
    with open(out_path, "w", encoding="utf-8") as handle:
        handle.write("\n".join(lines))
    return out_path


def add_parser(subparsers: argparse._SubParsersAction, help_text: str) -> None:
    """Register ``fcd compare``."""
    p = subparsers.add_parser("compare", help=help_text,
                              description="Fly every scenario and write the thesis comparison page.")
    p.add_argument("--out", metavar="FILE.md", default="out/thesis-comparison.md",
                   help="the page (default: out/thesis-comparison.md)")
    p.add_argument("--images", metavar="DIR", default="out/img", help="its plots (default: out/img)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Write the page; exit 0."""
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    path = write_comparison(args.out, args.images)
    print(f"wrote {path}", file=sys.stderr)
    return 0
