"""A simulated vehicle for the daemon: plant, sensors and battery behind the hardware interface.

:func:`make_sitl_vehicle` builds the in-process vehicle the daemon's tests fly in
simulated time (the motors take the core's commands directly);
:func:`make_sitl_gateway_vehicle` builds what ``fcd run --sitl`` flies: the
same plant and sensors, with the motors and the battery behind the real gateway
driver and a simulated gateway on a pty (:data:`GATEWAYS`).  :func:`fly` runs the
daemon's own period (:func:`fcd.flight.period.run_period`) until a condition holds.
"""

from __future__ import annotations

import pathlib
from typing import Callable

from fcd.flight.core import CoreOutput, FlightCore
from fcd.flight.period import run_period
from fcd.geodesy.projection import HomeLocation, THESIS_HOME
from fcd.models.vehicle import VehicleParameters
from sitl.plant.disturbances import Disturbances
from sitl.hardware import SitlHardware
from sitl.plant.dynamics import Plant, PlantConfig
from sitl.sensors.suite import SensorSuite
from sitl.simulation import Simulation

__all__ = ["GATEWAYS", "REAL_TIME_GATEWAYS", "PROCESS_GATEWAYS", "check_sitl_config", "make_sitl_vehicle",
           "make_sitl_gateway_vehicle", "fly"]

#: The simulated gateways ``fcd run --sitl`` can fly behind (config ``sitl.gateway``):
#: ``emulated`` the Python emulator in the daemon's process on a pty, in simulated time;
#: ``simavr`` the real sketch on a simulated ATmega2560 (``gwsim --pty``), in real time;
#: ``emulator-process`` the Python emulator in its own process on a pty, in real time;
#: ``serial`` a real gateway at ``device`` (an Arduino on the bench, propellers off), the plant
#: fed with the outputs its telemetry reports, in real time;
#: ``in-process`` no gateway and no serial link (the daemon's tests' vehicle).
GATEWAYS = ("emulated", "simavr", "emulator-process", "serial", "in-process")
#: The gateways that run on the wall clock: the daemon must run in real time with them.
REAL_TIME_GATEWAYS = ("simavr", "emulator-process", "serial")
#: The simulated gateways in a process of their own, which outlives a killed daemon.
PROCESS_GATEWAYS = ("simavr", "emulator-process")


def check_sitl_config(section: dict) -> None:
    """Check the names of a daemon config's ``[sitl]`` section against SITL's tables.

    Parameters
    ----------
    section : dict
        ``config["sitl"]`` of :func:`fcd.daemon.config.load_config`, which checks the rest.

    Raises
    ------
    fcd.daemon.config.ConfigError
        Naming ``sitl.sensors.noise`` (not a profile of :mod:`sitl.sensors.noise`) or ``sitl.gateway``
        (not one of :data:`GATEWAYS`).

    Examples
    --------
    >>> check_sitl_config({"noise": "loud", "gateway": "emulated"})
    Traceback (most recent call last):
    ...
    fcd.daemon.config.ConfigError: config: sitl.noise: 'loud': one of ideal, thesis-phone, gnss-module
    """
    from fcd.daemon.config import ConfigError
    from sitl.sensors.noise import PROFILES

    if section["noise"] not in PROFILES:
        raise ConfigError("sitl.noise", f"{section['noise']!r}: one of {', '.join(PROFILES)}")
    if section["gateway"] not in GATEWAYS:
        raise ConfigError("sitl.gateway", f"{section['gateway']!r}: one of {', '.join(GATEWAYS)}")


def make_sitl_vehicle(vehicle: VehicleParameters, period_s: float, noise: str = "ideal", seed: int = 0,
                      home: HomeLocation = THESIS_HOME, disturbances: Disturbances | None = None,
                      initial_state=None) -> SitlHardware:
    """The simulated hardware for ``vehicle``, on the ground at ``home`` unless ``initial_state`` says otherwise."""
    plant = Plant(vehicle, PlantConfig(disturbances=disturbances or Disturbances()), initial_state)
    return SitlHardware(Simulation(plant, SensorSuite(noise, home=home, seed=seed)), period_s)


