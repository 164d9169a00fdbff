"""``fcd identify``: the thesis's chapter-3 identification tools on the command line.

- ``fcd identify inertia --mass KG --rope-length M --half-separation M --period S``
  computes one moment of inertia by the bifilar equation (eq. 3.3);
  ``fcd identify inertia --thesis-table`` recomputes Table 3.4 from its inputs.
- ``fcd identify thrust FILE.csv`` fits the forward and inverse thrust quadratics
  (eq. 3.5, 3.6) to a scale test.

``--json`` prints exactly one JSON object on stdout.  Exit status: 0 success,
2 bad arguments or input, with the problem on stderr (one line per bad CSV row).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

from fcd.errors import ParameterError
from fcd.identify.inertia import (
    THESIS_GRAVITY_MPS2,
    THESIS_MASS_KG,
    THESIS_TABLE_3_4,
    bifilar_inertia_kgm2,
)
from fcd.identify.thrust_fit import ThrustCsvError, ThrustFit, ThrustFitError, fit_thrust_csv

__all__ = ["add_parser"]

_INERTIA_PROG = "fcd identify inertia"
_THRUST_PROG = "fcd identify thrust"

# Function argument -> command-line option, so errors name what the user typed.
_INERTIA_OPTIONS = {
    "mass_kg": "--mass",
    "rope_length_m": "--rope-length",
    "half_separation_m": "--half-separation",
    "period_s": "--period",
    "gravity_mps2": "--gravity",
}


def add_parser(subparsers: Any, help_text: str) -> argparse.ArgumentParser:
    """Register ``identify`` and its ``inertia`` and ``thrust`` tools.

    Parameters
    ----------
    subparsers
        The object returned by ``ArgumentParser.add_subparsers`` of the ``fcd`` parser.
    help_text
        The one-line help ``fcd --help`` shows for it (:data:`fcd.cli.COMMANDS`).

    Returns
    -------
    argparse.ArgumentParser
        The ``identify`` parser; each tool sets ``handler`` (Namespace -> exit status).
    """
    parser = subparsers.add_parser(
        "identify", help=help_text,
        description="The thesis's chapter-3 identification tools: bifilar-pendulum "
                    "inertia (eq. 3.3) and the motor thrust curve (eq. 3.5, 3.6).")
    tools = parser.add_subparsers(dest="identify_tool", metavar="TOOL", required=True)

    inertia = tools.add_parser(
        "inertia", help="moment of inertia by the bifilar pendulum (eq. 3.3)",
        description="J = m g T_osc^2 l^2 / (4 pi^2 r), thesis eq. 3.3.  Give the four "
                    "measurements, or --thesis-table to recompute the thesis's Table 3.4.")
    inertia.add_argument("--mass", type=float, metavar="KG", help="vehicle mass m [kg]")
    inertia.add_argument("--rope-length", type=float, metavar="M", help="rope length r [m]")
    inertia.add_argument("--half-separation", type=float, metavar="M",
                         help="half the distance between the ropes, l [m]")
    inertia.add_argument("--period", type=float, metavar="S", help="oscillation period T_osc [s]")
    inertia.add_argument("--gravity", type=float, metavar="G",
                         help=f"gravity g [m/s^2] (default {THESIS_GRAVITY_MPS2})")
    inertia.add_argument("--thesis-table", action="store_true",
                         help="recompute Table 3.4 from its inputs (m = 1.568 kg, g = 9.807)")
    inertia.add_argument("--json", action="store_true", help="print one JSON object")
    inertia.set_defaults(handler=_run_inertia)

    thrust = tools.add_parser(
        "thrust", help="fit the motor thrust curve to a scale test (eq. 3.5, 3.6)",
        description="Fit F(command) and command(F) quadratics to a CSV of "
                    "'command,scale_reading_kg' rows (optional header, '#' comments).")
    thrust.add_argument("file", metavar="FILE.csv", help="the thrust-test CSV")
    thrust.add_argument("--gravity", type=float, default=THESIS_GRAVITY_MPS2, metavar="G",
                        help=f"gravity g for F = m_s g [m/s^2] (default {THESIS_GRAVITY_MPS2})")
    thrust.add_argument("--json", action="store_true", help="print one JSON object")
    thrust.set_defaults(handler=_run_thrust)
    return parser


def _fail(prog: str, message: str) -> int:
    print(f"{prog}: {message}", file=sys.stderr)
    return 2


def _run_inertia(args: argparse.Namespace) -> int:
    measurements = {
        "mass_kg": args.mass,
        "rope_length_m": args.rope_length,
        "half_separation_m": args.half_separation,
        "period_s": args.period,
    }
    if args.thesis_table:
        given = [_INERTIA_OPTIONS[k] for k, v in measurements.items() if v is not None]
        if args.gravity is not None:
            given.append("--gravity")
        if given:
            return _fail(_INERTIA_PROG, f"--thesis-table uses the thesis's own inputs; "
                                        f"drop {', '.join(given)}")
        return _print_thesis_table(args.json)

    missing = [_INERTIA_OPTIONS[k] for k, v in measurements.items() if v is None]
    if missing:
        return _fail(_INERTIA_PROG, f"missing {', '.join(missing)} (or use --thesis-table)")
    gravity_mps2 = THESIS_GRAVITY_MPS2 if args.gravity is None else args.gravity
    try:
        inertia_kgm2 = bifilar_inertia_kgm2(**measurements, gravity_mps2=gravity_mps2)
    except ParameterError as exc:
        option = _INERTIA_OPTIONS.get(exc.name, exc.name)
        return _fail(_INERTIA_PROG, f"{option} {exc.value!r} is invalid: allowed {exc.allowed}")

    if args.json:
        print(json.dumps({"inertia_kgm2": inertia_kgm2, **measurements,
                          "gravity_mps2": gravity_mps2}))
    else:
        print(f"J = {inertia_kgm2:.6f} kg m^2")
    return 0


def _print_thesis_table(as_json: bool) -> int:
    computed = {t.axis: t.inertia_kgm2() for t in THESIS_TABLE_3_4}
    if as_json:
        print(json.dumps({
            "inertia_kgm2": computed,
            "printed_inertia_kgm2": {t.axis: t.printed_inertia_kgm2 for t in THESIS_TABLE_3_4},
            "mass_kg": THESIS_MASS_KG,
            "gravity_mps2": THESIS_GRAVITY_MPS2,
            "trials": [dataclasses.asdict(t) for t in THESIS_TABLE_3_4],
        }))
        return 0
    print(f"Thesis Table 3.4 recomputed by eq. 3.3 (m = {THESIS_MASS_KG} kg, "
          f"g = {THESIS_GRAVITY_MPS2} m/s^2)")
    print(f"{'axis':<5}{'r [m]':>8}{'l [m]':>8}{'T_osc [s]':>11}"
          f"{'J computed':>13}{'J printed':>11}{'difference':>12}  [kg m^2]")
    for t in THESIS_TABLE_3_4:
        j = computed[t.axis]
        print(f"{t.axis:<5}{t.rope_length_m:>8.3f}{t.half_separation_m:>8.3f}{t.period_s:>11.3f}"
              f"{j:>13.6f}{t.printed_inertia_kgm2:>11.4f}{j - t.printed_inertia_kgm2:>+12.1e}")
    return 0


def _run_thrust(args: argparse.Namespace) -> int:
    path = args.file
    try:
        fit = fit_thrust_csv(path, gravity_mps2=args.gravity)
    except OSError as exc:
        return _fail(_THRUST_PROG, f"cannot read {path}: {exc.strerror or exc}")
    except UnicodeDecodeError:
        return _fail(_THRUST_PROG, f"cannot read {path}: not UTF-8 text")
    except ThrustCsvError as exc:
        for problem in exc.problems:
            print(f"{path}:{problem.line_number}: {problem.problem}", file=sys.stderr)
        return 2
    except ParameterError as exc:
        # Only --gravity reaches here: the parser already checked every row.
        return _fail(_THRUST_PROG, f"--gravity {exc.value!r} is invalid: allowed {exc.allowed}")
    except ThrustFitError as exc:
        return _fail(_THRUST_PROG, f"{path}: {exc}")

    if args.json:
        print(json.dumps(_thrust_json(path, fit)))
    else:
        _print_thrust_table(path, fit)
    return 0


def _thrust_json(path: str, fit: ThrustFit) -> dict[str, Any]:
    f, i = fit.forward, fit.inverse
    return {
        "file": path,
        "point_count": fit.point_count,
        "gravity_mps2": fit.gravity_mps2,
        "forward": {"a": f.a, "b": f.b, "c": f.c,
                    "rms_residual_n": f.rms_residual, "max_abs_residual_n": f.max_abs_residual},
        "inverse": {"a": i.a, "b": i.b, "c": i.c,
                    "rms_residual_command": i.rms_residual,
                    "max_abs_residual_command": i.max_abs_residual},
        "thrust_curve": dataclasses.asdict(fit.curve),
    }


def _print_thrust_table(path: str, fit: ThrustFit) -> None:
    print(f"Thrust fit of {path}: {fit.point_count} points, g = {fit.gravity_mps2} m/s^2")
    print(f"{'fit':<22}{'a':>13}{'b':>13}{'c':>13}{'rms residual':>16}{'max |residual|':>18}")
    rows = (("F(command) [N]", fit.forward, "N"), ("command(F [N])", fit.inverse, "cmd"))
    for label, q, unit in rows:
        line = (f"{label:<22}{q.a:>13.5e}{q.b:>13.5e}{q.c:>13.5e}"
                f"{q.rms_residual:>12.4g} {unit:<3}{q.max_abs_residual:>14.4g} {unit}")
        print(line)
