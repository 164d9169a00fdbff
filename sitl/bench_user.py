"""The person at the simulated vehicle's bench: turns it into the position its calibration asks for.

ArduPilot's six-position accelerometer calibration asks the user to stand the
vehicle level, on its left side, on its right side, nose down, nose up and on
its back (:data:`fcd.sensors.calibration.ACCEL_POSITIONS`).  A SITL plant
cannot be picked up, so ``fcd run --sitl`` gives the flight core's
``on_position`` hook (:class:`fcd.flight.sensor_front_end.SensorFrontEnd`) a
:class:`BenchUser`, who turns the standing plant into each position as soon as
it is asked, and back on its feet at the end; the ground station still
confirms each position as it would on a real vehicle, and the calibration
measures the simulated accelerometer, biases and noise included.  For the
compass calibration the user turns the vehicle through every attitude
(:meth:`BenchUser.turn`, each period while it runs: roll, pitch and heading
sweeping at unrelated rates), as a pilot does on the bench.
"""

from __future__ import annotations

import logging
import math

from sitl.plant.dynamics import Plant

__all__ = ["BenchUser", "POSITION_ROLL_PITCH_DEG", "TURN_PERIODS_S"]

log = logging.getLogger(__name__)

#: Roll and pitch [deg] (the plant's Euler angles: roll about body x, pitch about y, positive
#: pitch nose down) of positions 1..6 (level, left side, right side, nose down, nose up, back).
POSITION_ROLL_PITCH_DEG = {1: (0.0, 0.0), 2: (-90.0, 0.0), 3: (90.0, 0.0), 4: (0.0, 90.0), 5: (0.0, -90.0),
                           6: (180.0, 0.0)}


#: Periods of the roll, pitch and heading sweeps of a compass calibration [s]: unrelated, so that the body
#: axes meet the field from every direction within a few tens of seconds.
TURN_PERIODS_S = (7.0, 11.0, 5.0)


class BenchUser:
    """Turns ``plant`` by hand as the vehicle's calibrations ask: into a position, or through every attitude.

    Parameters
    ----------
    plant : Plant

    Examples
    --------
    >>> from fcd.models.vehicle import VehicleParameters
    >>> plant = Plant(VehicleParameters())
    >>> BenchUser(plant).place(6)   # on its back
    >>> [round(v, 2) + 0.0 for v in plant.truth().specific_force_flu_mps2]
    [0.0, 0.0, -9.81]
    """

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self._start_heading_rad: float | None = None  # the heading a compass calibration's turning began at

    def place(self, position: int) -> None:
        """Stand the vehicle in ``position`` (1..6), or back on its feet (0); in the air it cannot be turned."""
        self._start_heading_rad = None
        roll_deg, pitch_deg = POSITION_ROLL_PITCH_DEG.get(position, (0.0, 0.0))
        try:
            self.plant.stand(math.radians(roll_deg), math.radians(pitch_deg))
        except ValueError as error:
            log.warning("bench user: %s", error)

    def turn(self, elapsed_s: float) -> None:
        """Turn the vehicle through every attitude, ``elapsed_s`` into a compass calibration."""
        if self._start_heading_rad is None:
            self._start_heading_rad = float(self.plant.thesis_state()[6])
        roll_period, pitch_period, yaw_period = TURN_PERIODS_S
        roll = 2.0 * math.pi * elapsed_s / roll_period
        pitch = 1.4 * math.sin(2.0 * math.pi * elapsed_s / pitch_period)
        yaw = self._start_heading_rad + 2.0 * math.pi * elapsed_s / yaw_period
        try:
            self.plant.stand(roll, pitch, yaw)
        except ValueError as error:
            log.warning("bench user: %s", error)
