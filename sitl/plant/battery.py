"""A LiPo battery for SITL: the voltage the ESC gateway would report as the flight drains it.

The thesis's pack (3.1.5) is a 3S 4500 mAh LiPo.  Open-circuit voltage falls
linearly from 4.2 V to 3.5 V per cell with the charge used, less the internal
resistance's drop; the current follows the motors' thrust (an electrical figure of
merit of about 0.9 A per newton for this class of motor and propeller, so about
14 A in hover).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Battery"]


@dataclass
class Battery:
    """Charge state of one pack.

    Parameters
    ----------
    cells : int
    capacity_mah : float
    internal_resistance_ohm : float
    amps_per_newton : float
        Current drawn per newton of total thrust [A/N].
    used_mah : float
        Charge already used [mAh].
    voltage_override_v : float or None
        Tests: report this instead of the model (a sagging or failing pack).
    """

    cells: int = 3
    capacity_mah: float = 4500.0
    internal_resistance_ohm: float = 0.02
    amps_per_newton: float = 0.9
    used_mah: float = 0.0
    voltage_override_v: float | None = None
    current_a: float = 0.0

    def drain(self, total_thrust_n: float, duration_s: float) -> None:
        self.current_a = self.amps_per_newton * max(total_thrust_n, 0.0)
        self.used_mah += self.current_a * duration_s / 3.6

    @property
    def voltage_v(self) -> float:
        if self.voltage_override_v is not None:
            return self.voltage_override_v
        charge = max(0.0, 1.0 - self.used_mah / self.capacity_mah)
        return self.cells * (3.5 + 0.7 * charge) - self.internal_resistance_ohm * self.current_a
