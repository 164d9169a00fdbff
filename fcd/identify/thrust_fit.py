"""Motor thrust curve from a scale test (thesis 3.2.3, eq. 3.4-3.6).

The motor is fixed pointing up on a scale and its 0..255 command is stepped (the
thesis used steps of 10); each scale reading m_s [kg] gives a force F = m_s g
(eq. 3.4).  Like the thesis, two independent least-squares quadratics are fitted to
the same measured points: the forward curve F(command) (eq. 3.5) and the inverse
command(F) (eq. 3.6).  The inverse is a fit in its own right, not the algebraic
root of the forward curve, because that is what the thesis's flight software used.

Every row is fitted, including command-0 rows where the propeller is stopped, as
the thesis did.  If a motor needs a few steps to start, its zero readings pull the
forward constant below 0; :class:`~fcd.models.thrust.ThrustCurve` accepts that (a
dead band: its ``force_n`` gives no pull where the curve is below 0), but the fit
of the spinning range is worse.  Eq. 3.5 read at 0..250 in steps of 10 with zeros
at commands 0, 10 and 20 fits c = -0.109 N, with residuals up to 0.26 N.  A longer
dead band bends the parabola until it no longer rises on 0..255, which
``ThrustCurve`` rejects (it needs dF/dc = 2 a c + b > 0 at c = 0 and 255; with the
same data, zeros up to command 130 fail it).  Either way, drop the dead band's
rows from the file to fit the spinning range only.

CSV format: two comma-separated columns, command and scale reading in kg; an
optional header line (the first data-like line, if none of its fields is a
number); lines starting with ``#`` and blank lines are ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from os import PathLike
from typing import Sequence

import numpy as np

from fcd.errors import ParameterError
from fcd.identify.inertia import THESIS_GRAVITY_MPS2
from fcd.models.thrust import COMMAND_MAX, ThrustCurve

__all__ = [
    "QuadraticFit",
    "RowProblem",
    "ThrustCsvError",
    "ThrustFit",
    "ThrustFitError",
    "ThrustSample",
    "fit_thrust_csv",
    "fit_thrust_curve",
    "parse_thrust_csv",
    "read_thrust_csv",
]

#: A quadratic needs three distinct abscissae to be determined at all.
MIN_DISTINCT_POINTS = 3


@dataclass(frozen=True)
class ThrustSample:
    """One measured row of the thrust test.

    Parameters
    ----------
    line_number : int
        1-based line of the CSV the row came from (0 if not from a file).
    command : float
        Motor command, 0..255.
    scale_reading_kg : float
        Scale reading m_s [kg], >= 0.
    """

    line_number: int
    command: float
    scale_reading_kg: float


@dataclass(frozen=True)
class RowProblem:
    """Why one CSV line was rejected.

    Parameters
    ----------
    line_number : int
        1-based line number in the file.
    problem : str
        Every problem found on that line, joined by ``'; '``.
    """

    line_number: int
    problem: str

    def __str__(self) -> str:
        return f"line {self.line_number}: {self.problem}"


class ThrustCsvError(ValueError):
    """A thrust CSV has malformed rows; :attr:`problems` lists every one of them.

    Parameters
    ----------
    problems : sequence of RowProblem
        One entry per bad line, in file order.
    """

    def __init__(self, problems: Sequence[RowProblem]) -> None:
        self.problems = tuple(problems)
        lines = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(f"{len(self.problems)} malformed row(s) in the thrust CSV:\n{lines}")


class ThrustFitError(ValueError):
    """The measured points cannot produce a usable thrust curve.

    Raised when there are too few distinct points, or when the fitted coefficients
    are rejected by :class:`~fcd.models.thrust.ThrustCurve`; in that case
    :attr:`parameter_error` is its :class:`~fcd.errors.ParameterError` (also the
    ``__cause__``) and :attr:`forward` / :attr:`inverse` hold the rejected fits.
    """

    def __init__(self, message: str, *, parameter_error: ParameterError | None = None,
                 forward: QuadraticFit | None = None,
                 inverse: QuadraticFit | None = None) -> None:
        self.parameter_error = parameter_error
        self.forward = forward
        self.inverse = inverse
        super().__init__(message)


@dataclass(frozen=True)
class QuadraticFit:
    """A least-squares quadratic y = a x^2 + b x + c and how well it fits.

    Residuals are fitted minus measured, in the unit of y: newtons for the forward
    fit F(command), command steps for the inverse fit command(F).

    Parameters
    ----------
    a, b, c : float
        Coefficients, highest power first.
    rms_residual : float
        Root-mean-square residual [unit of y].
    max_abs_residual : float
        Largest absolute residual [unit of y].
    """

    a: float
    b: float
    c: float
    rms_residual: float
    max_abs_residual: float

    def evaluate(self, x: float | np.ndarray) -> float | np.ndarray:
        """The fitted y at x, without any clipping."""
        return (self.a * x + self.b) * x + self.c


@dataclass(frozen=True)
class ThrustFit:
    """Both thrust fits of one test and the :class:`ThrustCurve` built from them.

    Parameters
    ----------
    forward : QuadraticFit
        F(command) [N] (eq. 3.5); residuals in N.
    inverse : QuadraticFit
        command(F) (eq. 3.6), F in N; residuals in command steps.
    point_count : int
        Number of measured points used by both fits.
    gravity_mps2 : float
        Gravity used to turn scale readings into forces (eq. 3.4) [m/s^2].
    curve : ThrustCurve
        ``ThrustCurve(a_n, b_n, c_n, inv_a, inv_b, inv_c)`` from the two fits.
    """

    forward: QuadraticFit
    inverse: QuadraticFit
    point_count: int
    gravity_mps2: float
    curve: ThrustCurve


def _number(text: str, what: str, problems: list[str]) -> float | None:
    try:
        value = float(text)
    except ValueError:
        problems.append(f"{what} {text!r} is not a number")
        return None
    if not math.isfinite(value):
        problems.append(f"{what} {text!r} is not finite")
        return None
    return value


def _is_header(fields: list[str]) -> bool:
    for text in fields:
        try:
            float(text)
        except ValueError:
            continue
        return False
    return True


def parse_thrust_csv(text: str) -> tuple[ThrustSample, ...]:
    """Parse the rows of a thrust-test CSV, checking every line.

    Parameters
    ----------
    text : str
        The file's content: ``command,scale_reading_kg`` rows, optional header,
        ``#`` comment lines and blank lines.

    Returns
    -------
    tuple of ThrustSample
        The rows in file order (possibly empty).

    Raises
    ------
    ThrustCsvError
        If any line is malformed (wrong column count, not a number, NaN or inf,
        command outside 0..255, negative reading); every bad line is reported.

    Examples
    --------
    >>> parse_thrust_csv("command,reading_kg\\n# motor 1\\n10,0.02\\n")
    (ThrustSample(line_number=3, command=10.0, scale_reading_kg=0.02),)
    """
    samples: list[ThrustSample] = []
    bad: list[RowProblem] = []
    header_allowed = True
    for line_number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = [f.strip() for f in stripped.split(",")]
        if header_allowed and _is_header(fields):
            header_allowed = False
            continue
        header_allowed = False
        if len(fields) != 2:
            bad.append(RowProblem(line_number, f"expected 2 columns (command, scale reading kg), "
                                               f"got {len(fields)}"))
            continue
        problems: list[str] = []
        command = _number(fields[0], "command", problems)
        reading_kg = _number(fields[1], "scale reading", problems)
        if command is not None and not 0.0 <= command <= COMMAND_MAX:
            problems.append(f"command {fields[0]} is outside 0..{COMMAND_MAX:.0f}")
        if reading_kg is not None and reading_kg < 0.0:
            problems.append(f"scale reading {fields[1]} kg is negative")
        if problems:
            bad.append(RowProblem(line_number, "; ".join(problems)))
        else:
            samples.append(ThrustSample(line_number, command, reading_kg))
    if bad:
        raise ThrustCsvError(bad)
    return tuple(samples)


def read_thrust_csv(path: str | PathLike[str]) -> tuple[ThrustSample, ...]:
    """Read and parse a thrust-test CSV file (see :func:`parse_thrust_csv`).

    Raises
    ------
    OSError
        If the file cannot be read.
    ThrustCsvError
        If any line is malformed.
    """
    # utf-8-sig: spreadsheets often save CSVs with a byte-order mark.
    with open(path, encoding="utf-8-sig") as handle:
        return parse_thrust_csv(handle.read())


def _fit(x: np.ndarray, y: np.ndarray) -> QuadraticFit:
    a, b, c = np.polyfit(x, y, 2)
    residual = (a * x + b) * x + c - y
    return QuadraticFit(float(a), float(b), float(c),
                        rms_residual=float(np.sqrt(np.mean(residual * residual))),
                        max_abs_residual=float(np.max(np.abs(residual))))


def fit_thrust_curve(
    commands: Sequence[float] | np.ndarray,
    scale_readings_kg: Sequence[float] | np.ndarray,
    gravity_mps2: float = THESIS_GRAVITY_MPS2,
) -> ThrustFit:
    """Fit the forward (eq. 3.5) and inverse (eq. 3.6) thrust quadratics.

    Parameters
    ----------
    commands : array_like
        Motor commands of the measured points, 0..255.
    scale_readings_kg : array_like
        Scale readings m_s at those commands [kg], >= 0.
    gravity_mps2 : float, optional
        Gravity g for F = m_s g (eq. 3.4) [m/s^2]; default the thesis's 9.807.

    Returns
    -------
    ThrustFit
        Both fits, their residuals, and the resulting ``ThrustCurve``.

    Raises
    ------
    fcd.errors.ParameterError
        If the arrays are not 1-D, of equal length, finite and in range, or
        ``gravity_mps2`` is not a finite number > 0.
    ThrustFitError
        If fewer than 3 distinct commands or forces are given, or the fitted
        forward curve does not rise on 0..255 (2 a c + b > 0 at c = 0 and 255),
        so that ``ThrustCurve`` rejects it: a long run of zero readings at the
        lowest commands does that (module docstring).  A negative forward
        constant alone is accepted.  (``ThrustCurve``'s other checks cannot
        fail here: finite data give finite coefficients, and a least-squares
        fit with a constant term has the data's positive mean, so it is
        positive at 255 whenever it rises.)

    Examples
    --------
    >>> c = np.arange(0.0, 251.0, 10.0)
    >>> fit = fit_thrust_curve(c, (5.441e-5 * c**2 + 0.01586 * c + 0.014808) / 9.807)
    >>> round(fit.forward.a, 8), round(fit.forward.b, 5), round(fit.forward.c, 6)
    (5.441e-05, 0.01586, 0.014808)

    A motor stopped at commands 0, 10 and 20 gives a negative constant, accepted;
    one stopped up to 130 gives a curve that falls at 0, refused:

    >>> readings = (5.441e-5 * c**2 + 0.01586 * c + 0.014808) / 9.807
    >>> fit = fit_thrust_curve(c, np.where(c <= 20.0, 0.0, readings))
    >>> round(fit.forward.c, 3), fit.curve.force_n(5.0)
    (-0.109, 0.0)
    >>> fit_thrust_curve(c, np.where(c <= 130.0, 0.0, readings))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fcd.identify.thrust_fit.ThrustFitError: the fitted coefficients do not make a valid thrust curve: thrust.a_n/b_n = (0.000159..., -0.00607...) is invalid: allowed a thrust curve increasing on 0..255 (2 a c + b > 0 at c = 0 and 255) (if the propeller is stopped at the lowest commands, drop those rows)
    """
    if (isinstance(gravity_mps2, bool) or not isinstance(gravity_mps2, (int, float))
            or not math.isfinite(gravity_mps2) or gravity_mps2 <= 0.0):
        raise ParameterError("gravity_mps2", gravity_mps2, "a finite number > 0")
    command = np.asarray(commands, dtype=float)
    reading_kg = np.asarray(scale_readings_kg, dtype=float)
    # Name the array that is wrong: commands by its own shape, the readings against it.
    if command.ndim != 1:
        raise ParameterError("commands", command.shape, "a 1-D array")
    if reading_kg.shape != command.shape:
        raise ParameterError("scale_readings_kg", reading_kg.shape,
                             f"a 1-D array of the same length as commands {command.shape}")
    # Name the first offending value, not the whole array.
    bad_command = ~(np.isfinite(command) & (command >= 0.0) & (command <= COMMAND_MAX))
    if bad_command.any():
        raise ParameterError("commands", float(command[bad_command][0]),
                             f"finite values in 0..{COMMAND_MAX:.0f}")
    bad_reading = ~(np.isfinite(reading_kg) & (reading_kg >= 0.0))
    if bad_reading.any():
        raise ParameterError("scale_readings_kg", float(reading_kg[bad_reading][0]),
                             "finite values >= 0 kg")
    force_n = reading_kg * float(gravity_mps2)

    for name, values in (("commands", command), ("forces", force_n)):
        distinct = np.unique(values).size
        if distinct < MIN_DISTINCT_POINTS:
            raise ThrustFitError(f"a quadratic fit needs at least {MIN_DISTINCT_POINTS} distinct "
                                 f"{name}, got {distinct} (from {command.size} point(s))")

    forward = _fit(command, force_n)
    inverse = _fit(force_n, command)
    try:
        curve = ThrustCurve(a_n=forward.a, b_n=forward.b, c_n=forward.c,
                            inv_a=inverse.a, inv_b=inverse.b, inv_c=inverse.c)
    except ParameterError as exc:
        raise ThrustFitError(
            f"the fitted coefficients do not make a valid thrust curve: {exc} (if the propeller "
            "is stopped at the lowest commands, drop those rows)",
            parameter_error=exc, forward=forward, inverse=inverse) from exc
    return ThrustFit(forward, inverse, int(command.size), float(gravity_mps2), curve)


def fit_thrust_csv(path: str | PathLike[str],
                   gravity_mps2: float = THESIS_GRAVITY_MPS2) -> ThrustFit:
    """Read a thrust-test CSV and fit it: :func:`read_thrust_csv` then :func:`fit_thrust_curve`."""
    samples = read_thrust_csv(path)
    return fit_thrust_curve([s.command for s in samples],
                            [s.scale_reading_kg for s in samples], gravity_mps2)
