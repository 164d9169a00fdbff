"""The hover thrust, learned in flight (ArduCopter's MOT_THST_HOVER with MOT_HOVER_LEARN).

The designs linearize about u_bar = [m g, 0, 0, 0] of the configured vehicle
(eq. 2.43).  A vehicle that is heavier or lighter than configured, or whose
motors give less than the thrust curve says, hovers at another thrust: the
integral action of the altitude loops trims the difference, Stabilize's throttle
stick, whose centre is hover, cannot, and the land detector, which judges the
thrust against hover, is misled by it.  :class:`HoverThrustLearner` estimates
the true hover thrust from the vertical force balance, as PX4's hover thrust
estimator does: the vertical thrust T cos(theta) cos(phi) that the mixer
achieved accelerates the vehicle by a_z = (T_v / T_hover - 1) g, so
T_hover = T_v g / (g + a_z), whatever the vehicle is doing vertically (a
heavier vehicle that climbs slower than asked, or sags below its altitude, is
learned all the same):

* it learns only in flight (not landed), in a mode whose thrust the controller
  sets (not Stabilize's stick: ArduCopter does not learn from a manual throttle
  either), not while the reference descends faster than
  :data:`LEARN_MAX_DESCENT_MPS` (a descent to land, where the ground may stop
  the vehicle while the thrust is cut: a force the balance does not know), and
  with the tilt within :data:`LEARN_MAX_TILT_RAD`;
* a_z is the climb rate estimate's change; T_v and a_z are low-passed with the
  time constant :data:`LEARN_TIME_CONSTANT_S` (ArduCopter's is 10 s; ours is
  shorter because the faster the learned value replaces the altitude loop's
  trim, the sooner Stabilize and the land detector are right), which averages
  the difference's noise down;
* the estimate stays within :data:`LEARN_BOUNDS` of the configured m g, so a
  vehicle held down by hand or a stuck motor cannot teach it nonsense.

``MOT_THST_HOVER`` holds the learned value as a fraction of the vehicle's full
thrust (four motors at the thrust curve's maximum), as ArduCopter's does; 0
means "not learned": the configured m g.  With ``MOT_HOVER_LEARN`` = 2 the core
writes the learned value back at disarm, and the parameter store persists it;
with 1 it learns for the flight only; with 0 it uses ``MOT_THST_HOVER`` as it is.
"""

from __future__ import annotations

import math

from fcd.params.registry import ParameterSet, declare

__all__ = ["HoverThrustLearner", "LEARN_TIME_CONSTANT_S", "LEARN_MAX_DESCENT_MPS", "LEARN_MAX_TILT_RAD",
           "LEARN_BOUNDS"]

declare("MOT_THST_HOVER", float, 0.0, "", 0.0, 0.9,
        "Hover thrust as a fraction of full thrust, learned in flight; 0: the configured vehicle's m g.")
declare("MOT_HOVER_LEARN", int, 2, "", 0, 2,
        "Hover thrust learning: 0 off, 1 learn for the flight, 2 learn and save at disarm.",
        values={0: "Off", 1: "Learn", 2: "Learn and save"})

#: The low-pass time constant of the learned hover thrust [s].
LEARN_TIME_CONSTANT_S = 3.0
#: Learning pauses while the reference descends faster than this [m/s] ...
LEARN_MAX_DESCENT_MPS = 0.3
#: ... or the vehicle tilts further than this [rad] (5 deg, as ArduCopter's).
LEARN_MAX_TILT_RAD = math.radians(5.0)
#: The learned hover thrust stays within these fractions of the configured m g.
LEARN_BOUNDS = (0.5, 2.0)


