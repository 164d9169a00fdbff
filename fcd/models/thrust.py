"""Motor thrust curve: thrust force as a function of the 0..255 motor command.

The thesis measured one EMAX MT2216II with a 10" propeller on a scale (3.2.3) and
fitted two independent quadratics: the forward curve (eq. 3.5) and its inverse
(eq. 3.6).  Both are kept because the thesis's flight software used eq. 3.6 to turn
a force into a command; the exact root of eq. 3.5 is offered beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


from fcd.errors import ParameterError
from fcd.kernels import kernel

__all__ = ["COMMAND_MAX", "ThrustCurve", "command_from_fit", "command_from_root"]

#: Largest motor command (8-bit PWM duty of the thesis's gateway, 3.1.4).
COMMAND_MAX = 255.0


@kernel("f8(f8, f8, f8, f8, f8)")
def command_from_fit(force_n, inv_a, inv_b, inv_c, max_force_n):
    """Eq. 3.6 clipped to 0..255; 0 for no force, 255 past the curve's maximum."""
    if force_n <= 0.0:
        return 0.0
    if force_n >= max_force_n:
        return COMMAND_MAX  # past the data the fitted parabola turns back down
    c = (inv_a * force_n + inv_b) * force_n + inv_c
    return min(max(c, 0.0), COMMAND_MAX)


@kernel("f8(f8, f8, f8, f8, f8)")
def command_from_root(force_n, a, b, c, max_force_n):
    """The exact root of eq. 3.5 in 0..255."""
    if force_n <= max(c, 0.0):
        return 0.0
    if force_n >= max_force_n:
        return COMMAND_MAX
    if a == 0.0:
        return (force_n - c) / b
    disc = b * b - 4.0 * a * (c - force_n)
    # Stable form of the positive root (avoids cancellation when a is small).
    return 2.0 * (force_n - c) / (b + math.sqrt(disc))


def _finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(name, value, "a finite number")


@dataclass(frozen=True)
class ThrustCurve:
    """Quadratic thrust curve of one motor and its fitted inverse.

    Parameters
    ----------
    a_n : float
        Quadratic coefficient of eq. 3.5 [N per command^2]; thesis 5.441e-5.
    b_n : float
        Linear coefficient of eq. 3.5 [N per command]; thesis 0.01586.
    c_n : float
        Constant of eq. 3.5 [N]; thesis 0.014808.
    inv_a : float
        Quadratic coefficient of eq. 3.6 [command per N^2]; thesis -1.983.
    inv_b : float
        Linear coefficient of eq. 3.6 [command per N]; thesis 47.84.
    inv_c : float
        Constant of eq. 3.6 [command]; thesis 3.835.

    Notes
    -----
    A command of 0 (or below) means the ESC sits at its minimum pulse and the
    propeller is stopped, so the force is exactly 0 there; the fitted constant
    ``c_n`` applies only to a spinning motor.

    Examples
    --------
    >>> curve = ThrustCurve()
    >>> round(curve.force_n(158.0), 3)
    3.879
    >>> round(curve.command_exact(curve.force_n(158.0)), 6)
    158.0
    """

    a_n: float = 5.441e-5
    b_n: float = 0.01586
    c_n: float = 0.014808
    inv_a: float = -1.983
    inv_b: float = 47.84
    inv_c: float = 3.835

    def __post_init__(self) -> None:
        for name in ("a_n", "b_n", "c_n", "inv_a", "inv_b", "inv_c"):
            _finite(f"thrust.{name}", getattr(self, name))
        # Monotonic on 0..255: dF/dc = 2 a c + b > 0 at both ends suffices for a quadratic.
        for command in (0.0, COMMAND_MAX):
            if 2.0 * self.a_n * command + self.b_n <= 0.0:
                raise ParameterError(
                    "thrust.a_n/b_n", (self.a_n, self.b_n),
                    "a thrust curve increasing on 0..255 (2 a c + b > 0 at c = 0 and 255)")
        if self.force_n(COMMAND_MAX) <= 0.0:
            raise ParameterError("thrust", self.force_n(COMMAND_MAX), "a positive thrust at command 255")

    @property
    def max_force_n(self) -> float:
        """Thrust at command 255 [N]."""
        return self.force_n(COMMAND_MAX)

    def force_n(self, command: float) -> float:
        """Thrust [N] for a command in 0..255 (eq. 3.5), saturated at both ends."""
        if command <= 0.0:
            return 0.0
        c = min(command, COMMAND_MAX)
        # A fitted constant slightly below zero (a dead band at the lowest commands) gives no pull.
        return max((self.a_n * c + self.b_n) * c + self.c_n, 0.0)

    def command_fit(self, force_n: float) -> float:
        """Command for a force by the thesis's fitted inverse (eq. 3.6), clipped to 0..255."""
        return float(command_from_fit(float(force_n), self.inv_a, self.inv_b, self.inv_c, self.max_force_n))

    def command_exact(self, force_n: float) -> float:
        """Command for a force as the exact root of eq. 3.5, clipped to 0..255."""
        return float(command_from_root(float(force_n), self.a_n, self.b_n, self.c_n, self.max_force_n))
