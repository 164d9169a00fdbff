"""``fcd run``: the flight controller daemon.

Exit status: 0 after a clean stop, 1 when the control loop failed, 2 for a bad
config or command line (one line on stderr naming the key).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import os
import sys
from pathlib import Path

__all__ = ["add_parser", "run"]

log = logging.getLogger("fcd")

_SYSLOG_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3, logging.CRITICAL: 2}


class _JournalFormatter(logging.Formatter):
    """journald reads a leading <N> on stderr as the syslog priority (SyslogLevelPrefix=)."""

    def format(self, record: logging.LogRecord) -> str:
        return f"<{_SYSLOG_PRIORITY.get(record.levelno, 6)}>{record.name}: {record.getMessage()}"


def _setup_logging(level: str) -> None:
    handler = logging.StreamHandler(sys.stderr)
    if os.environ.get("JOURNAL_STREAM"):
        handler.setFormatter(_JournalFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


def add_parser(sub, help_text: str) -> None:
    """Add ``fcd run`` and its options to the ``fcd`` command line's subparsers ``sub``."""
    p = sub.add_parser("run", help=help_text,
                       description="Run the flight controller: the control loop, the flight modes, the links.")
    p.add_argument("--config", metavar="FILE", help="TOML config (defaults for every key)")
    p.add_argument("--sitl", action="store_true", help="fly the built-in simulated vehicle")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speedup", type=float, default=1.0, metavar="X",
                      help="simulated time X times faster than real time (SITL)")
    pace.add_argument("--lockstep", action="store_true", help="simulate as fast as possible (SITL)")
    p.add_argument("--print-config", action="store_true", help="print the effective config and exit")
    p.set_defaults(handler=run)


