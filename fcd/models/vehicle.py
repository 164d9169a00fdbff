"""Physical parameters of the quadrotor, with the thesis's prototype as the default.

Every value carries its unit in its name and its source in the thesis
(../THESIS-NOTES in the project's shared notes; thesis chapter 3).  Validation
happens at construction: a bad value raises :class:`fcd.errors.ParameterError`
naming the parameter and its allowed range, so nothing downstream ever sees an
impossible vehicle.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal, Mapping

from fcd.errors import ParameterError
from fcd.models.motors import MOTOR_ORDERS, MotorOrder
from fcd.models.thrust import ThrustCurve

__all__ = ["Frame", "VehicleParameters", "load_vehicle", "VECTOR_FIELDS"]

Frame = Literal["+", "X"]

# (name, lower bound exclusive, upper bound inclusive, unit): generous physical limits
# that still catch unit mistakes (grams for kilograms, centimetres for metres).
_LIMITS: dict[str, tuple[float, float, str]] = {
    "mass_kg": (0.0, 100.0, "kg"),
    "gravity_mps2": (0.0, 30.0, "m/s^2"),
    "jxx_kgm2": (0.0, 10.0, "kg m^2"),
    "jyy_kgm2": (0.0, 10.0, "kg m^2"),
    "jzz_kgm2": (0.0, 10.0, "kg m^2"),
    "arm_length_m": (0.0, 5.0, "m"),
    "yaw_torque_constant_m": (0.0, 1.0, "m"),
}
#: The centre-of-gravity offset's components; each |offset| <= this fraction of the arm length L.
CG_OFFSET_FIELDS = ("cg_offset_x_m", "cg_offset_y_m", "cg_offset_z_m")
CG_OFFSET_MAX_ARM_FRACTION = 0.5
#: The per-motor and IMU-mount fields, each a tuple of floats: name -> (length, low, high, unit),
#: bounds inclusive.  Motors are numbered by ``motor_order`` (:mod:`fcd.models.motors`);
#: the IMU offset's bound is the vehicle's arm length L (the IMU sits on the frame), not these.
VECTOR_FIELDS: dict[str, tuple[int, float, float, str]] = {
    "motor_thrust_scale": (4, 0.5, 1.5, ""),
    "motor_time_constant_s": (4, 0.0, 0.2, "s"),
    "imu_offset_m": (3, -math.inf, math.inf, "m"),
    "imu_misalignment_deg": (3, -2.0, 2.0, "deg"),
}
#: Fields a scalar may stand for, broadcast to every motor.
BROADCAST_FIELDS = ("motor_time_constant_s",)
#: Marks fields the controller designs do not depend on (left out of the design cache's key).
NOT_A_DESIGN_INPUT = {"design_input": False}


@dataclass(frozen=True)
class VehicleParameters:
    """The physical parameters of one quadrotor.

    Parameters
    ----------
    mass_kg : float
        Total mass m [kg]; thesis Table 3.3: 1.568.
    gravity_mps2 : float
        Gravity g [m/s^2]; thesis 2.2.1: 9.807.
    jxx_kgm2, jyy_kgm2, jzz_kgm2 : float
        Principal moments of inertia [kg m^2]; thesis Table 3.4 (bifilar
        pendulum, eq. 3.3): 0.0135, 0.0124, 0.0336.
    arm_length_m : float
        Distance L from the geometric centre (the centre of gravity unless
        ``cg_offset_*`` say otherwise) to each motor [m]; thesis 3.1.1: 0.244.
    yaw_torque_constant_m : float
        K_m in tau_Mi = K_m F_Mi (eq. 2.3) [m]; thesis eq. 3.8: 0.021.
    frame : {'+', 'X'}
        Motor geometry: '+' uses eq. 2.7, 'X' eq. 2.12 with L_X = L cos(pi/4).
    motor_order : {'ardupilot', 'thesis'}
        Which motor is M1..M4 and which way each turns: ArduCopter's Quad X / +
        (the default) or the thesis's Fig. 2.1 / 2.2 (:mod:`fcd.models.motors`).
        The mixer and the plant both follow it; the designs do not depend on it.
    thrust : ThrustCurve
        Per-motor thrust curve (eq. 3.5 / 3.6).
    cg_offset_x_m, cg_offset_y_m, cg_offset_z_m : float
        Where the centre of mass sits relative to the geometric centre the motors
        are placed around, body FLU (:mod:`fcd.frames`) [m]; each within
        +-0.5 L; default 0 (the thesis's assumption).  Only the plant uses it:
        each motor's thrust acts at (motor position - offset) from the centre of
        mass, adding the moment -offset x T e_z, i.e. tau_theta += x T and
        tau_phi += y T (:func:`fcd.mixing.input_matrix`).  The z component adds
        nothing to that moment (the thrust is parallel to it), and the plant's
        other forces act at the centre of mass, so in this plant it has no effect;
        it is accepted so that a vehicle can state it.  The controllers are
        designed, and the mixer mixes, for the geometric centre, as an autopilot
        that does not know its vehicle's CG would: the offset is a disturbance.
    motor_thrust_scale : tuple of 4 float
        Each motor's factor on the thrust curve (a worn propeller, a weaker
        motor), 0.5..1.5 [1], M1 first in ``motor_order``'s numbering; default all 1.
    motor_time_constant_s : float or tuple of 4 float
        Each motor's first-order thrust lag, 0 (none, the thesis's assumption)
        .. 0.2 s; about 0.03 s is typical of a 2216-size motor with a 10"
        propeller.  A number is broadcast to the four motors; stored as a tuple.
    imu_offset_m : tuple of 3 float
        Where the IMU (the phone) sits relative to the centre of mass, body FLU
        [m], each component within +-``arm_length_m``; default 0.  Its
        accelerometer then also measures the arm's tangential and centripetal
        acceleration, omega' x r + omega x (omega x r).
    imu_misalignment_deg : tuple of 3 float
        How the IMU's axes are turned from the body's, as right-handed roll,
        pitch and yaw about FLU x, y, z (R = Rz(yaw) Ry(pitch) Rx(roll) takes IMU
        axes to body axes) [deg], each within +-2; default 0.  Gyro and
        accelerometer measure in the turned axes.

    Only the plant and its sensors see the four fields above; the controllers
    are designed for, and the mixer mixes, four equal motors without lag and an
    IMU at the centre of mass, as an autopilot that does not know its vehicle would.

    Examples
    --------
    >>> round(VehicleParameters().hover_thrust_n, 6)
    15.377376
    >>> VehicleParameters(mass_kg=-1.0)
    Traceback (most recent call last):
    ...
    fcd.errors.ParameterError: mass_kg = -1.0 is invalid: allowed 0 < mass_kg <= 100 kg
    """

    mass_kg: float = 1.568
    gravity_mps2: float = 9.807
    jxx_kgm2: float = 0.0135
    jyy_kgm2: float = 0.0124
    jzz_kgm2: float = 0.0336
    arm_length_m: float = 0.244
    yaw_torque_constant_m: float = 0.021
    frame: Frame = "X"
    motor_order: MotorOrder = field(default="ardupilot", metadata=NOT_A_DESIGN_INPUT)
    thrust: ThrustCurve = field(default_factory=ThrustCurve)
    cg_offset_x_m: float = field(default=0.0, metadata=NOT_A_DESIGN_INPUT)
    cg_offset_y_m: float = field(default=0.0, metadata=NOT_A_DESIGN_INPUT)
    cg_offset_z_m: float = field(default=0.0, metadata=NOT_A_DESIGN_INPUT)
    motor_thrust_scale: tuple[float, float, float, float] = field(default=(1.0, 1.0, 1.0, 1.0),
                                                                  metadata=NOT_A_DESIGN_INPUT)
    motor_time_constant_s: tuple[float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0),
                                                                     metadata=NOT_A_DESIGN_INPUT)
    imu_offset_m: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata=NOT_A_DESIGN_INPUT)
    imu_misalignment_deg: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata=NOT_A_DESIGN_INPUT)

    def __post_init__(self) -> None:
        for name, (low, high, unit) in _LIMITS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not low < value <= high:
                raise ParameterError(name, value, f"{low:g} < {name} <= {high:g} {unit}")
        limit_m = CG_OFFSET_MAX_ARM_FRACTION * self.arm_length_m
        for name in CG_OFFSET_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not abs(value) <= limit_m:
                raise ParameterError(name, value, f"|{name}| <= {CG_OFFSET_MAX_ARM_FRACTION:g} arm_length_m"
                                                  f" = {limit_m:g} m")
        for name, (length, low, high, unit) in VECTOR_FIELDS.items():
            object.__setattr__(self, name, self._vector(name, length, low, high, unit))
        if self.frame not in ("+", "X"):
            raise ParameterError("frame", self.frame, "'+' or 'X'")
        if self.motor_order not in MOTOR_ORDERS:
            raise ParameterError("motor_order", self.motor_order, " or ".join(f"'{o}'" for o in MOTOR_ORDERS))
        if not isinstance(self.thrust, ThrustCurve):
            raise ParameterError("thrust", self.thrust, "a ThrustCurve")
        if 4.0 * self.thrust.max_force_n <= self.hover_thrust_n:
            raise ParameterError(
                "thrust", 4.0 * self.thrust.max_force_n,
                f"four motors at command 255 lifting more than m g = {self.hover_thrust_n:.3f} N")

    def _vector(self, name: str, length: int, low: float, high: float, unit: str) -> tuple[float, ...]:
        """Field ``name`` validated (``length`` finite numbers in [low, high]) and made a tuple of floats."""
        value = getattr(self, name)
        if name == "imu_offset_m":
            low, high = -self.arm_length_m, self.arm_length_m
        allowed = f"{length} numbers, each {low:g} <= value <= {high:g}{' ' + unit if unit else ''}"
        if name in BROADCAST_FIELDS:
            allowed = f"a number or {allowed}"
            if not isinstance(value, bool) and isinstance(value, (int, float)):
                value = (value,) * length
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != length:
            raise ParameterError(name, value, allowed)
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not low <= v <= high:
                raise ParameterError(name, value, allowed)
        return tuple(float(v) for v in value)

    @property
    def hover_thrust_n(self) -> float:
        """Equilibrium total thrust m g [N] (eq. 2.43)."""
        return self.mass_kg * self.gravity_mps2

    @property
    def inertia_diag_kgm2(self) -> tuple[float, float, float]:
        """(Jxx, Jyy, Jzz) [kg m^2]."""
        return (self.jxx_kgm2, self.jyy_kgm2, self.jzz_kgm2)

    @property
    def cg_offset_flu_m(self) -> tuple[float, float, float]:
        """The centre of mass relative to the motors' geometric centre, body FLU [m]."""
        return (self.cg_offset_x_m, self.cg_offset_y_m, self.cg_offset_z_m)

    def with_overrides(self, overrides: Mapping[str, Any]) -> "VehicleParameters":
        """Return a copy with some fields replaced, validated like the original.

        ``thrust`` may be given as a mapping of :class:`ThrustCurve` fields.
        An unknown name raises :class:`ParameterError`.
        """
        known = {f.name for f in fields(self)}
        changes: dict[str, Any] = {}
        for name, value in overrides.items():
            if name not in known:
                raise ParameterError(name, value, "one of " + ", ".join(sorted(known)))
            if name == "thrust" and isinstance(value, Mapping):
                thrust_known = {f.name for f in fields(ThrustCurve)}
                for key in value:
                    if key not in thrust_known:
                        raise ParameterError(f"thrust.{key}", value[key], "one of " + ", ".join(sorted(thrust_known)))
                value = replace(self.thrust, **value)
            changes[name] = value
        return replace(self, **changes)