def make_sitl_gateway_vehicle(vehicle: VehicleParameters, period_s: float, gateway: str = "emulated",
                              lockstep: bool = False, record_path: pathlib.Path | None = None,
                              noise: str = "ideal", seed: int = 0, home: HomeLocation = THESIS_HOME,
                              disturbances: Disturbances | None = None, initial_state=None, device: str | None = None,
                              baudrate: int = 115200, sensor_path: str = "models", sensors_config: dict | None = None):
    """The simulated vehicle with its motors and battery behind a simulated gateway and the real driver.

    Parameters
    ----------
    vehicle : VehicleParameters
    period_s : float
        The control period [s].
    gateway : str
        One of :data:`GATEWAYS`.
    lockstep : bool
        The daemon runs periods back to back (``emulated`` waits for the pty's bytes in flight).
    record_path : pathlib.Path, optional
        For the process gateways: where their reports go (``state``, ``rx`` lines), a file
        that outlives the daemon.
    device : str, optional
        For ``serial``: the gateway's serial device (``/dev/ttyACM0``).
    baudrate : int
        Line rate of the serial link [baud].
    sensor_path : {'models', 'iio-gpsd'}
        ``iio-gpsd``: the daemon reads the plant's sensors through an IIO tree and a gpsd
        (:class:`sitl.sensors.real_paths.RealPathSensors`, configured by ``sensors_config``, the ``[sensors]`` table).

    Returns
    -------
    fcd.gateway.driver.GatewayHardware or SitlHardware
        The latter for ``in-process``.
    """
    from fcd.gateway.driver import GatewayDriver, GatewayHardware
    from sitl.gateway.plant import EmulatedGatewayPlant, GatewayProcessPlant, TelemetryFedPlant

    if gateway not in GATEWAYS:
        raise ValueError(f"gateway = {gateway!r} is invalid: one of {', '.join(GATEWAYS)}")
    if gateway == "in-process":
        if sensor_path != "models":
            raise ValueError("sensor_path = 'iio-gpsd' needs a simulated gateway, not 'in-process'")
        return make_sitl_vehicle(vehicle, period_s, noise, seed, home, disturbances, initial_state)
    plant = Plant(vehicle, PlantConfig(disturbances=disturbances or Disturbances()), initial_state)
    simulation = Simulation(plant, SensorSuite(noise, home=home, seed=seed))
    if gateway == "serial":
        if not device:
            raise ValueError("gateway = 'serial' needs the device")
        sensors = TelemetryFedPlant(simulation, period_s)
        sensors.driver = GatewayDriver(device, baudrate, clock=sensors.now_s)
        return GatewayHardware(sensors, sensors.driver)
    if gateway == "emulated":
        from sitl.gateway.emulator import PtyGateway

        sensors = EmulatedGatewayPlant(simulation, period_s, PtyGateway(), lockstep=lockstep)
    elif gateway == "simavr":
        from sitl.gateway.mcu import PtyMcu, build_firmware

        build = build_firmware()
        sensors = GatewayProcessPlant(simulation, period_s, PtyMcu(build.elf, build.harness, record_path=record_path))
    else:
        from sitl.gateway.emulator import emulator_process

        sensors = GatewayProcessPlant(simulation, period_s, emulator_process(record_path=record_path))
    if sensor_path == "iio-gpsd":
        from sitl.sensors.real_paths import RealPathSensors

        if sensors_config is None:
            raise ValueError("sensor_path = 'iio-gpsd' needs the [sensors] config")
        sensors = RealPathSensors(sensors, sensors_config)
    driver = GatewayDriver(sensors.gateway.device, baudrate, clock=sensors.now_s)
    return GatewayHardware(sensors, driver)


def fly(core: FlightCore, hardware: SitlHardware, seconds: float,
        until: Callable[[CoreOutput], bool] | None = None) -> CoreOutput:
    """Run the daemon's periods for up to ``seconds`` of simulated time, or until ``until(output)``."""
    n = max(1, int(round(seconds / core.period_s)))
    out = None
    for _ in range(n):
        out = run_period(core, hardware)
        if until is not None and until(out):
            break
    return out
