"""One control period against the hardware interface: the loop body every runner shares."""

from __future__ import annotations

from fcd.capabilities import KnowsPlantTruth, ReportsSensorFaults, has_capability
from fcd.flight.core import CoreOutput, FlightCore
from fcd.flight.hardware import Hardware

__all__ = ["run_period"]


def run_period(core: FlightCore, hardware: Hardware) -> CoreOutput:
    """Read the fresh samples, step the core, write the motors (stopped unless armed or testing)."""
    samples = hardware.read()
    faults = hardware.sensor_faults() if has_capability(hardware, ReportsSensorFaults) else None
    out = core.step(hardware.now_s(), samples, hardware.gateway_heard_s(), faults)
    hardware.write(out.motor_commands, out.armed or core.motor_test_active)
    if has_capability(hardware, KnowsPlantTruth):  # SITL: the plant's truth, for the flight log
        out.sim_truth = hardware.truth()
    return out
