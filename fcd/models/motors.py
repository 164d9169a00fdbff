"""The motor table: where each numbered motor sits, which way it turns, its test letter.

The one statement of the motor numbering.  Motor ``Mn`` is the mixer's column
``n - 1`` (:func:`fcd.mixing.input_matrix`), the ESC gateway's output ``n``
(``pulse_us[n - 1]`` of the MOTOR frame, ``protocols/esc_gateway.md``),
``servo{n}_raw`` of SERVO_OUTPUT_RAW, control ``3 + n`` of the flight log's
ACTUATOR_CONTROL_TARGET, entry ``n - 1`` of the per-motor vehicle parameters
(``motor_thrust_scale``, ``motor_time_constant_s``) and of the campaign keys
``motor_{n}_*``; the SITL plant places and turns its motors by the same table.

Two numberings (:data:`MOTOR_ORDERS`):

``ardupilot`` (the default)
    ArduCopter's ``AP_MotorsMatrix::setup_quad_matrix`` and its "Connect ESCs
    and motors" page.  Quad X: M1 front-right CCW, M2 rear-left CCW, M3
    front-left CW, M4 rear-right CW.  Quad +: M1 right CCW, M2 left CCW,
    M3 front CW, M4 rear CW.  A frame wired and propped as ArduPilot's
    documentation shows flies.
``thesis``
    The thesis's Fig. 2.1 / 2.2 with its input matrices (eq. 2.7, 2.12).
    X: M1 front-left, M2 front-right, M3 rear-right, M4 rear-left; '+': M1 left,
    M2 front, M3 right, M4 rear; M2 and M4 turn clockwise (their reaction torque
    is +tau_psi, eq. 2.4), M1 and M3 counter-clockwise: the mirror of ArduPilot's.

Spin directions are seen from above.  A propeller turning clockwise pushes the
frame counter-clockwise: +K_m F on tau_psi (psi counter-clockwise about z up,
:mod:`fcd.frames`), and ArduPilot's yaw factor -1.  The test letters are
ArduPilot's motor-test sequence (MAV_CMD_DO_MOTOR_TEST param1 = 1 for A): clockwise
round the frame from the front motor ('+') or the front-right one (X), the same
positions whatever the numbering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

__all__ = ["MotorOrder", "MOTOR_ORDERS", "Motor", "motor_table", "motor_for_test", "arm_projection_m"]

MotorOrder = Literal["ardupilot", "thesis"]
#: The numberings, in the order of the ``MOT_ORDER`` parameter's values.
MOTOR_ORDERS: tuple[MotorOrder, ...] = ("ardupilot", "thesis")

_POSITION_NAMES = {(1, 0): "front", (-1, 0): "rear", (0, 1): "left", (0, -1): "right",
                   (1, 1): "front-left", (1, -1): "front-right", (-1, 1): "rear-left", (-1, -1): "rear-right"}


@dataclass(frozen=True)
class Motor:
    """One motor of a frame.

    Attributes
    ----------
    number : int
        1..4: ``Mn``, the output it is wired to.
    forward, left : int
        -1, 0 or 1: its position along body x (forward) and y (left) in units of
        :func:`arm_projection_m`.
    spin : {'CW', 'CCW'}
        Its propeller's direction, seen from above.
    test_letter : str
        'A'..'D': its place in ArduPilot's motor-test sequence.
    """

    number: int
    forward: int
    left: int
    spin: Literal["CW", "CCW"]
    test_letter: str

    @property
    def position(self) -> str:
        """Where it sits: 'front', 'front-right', 'right', ... ."""
        return _POSITION_NAMES[(self.forward, self.left)]

    @property
    def test_sequence(self) -> int:
        """Its motor-test sequence number, 1 for 'A'."""
        return ord(self.test_letter) - ord("A") + 1

    @property
    def bearing_deg(self) -> float:
        """Its direction from the centre, clockwise from the nose [deg], as ArduPilot's ``add_motor`` angle."""
        return math.degrees(math.atan2(-self.left, self.forward))

    @property
    def yaw_sign(self) -> float:
        """+1 when its reaction torque is +tau_psi (a clockwise propeller), -1 otherwise."""
        return 1.0 if self.spin == "CW" else -1.0


def _frame(*rows: tuple[int, int, str, str]) -> tuple[Motor, ...]:
    return tuple(Motor(n, forward, left, spin, letter) for n, (forward, left, spin, letter) in enumerate(rows, 1))


_TABLES: dict[tuple[MotorOrder, str], tuple[Motor, ...]] = {
    ("ardupilot", "X"): _frame((1, -1, "CCW", "A"), (-1, 1, "CCW", "C"), (1, 1, "CW", "D"), (-1, -1, "CW", "B")),
    ("ardupilot", "+"): _frame((0, -1, "CCW", "B"), (0, 1, "CCW", "D"), (1, 0, "CW", "A"), (-1, 0, "CW", "C")),
    ("thesis", "X"): _frame((1, 1, "CCW", "D"), (1, -1, "CW", "A"), (-1, -1, "CCW", "B"), (-1, 1, "CW", "C")),
    ("thesis", "+"): _frame((0, 1, "CCW", "D"), (1, 0, "CW", "A"), (0, -1, "CCW", "B"), (-1, 0, "CW", "C")),
}


def motor_table(frame: str, order: str = "ardupilot") -> tuple[Motor, ...]:
    """The four motors of ``frame`` in ``order``'s numbering, M1 first.

    Parameters
    ----------
    frame : {'+', 'X'}
    order : {'ardupilot', 'thesis'}

    Returns
    -------
    tuple of Motor

    Examples
    --------
    >>> [(m.number, m.position, m.spin, m.test_letter) for m in motor_table("X")][:2]
    [(1, 'front-right', 'CCW', 'A'), (2, 'rear-left', 'CCW', 'C')]
    >>> motor_table("X", "thesis")[0].position
    'front-left'
    """
    if frame not in ("+", "X"):
        raise ValueError(f"frame must be '+' or 'X', not {frame!r}")
    if order not in MOTOR_ORDERS:
        raise ValueError(f"motor order must be one of {', '.join(MOTOR_ORDERS)}, not {order!r}")
    return _TABLES[(order, frame)]


def motor_for_test(frame: str, order: str, sequence: int) -> Motor:
    """The motor ArduPilot's test sequence number ``sequence`` (1 = 'A') names.

    Examples
    --------
    >>> [motor_for_test("X", "ardupilot", s).number for s in (1, 2, 3, 4)]
    [1, 4, 2, 3]
    """
    for motor in motor_table(frame, order):
        if motor.test_sequence == sequence:
            return motor
    raise ValueError(f"test sequence {sequence} is not 1..4")


def arm_projection_m(frame: str, arm_length_m: float) -> float:
    """The distance [m] along body x or y of a motor with ``forward`` or ``left`` = 1.

    L for '+'; L_X = L cos(pi/4) for X (eq. 2.12).
    """
    return arm_length_m if frame == "+" else arm_length_m * math.cos(math.pi / 4.0)
