"""One control period against the hardware interface: the loop body every runner shares."""

from __future__ import annotations

from fcd.daemon.core import CoreOutput, FlightCore
from fcd.daemon.hardware import Hardware

__all__ = ["run_period"]


def run_period(core: FlightCore, hardware: Hardware) -> CoreOutput:
    """Read the fresh samples, step the core, write the motors (stopped unless armed or testing)."""
    samples = hardware.read()
    faults = getattr(hardware, "sensor_faults", None)
    out = core.step(hardware.now_s(), samples, hardware.gateway_heard_s(), faults() if faults is not None else None)
    hardware.write(out.motor_commands, out.armed or core.motor_test_active)
    truth = getattr(hardware, "truth", None)
    if truth is not None:  # SITL: the plant's truth, for the flight log
        out.sim_truth = truth()
    return out
