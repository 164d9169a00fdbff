"""The compass calibration of a simulated vehicle, as done on the bench: turned by hand through every attitude.

A SITL plant cannot be picked up and turned, so :func:`turned_compass_calibration`
feeds the same simulated magnetometer (:class:`sitl.sensors.suite.SensorSuite`, same
noise profile and seed, hence the same hard-iron offset) random attitudes and
fits what it measures with the daemon's own calibration
(:class:`fcd.sensors.calibration.CalibrationRun`).  The result is the parameter
set a pilot would have stored before flying (``COMPASS_OFS_*``, ``COMPASS_DIA_*``,
``COMPASS_ODI_*``).
"""

from __future__ import annotations

import math

import numpy as np

from fcd.messages import MagSample, PlantTruth
from fcd.sensors.calibration import CalibrationRun
from sitl.sensors.suite import SensorSuite

__all__ = ["turned_compass_calibration"]


def turned_compass_calibration(noise: str = "gnss-module", seed: int = 0, samples: int = 3000,
                               earth_field_enu_ut=None) -> dict[str, float]:
    """The compass parameters the simulated vehicle of ``noise`` and ``seed`` would be calibrated to.

    Parameters
    ----------
    noise : str
        The noise profile (:mod:`sitl.sensors.noise`).
    seed : int
        The SITL seed (it sets the magnetometer's offset).
    samples : int
        Magnetometer samples at the suite's 50 Hz, one random attitude each.
    earth_field_enu_ut : tuple of 3 float, optional
        The field (default the suite's).

    Returns
    -------
    dict
        Parameter name -> value.
    """
    suite = SensorSuite(noise, seed=seed, earth_field_enu_ut=earth_field_enu_ut)
    run = CalibrationRun("mag", 0.0, 1e9)
    rng = np.random.default_rng(seed + 1)
    period_s = 1.0 / suite.rates.mag_hz
    for k in range(samples):
        euler = (rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi))
        truth = PlantTruth(period_s * (k + 1), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), euler, (0.0, 0.0, 0.0),
                           (0.0, 0.0, 0.0), (0.0, 0.0, 9.807), (0.0, 0.0, 0.0, 0.0), True)
        run.add([s for s in suite.sample(truth) if type(s) is MagSample])
    return run.finish().params