def load_vehicle(path: str) -> VehicleParameters:
    """Read a ``[vehicle]`` table (and optional ``[vehicle.thrust]``) from a TOML file.

    Keys are the field names of :class:`VehicleParameters` and
    :class:`fcd.models.thrust.ThrustCurve`; anything not given keeps the thesis's
    value.  Every problem raises :class:`ParameterError` naming the key, with
    a file that cannot be read, is not UTF-8 (the byte offset is named) or is
    not valid TOML reported as ``vehicle file``.

    Examples
    --------
    A file holding::

        [vehicle]
        mass_kg = 1.7
        frame = "+"
        motor_order = "thesis"  # M1 left, M2 front (the thesis's Fig. 2.1); default ArduCopter's
        cg_offset_x_m = 0.01    # centre of mass 1 cm ahead of the motors' centre
        motor_thrust_scale = [1.0, 1.0, 0.85, 1.0]   # motor 3 gives 15 % less thrust
        motor_time_constant_s = 0.03                 # every motor; or a list of four
        imu_offset_m = [0.05, 0.0, 0.02]             # the phone 5 cm ahead, 2 cm above the CM
        imu_misalignment_deg = [0.5, -1.0, 0.0]

        [vehicle.thrust]
        b_n = 0.0162
    """
    try:
        with open(path, "rb") as handle:
            document = tomllib.load(handle)
    except OSError as exc:
        raise ParameterError("vehicle file", path, f"a readable file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        # tomllib decodes the whole file first; without this a stray Latin-1 byte escapes as a traceback.
        byte = exc.object[exc.start]
        raise ParameterError("vehicle file", path,
                             f"UTF-8 text (byte 0x{byte:02x} at offset {exc.start} is not)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("vehicle file", path, f"valid TOML ({exc})") from None
    unknown = sorted(set(document) - {"vehicle"})
    if unknown:
        raise ParameterError(unknown[0], document[unknown[0]], "only a [vehicle] table")
    table = document.get("vehicle", {})
    if not isinstance(table, dict):  # ``vehicle = 3`` is valid TOML but no table of keys
        raise ParameterError("vehicle", table, "a [vehicle] table")
    for key, value in table.items():
        if key == "thrust":
            if not isinstance(value, dict):
                raise ParameterError("vehicle.thrust", value, "a table of thrust-curve coefficients")
            for sub, number in value.items():
                if isinstance(number, bool) or not isinstance(number, (int, float)):
                    raise ParameterError(f"vehicle.thrust.{sub}", number, "a number")
        elif key in VECTOR_FIELDS:
            continue  # numbers or lists of them, checked by VehicleParameters with their ranges
        elif key != "frame" and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ParameterError(f"vehicle.{key}", value, "a number")
    try:
        return VehicleParameters().with_overrides(table)
    except ParameterError as exc:
        raise ParameterError(f"vehicle.{exc.name}", exc.value, exc.allowed) from None
