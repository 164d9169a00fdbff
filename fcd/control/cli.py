"""``fcd design``: design one controller and print what the design found."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

__all__ = ["add_parser"]


def add_parser(subparsers: argparse._SubParsersAction, help_text: str) -> None:
    """Register ``fcd design``."""
    p = subparsers.add_parser("design", help=help_text,
                              description="Design an LQI or H-infinity controller for one mode.")
    p.add_argument("--mode", required=True, metavar="{stabilize,althold,gnss}", help="the flight mode's model")
    p.add_argument("--controller", required=True, metavar="{lqi,hinf}", help="the controller")
    p.add_argument("--design", default="tuned", metavar="{thesis,tuned}",
                   help="the thesis's weights or ours (default tuned)")
    p.add_argument("--vehicle", metavar="FILE.toml", help="override the thesis's vehicle parameters")
    p.add_argument("--no-cache", action="store_true", help="design afresh and store nothing")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def _summary(design, model) -> dict:
    from fcd.control.design import closed_loop_poles

    poles = closed_loop_poles(design, model)
    return {
        "mode": design.mode,
        "controller": design.controller,
        "order": design.order,
        "inputs": design.d_c.shape[1],
        "outputs": design.d_c.shape[0],
        "sample_time_s": design.sample_time_s,
        "closed_loop_pole_max_abs": float(np.abs(poles).max()),
        "closed_loop_poles": [[float(p.real), float(p.imag)] for p in poles],
        "model_checks": model.report(),
        "report": design.report,
    }


def run(args: argparse.Namespace) -> int:
    """Design and print; exit 2 on a bad name or vehicle file, 1 when the design fails."""
    from fcd.control.design import DesignError
    from fcd.control.designer import design_controller, weights_for
    from fcd.errors import ParameterError
    from fcd.models.reduced import reduced_model
    from fcd.models.vehicle import VehicleParameters, load_vehicle

    try:
        weights_for(args.mode, args.controller, args.design)
        vehicle = load_vehicle(args.vehicle) if args.vehicle else VehicleParameters()
    except ParameterError as exc:
        print(f"fcd design: {exc}", file=sys.stderr)
        return 2
    try:
        design = design_controller(args.mode, args.controller, vehicle, args.design, use_cache=not args.no_cache)
    except DesignError as exc:
        print(f"fcd design: {exc}", file=sys.stderr)
        return 1
    summary = _summary(design, reduced_model(args.mode, vehicle))
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    report = design.report
    print(f"{args.controller} for {args.mode} ({args.design} weights): order {design.order}, "
          f"largest closed-loop pole |z| = {summary['closed_loop_pole_max_abs']:.6f}")
    checks = summary["model_checks"]
    print(f"model: rank C_G {checks['controllability_rank']}, rank O_G {checks['observability_rank']}, "
          f"Gramian min eig {checks['gramian_c_min_eig']:.3g} / {checks['gramian_o_min_eig']:.3g}")
    for key in ("gamma_initial", "gamma_normalized", "full_order", "reduced_order", "thesis_full_order",
                "thesis_reduced_order", "regularization_eps", "integrated_outputs", "feedforward",
                "design_time_s", "cached", "fetch_time_s"):
        if key in report:
            print(f"  {key}: {report[key]}")
    if args.controller == "lqi":
        print("  K_lqr:\n" + np.array2string(np.array(report["gain_lqr"]), precision=4, suppress_small=True))
        print("  K_i:\n" + np.array2string(np.array(report["gain_integral"]), precision=4, suppress_small=True))
    return 0