def _fail(message: str) -> int:
    print(f"fcd run: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """``fcd run``: load the config, then serve until stopped; returns the exit status (module docstring)."""
    from fcd.daemon.config import ConfigError, format_config, load_config
    from fcd.daemon.notify import Notifier
    from fcd.kernels import BUILD_TIMEOUT_S, KernelsUnavailable, ensure_built

    def building() -> None:  # under systemd, a build on a slow board may outlast the start timeout
        Notifier().notify(f"EXTEND_TIMEOUT_USEC={int(BUILD_TIMEOUT_S * 1e6)}\nSTATUS=building the kernels")

    try:  # before the config's checks import the flight core, whose modules define the kernels
        kernels_note = None if args.print_config else ensure_built(building)
    except KernelsUnavailable as error:
        return _fail(str(error))
    try:
        config = load_config(args.config, sitl=args.sitl)
    except ConfigError as error:
        return _fail(str(error))
    if args.print_config:
        print(format_config(config), end="")
        return 0
    if not (args.speedup > 0 and args.speedup <= 1000):
        return _fail("--speedup must be in 0..1000")
    if (args.speedup != 1.0 or args.lockstep) and not args.sitl:
        return _fail("--speedup and --lockstep need --sitl: real hardware runs in real time")
    if not args.sitl and config["sensors"]["source"] != "hardware":
        return _fail("config: sensors.source: 'sitl' needs --sitl; set it to 'hardware' to fly real sensors")
    if args.sitl and config["sensors"]["source"] == "hardware":
        return _fail("config: sensors.source: 'hardware' does not go with --sitl")
    from sitl.vehicle import REAL_TIME_GATEWAYS

    if args.sitl and config["sitl"]["sensor_path"] == "iio-gpsd" and config["sitl"]["gateway"] == "in-process":
        return _fail("config: sitl.sensor_path: 'iio-gpsd' needs a simulated gateway, not 'in-process'")
    if args.sitl and config["sitl"]["gateway"] in REAL_TIME_GATEWAYS and (args.lockstep or args.speedup != 1.0):
        return _fail(f"sitl.gateway = {config['sitl']['gateway']!r} runs in real time: "
                     "no --lockstep or --speedup with it")
    _setup_logging(config["logs"]["level"])
    if kernels_note:
        log.log(*kernels_note)
    return asyncio.run(_serve(config, args))


async def _serve(config: dict, args: argparse.Namespace) -> int:
    from fcd.daemon.core import FlightCore
    from fcd.geodesy.projection import HomeLocation
    from fcd.mission.store import load_mission
    from fcd.params.registry import ParameterSet
    from fcd.params.store import load_parameters
    from fcd.models.vehicle import load_vehicle
    from sitl.vehicle import PROCESS_GATEWAYS, make_sitl_gateway_vehicle

    params = ParameterSet()
    store = Path(config["params"]["path"])
    report = load_parameters(store, params)
    for problem in report.problems:
        log.warning("%s", problem)
    params.set("FRAME", 1 if config["vehicle"]["frame"] == "+" else 0)
    home = HomeLocation(**config["home"])
    core = FlightCore(params, home, sensors=_front_end(config, args.sitl))
    if config["sensors"]["injection_position"] == "as-gnss":
        from fcd.sensors.injection import gnss_sample_from_position

        core.sensors.position_to_gnss = lambda sample: gnss_sample_from_position(sample, core.projection)
    mission_store = Path(config["mission"]["path"])
    mission, problems = load_mission(mission_store)
    for problem in problems:
        log.warning("%s", problem)
    if mission and not (outcome := core.set_mission(mission)).ok:
        log.warning("stored mission not loaded: %s", outcome.reason)
    if not args.sitl:
        return await _serve_hardware(config, core, store, mission_store)
    gateway = config["sitl"]["gateway"]
    record = None
    if gateway in PROCESS_GATEWAYS:  # its reports outlive the daemon: what it did after a crash
        Path(config["logs"]["directory"]).mkdir(parents=True, exist_ok=True)
        record = Path(config["logs"]["directory"]) / "sitl-gateway.log"
    try:
        plant_vehicle = load_vehicle(config["sitl"]["vehicle"]) if config["sitl"]["vehicle"] else core.vehicle
        hardware = make_sitl_gateway_vehicle(plant_vehicle, core.period_s, gateway, lockstep=args.lockstep,
                                             record_path=record, noise=config["sitl"]["noise"],
                                             seed=config["sitl"]["seed"], home=home,
                                             device=config["gateway"]["port"], baudrate=config["gateway"]["baud"],
                                             sensor_path=config["sitl"]["sensor_path"],
                                             sensors_config=config["sensors"])
    except (RuntimeError, OSError, ValueError) as error:
        log.critical("cannot start the simulated gateway %s: %s", gateway, error)
        return 1
    if gateway != "in-process":
        process = getattr(getattr(hardware.sensors, "gateway", None), "pid", None)
        log.info("%s gateway %s on %s%s%s", "real" if gateway == "serial" else "simulated", gateway,
                 hardware.driver.device,
                 f", pid {process}" if process else "", f", record {record}" if record else "")
    if config["sitl"]["sensor_path"] == "iio-gpsd":
        real = hardware.sensors
        log.info("SITL sensors through IIO at %s and gpsd on %s, port %s", real.tree.devices_dir,
                 real.gpsd.device if real.gpsd else "-", config["sensors"]["gnss"]["port"])
    hub = getattr(hardware.sensors, "hub", None) if gateway != "in-process" else None
    return await _fly(config, args, core, hardware, store, mission_store, hub)


def _front_end(config: dict, sitl: bool):
    """The core's sensor front end for the config: attitude source, expected sensors, AHRS gains."""
    from fcd.daemon.sensors import SensorFrontEnd
    from fcd.estimation.ahrs import AhrsConfig

    sensors = config["sensors"]
    ahrs = sensors["ahrs"]
    models = sitl and config["sitl"]["sensor_path"] == "models"
    if models:
        expected = ["gyro", "accel", "mag", "baro", "gnss", "attitude"]
    else:
        expected = ["gyro", "accel", "mag", "baro"] + (["gnss"] if sensors["gnss"]["kind"] != "none" else [])
    # A noiseless simulated sensor repeats itself exactly: it is not stuck.
    stuck = sensors["stuck_check"] and not (sitl and config["sitl"]["noise"] == "ideal")
    gains = AhrsConfig(accel_gain=ahrs["accel_gain"], mag_gain=ahrs["mag_gain"], bias_gain=ahrs["bias_gain"],
                       declination_rad=math.radians(ahrs["declination_deg"]))

    def make(params, event):
        return SensorFrontEnd(params, sensors["attitude"], expected, stuck_check=stuck, ahrs_config=gains,
                              gyro_cal_at_start=ahrs["gyro_cal_at_start"] and sensors["attitude"] == "ahrs",
                              event=event)

    return make


async def _serve_hardware(config: dict, core, store, mission_store) -> int:
    """The vehicle: the configured sources (IIO, GNSS) and the ESC gateway on ``[gateway] port``."""
    from fcd.gateway.driver import GatewayDriver, GatewayHardware
    from fcd.sensors.hub import SourceHub, make_sources

    try:
        hub = SourceHub(make_sources(config["sensors"]))
        hub.start()
    except (OSError, ValueError) as error:
        log.critical("cannot start the sensor sources: %s", error)
        return 1
    for source in hub.sources:
        log.info("sensor source %s: %s", source.name, source.status(hub.now_s()).reason or "started")
    driver = GatewayDriver(config["gateway"]["port"], config["gateway"]["baud"], clock=hub.now_s)
    hardware = GatewayHardware(hub, driver)
    log.info("hardware: gateway %s, sensors %s", config["gateway"]["port"], ", ".join(s.name for s in hub.sources))
    return await _fly(config, argparse.Namespace(speedup=1.0, lockstep=False, sitl=False), core, hardware, store,
                      mission_store, hub)


async def _fly(config: dict, args, core, hardware, store, mission_store, hub=None) -> int:
    """Run the daemon on ``hardware`` until stopped: links, flight log, parameters (``hub``: its sensor sources)."""
    from fcd.daemon.parameters import ParameterService
    from fcd.daemon.runtime import Daemon, Pacing
    from fcd.daemon.scheduler import format_loop_statistics
    from fcd.mavlink.endpoint import VehicleEndpoint
    from fcd.mavlink.tlog import FlightLog
    from fcd.sensors.hub import injection_source

    flight_log = FlightLog(config["logs"]["directory"], config["logs"]["max_files"], config["logs"]["max_bytes"],
                           config["links"]["sysid"])
    flight_log.projection = core.projection
    endpoint: VehicleEndpoint | None = None

    def on_output(item) -> None:
        if isinstance(item, tuple):  # an event
            flight_log.statustext(int(item[1]), item[2])
            if endpoint is not None:
                endpoint.on_event(item)
            return
        if item.armed and not flight_log.open:
            log.info("flight log %s", flight_log.start())
        elif not item.armed and flight_log.open:
            flight_log.close()
        flight_log.record(item)

    daemon = Daemon(core, hardware, Pacing(args.speedup, args.lockstep, config["loop"]["rt_priority"]), on_output)
    daemon.parameters = ParameterService(daemon, store)
    endpoint = VehicleEndpoint(daemon, config["links"]["mavlink"], config["links"]["sysid"], mission_store,
                               Path(config["signing"]["key_path"]), config["signing"]["require"],
                               sensor_injection=injection_source(hub.sources) if hub is not None else None)
    core.sensors.on_stored = core.on_params_changed = daemon.parameters.store_soon
    log.info("fcd running: %s, %s, links %s", "SITL" if args.sitl else "hardware",
             "lockstep" if args.lockstep else f"{args.speedup:g}x real time",
             ", ".join(config["links"]["mavlink"]) or "none")
    try:
        status = await daemon.run([lambda d: endpoint.run()])
    finally:
        flight_log.close()
        daemon.parameters.close()
    driver = getattr(hardware, "driver", None)
    if driver is not None:
        log.info("gateway %s: %s", driver.device, ", ".join(f"{k} {v}" for k, v in driver.counters().items()))
    out = daemon.latest
    log.info("loop statistics: %s", format_loop_statistics(daemon.stats.summary()))
    log.info("exit (%s): %s, mode %s, motors stopped", daemon.exit_reason or "stopped",
             "armed" if out and out.armed else "disarmed", out.mode if out else "-")
    return status
