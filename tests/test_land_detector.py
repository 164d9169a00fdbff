"""The land detector, pure: the estimate's vertical speed when it is trusted, the barometer's altitude when not."""

from __future__ import annotations

import numpy as np
import pytest

from fcd.flight.land_detector import LandDetector
from fcd.params.registry import ParameterSet

pytestmark = pytest.mark.unit

PERIOD_S = 0.01


def run(detector, seconds, z_of_t, dz_hat_mps, thrust_fraction, trusted, t0_s=0.0, z_ref_below_m=1.0, seed=0):
    """Periods of ``seconds``; returns the time it said landed (None: it did not)."""
    params, noise = ParameterSet(), np.random.default_rng(seed)
    for k in range(int(round(seconds / PERIOD_S))):
        t = t0_s + k * PERIOD_S
        z = z_of_t(t) + noise.normal(0.0, 0.05)  # the barometer's noise through the filter
        if detector.update(t, z - z_ref_below_m, z, dz_hat_mps, thrust_fraction, params, velocity_trusted=trusted):
            return t
    return None


def airborne(ground_z_m=0.0):
    detector = LandDetector()
    detector.take_off(ground_z_m)
    return detector


def test_trusted_velocity_landed_after_the_hold_with_the_thrust_cut():
    assert run(airborne(), 3.0, lambda t: 0.0, 0.0, 0.5, True) == pytest.approx(1.0, abs=0.02)
    assert run(airborne(), 3.0, lambda t: 0.0, 0.0, 0.95, True) is None  # thrust at hover: in the air
    assert run(airborne(), 3.0, lambda t: 0.0, -0.6, 0.5, True) is None  # still sinking


def test_untrusted_velocity_standing_still_at_the_take_off_altitude_is_landed_whatever_the_estimate_says():
    # The estimate's -0.6 m/s and the near-hover thrust are those measured after an accelerometer loss.
    landed_s = run(airborne(), 5.0, lambda t: 0.0, -0.6, 0.95, False)
    assert landed_s is not None and 2.0 <= landed_s <= 3.1  # a full 2 s window, then the 1 s hold


@pytest.mark.parametrize("seed", range(5))
def test_untrusted_velocity_a_descent_is_not_landed(seed):
    assert run(airborne(), 10.0, lambda t: 5.0 - 0.3 * t, -0.6, 0.95, False, seed=seed) is None


def test_untrusted_velocity_still_but_above_the_take_off_ground_is_not_landed():
    # Hovering still at 1.5 m (or down on a roof): rather armed than disarmed in the air.
    assert run(airborne(), 10.0, lambda t: 1.5, -0.6, 0.95, False) is None
    assert run(airborne(ground_z_m=1.5), 5.0, lambda t: 1.5, -0.6, 0.95, False) is not None


def test_landed_stays_landed_until_the_next_take_off():
    detector = LandDetector()
    assert detector.landed and run(detector, 0.1, lambda t: 3.0, -1.0, 1.0, True) == 0.0
    detector.take_off()
    assert not detector.landed
