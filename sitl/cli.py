"""``fcd sim``: closed-loop scenarios run offline, in lockstep, faster than real time."""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["add_parser"]


def add_parser(subparsers: argparse._SubParsersAction, help_text: str) -> None:
    """Register ``fcd sim``."""
    from sitl.scenarios.flights import SCENARIOS

    p = subparsers.add_parser("sim", help=help_text,
                              description="Run a closed-loop scenario on the built-in plant and print its table.")
    p.add_argument("scenario", metavar="{" + ",".join(SCENARIOS) + "}", help="the scenario")
    p.add_argument("--controller", default="lqi", metavar="{lqi,hinf}", help="the controller (default lqi)")
    p.add_argument("--design", default="tuned", metavar="{thesis,tuned}",
                   help="the thesis's weights or ours (default tuned)")
    p.add_argument("--noise", default="ideal", metavar="{ideal,thesis-phone,gnss-module}",
                   help="sensor noise profile (default ideal)")
    p.add_argument("--estimator", default=None, metavar="{kalman,kalman-imu,kalman-ins,truth}",
                   help="the state estimate; default kalman (the thesis's) for --design thesis, kalman-ins for tuned")
    p.add_argument("--model", default="newton-euler", metavar="{newton-euler,euler-lagrange}",
                   help="plant model (default newton-euler)")
    p.add_argument("--frame", default=None, metavar="{+,X}", help="motor geometry (default: the vehicle's, X)")
    p.add_argument("--vehicle", metavar="FILE.toml", help="override the thesis's vehicle parameters")
    p.add_argument("--seed", type=int, default=0, help="seeds the sensor noise")
    p.add_argument("--plot", metavar="FILE.png", help="write a figure of the responses")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def _refusal(args: argparse.Namespace) -> str | None:
    """One line naming the first unknown name, or None."""
    from fcd.control.design import CONTROLLERS
    from fcd.control.designer import DESIGNS
    from sitl.sensors.noise import PROFILE_NAMES
    from sitl.scenarios.flights import ESTIMATORS, SCENARIOS

    for what, value, valid in (("scenario", args.scenario, tuple(SCENARIOS)),
                               ("controller", args.controller, CONTROLLERS),
                               ("design", args.design, DESIGNS),
                               ("noise profile", args.noise, tuple(PROFILE_NAMES)),
                               ("estimator", args.estimator, ESTIMATORS)):
        if value is not None and value not in valid:
            return f"unknown {what} {value!r}; valid: {', '.join(valid)}"
    return None


def run(args: argparse.Namespace) -> int:
    """Run one scenario; exit 0 if it passed its checks, 1 if not, 2 on bad input."""
    from fcd.control.design import DesignError
    from fcd.errors import ParameterError
    from fcd.models.vehicle import VehicleParameters, load_vehicle
    from sitl.scenarios.flights import SCENARIOS, format_table, plot_result

    refusal = _refusal(args)
    if refusal:
        print(f"fcd sim: {refusal}", file=sys.stderr)
        return 2
    try:
        vehicle = load_vehicle(args.vehicle) if args.vehicle else VehicleParameters()
        vehicle = vehicle.with_overrides({"frame": args.frame}) if args.frame else vehicle
        result = SCENARIOS[args.scenario](vehicle=vehicle, model=args.model, seed=args.seed,
                                          controller=args.controller, design=args.design, noise=args.noise,
                                          estimator=args.estimator)
    except (ParameterError, DesignError) as exc:
        print(f"fcd sim: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result.summary(), indent=2) if args.json else format_table(result))
    if args.plot:
        plot_result(result, args.plot)
        if not args.json:
            print(f"plot written to {args.plot}")
    return 0 if result.passed else 1