class HoverThrustLearner:
    """The hover thrust [N] a vehicle needs, learned in flight (module docstring).

    Parameters
    ----------
    model_hover_thrust_n : float
        m g of the configured vehicle [N] (> 0).
    full_thrust_n : float
        All motors at the thrust curve's maximum [N] (> model_hover_thrust_n).

    Examples
    --------
    >>> learner = HoverThrustLearner(10.0, 40.0)
    >>> learner.start(stored_fraction=0.0, learn=2)
    >>> for _ in range(3000):   # 30 s holding height at 12 N
    ...     thrust_n = learner.update(0.01, 12.0, 0.0, 0.0, 0.0, 0.0, learning=True)
    >>> round(thrust_n, 3), round(learner.fraction, 3)
    (12.0, 0.3)
    """

    def __init__(self, model_hover_thrust_n: float, full_thrust_n: float, gravity_mps2: float = 9.807) -> None:
        if not (0.0 < model_hover_thrust_n < full_thrust_n and math.isfinite(full_thrust_n)):
            raise ValueError(f"hover thrust {model_hover_thrust_n!r} N must be > 0 and below the full "
                             f"thrust {full_thrust_n!r} N")
        self.model_hover_thrust_n = model_hover_thrust_n
        self.full_thrust_n = full_thrust_n
        self.gravity_mps2 = gravity_mps2
        self.thrust_n = model_hover_thrust_n
        self.learn = 0  # MOT_HOVER_LEARN of this flight
        self.learned_s = 0.0  # time spent learning since start() [s]
        self._vertical_n = model_hover_thrust_n  # low-passed T_v [N]
        self._accel_mps2 = 0.0  # low-passed a_z [m/s^2]
        self._climb_mps: float | None = None  # the previous period's climb rate, None after a pause

    @property
    def fraction(self) -> float:
        """The hover thrust as a fraction of the full thrust (MOT_THST_HOVER's unit)."""
        return self.thrust_n / self.full_thrust_n

    def start(self, stored_fraction: float, learn: int) -> None:
        """Begin a flight from ``MOT_THST_HOVER`` (or m g where it is 0), within :data:`LEARN_BOUNDS`.

        ``learn`` is ``MOT_HOVER_LEARN`` (0 off, 1 for the flight, 2 and save), held for the flight.
        """
        self.thrust_n = self._bounded(stored_fraction * self.full_thrust_n if stored_fraction > 0
                                      else self.model_hover_thrust_n)
        self.learn = learn
        self.learned_s = 0.0
        self._vertical_n, self._accel_mps2, self._climb_mps = self.thrust_n, 0.0, None

    def start_from(self, params: ParameterSet) -> None:
        """:meth:`start` with ``MOT_THST_HOVER`` and ``MOT_HOVER_LEARN`` of ``params``."""
        self.start(params["MOT_THST_HOVER"], params["MOT_HOVER_LEARN"])

    def update(self, dt_s: float, thrust_n: float, theta_rad: float, phi_rad: float, climb_mps: float,
               climb_reference_mps: float, learning: bool) -> float:
        """Advance one period; returns the hover thrust [N].

        ``thrust_n`` is the total thrust the mixer achieved this period, ``climb_mps`` the
        climb rate estimate and ``climb_reference_mps`` the reference's [m/s], ``learning``
        whether the conditions outside the learner hold (airborne, the controller sets the
        thrust); the others are checked here.
        """
        if not (learning and self.learn > 0 and climb_reference_mps >= -LEARN_MAX_DESCENT_MPS
                and abs(theta_rad) <= LEARN_MAX_TILT_RAD and abs(phi_rad) <= LEARN_MAX_TILT_RAD
                and math.isfinite(thrust_n) and math.isfinite(climb_mps) and dt_s > 0.0):
            self._climb_mps = None
            return self.thrust_n
        previous, self._climb_mps = self._climb_mps, climb_mps
        if previous is None:  # the first period after a pause: no acceleration yet
            return self.thrust_n
        gain = dt_s / (dt_s + LEARN_TIME_CONSTANT_S)
        self._vertical_n += gain * (thrust_n * math.cos(theta_rad) * math.cos(phi_rad) - self._vertical_n)
        self._accel_mps2 += gain * ((climb_mps - previous) / dt_s - self._accel_mps2)
        g = self.gravity_mps2
        self.thrust_n = self._bounded(self._vertical_n * g / max(g + self._accel_mps2, 0.5 * g))
        self.learned_s += dt_s
        return self.thrust_n

    def save(self, params: ParameterSet) -> bool:
        """Write the learned value to ``MOT_THST_HOVER`` if this flight learned with ``MOT_HOVER_LEARN`` = 2.

        Returns True if it wrote.
        """
        if self.learn != 2 or self.learned_s <= 0.0:
            return False
        params.set("MOT_THST_HOVER", params.check("MOT_THST_HOVER", min(self.fraction, 0.9)))
        return True

    def _bounded(self, thrust_n: float) -> float:
        low, high = LEARN_BOUNDS
        return min(max(thrust_n, low * self.model_hover_thrust_n), high * self.model_hover_thrust_n,
                   self.full_thrust_n)
