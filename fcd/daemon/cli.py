"""``fcd run``: the flight controller daemon.

The SITL options follow ArduPilot's ``sim_vehicle.py`` and PX4's SITL (docs/daemon.md,
"Running SITL"): ``--home LAT,LON,ALT[,HEADING]`` (``sim_vehicle.py -l``), ``--out LINK``
(repeatable, MAVProxy's spellings, added to the other links as MAVProxy's ``--out`` adds
outputs), ``--sysid N``, ``--instance N`` (``sim_vehicle.py -I N``: the default links' ports
move by :func:`fcd.daemon.config.sitl_links`, and the system id is N + 1 unless ``--sysid``
says otherwise, as ``--auto-sysid`` and PX4 do), ``-v`` / ``-q`` (``[logs] level`` debug / warning).

Exit status: 0 after a clean stop, 1 when the control loop failed, 2 for a bad
config or command line, or a link that cannot be opened (one line on stderr naming
the key, the option or the link).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import os
import re
import sys
from pathlib import Path

__all__ = ["add_parser", "run"]

log = logging.getLogger("fcd")

#: The highest ``--instance``: its system id, N + 1, is MAVLink's highest, 255.
MAX_INSTANCE = 254
#: The config keys each command-line option sets, so that a refusal names the option.
_OPTION_KEYS = {"--home": ("home.", "sitl.heading_deg"), "--sysid": ("links.sysid",)}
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
    # Debug is the daemon's own: numba's and asyncio's debug output would drown it.
    root.setLevel(max(logging.INFO, logging.getLevelName(level.upper())))
    for name in ("fcd", "sitl"):
        logging.getLogger(name).setLevel(level.upper())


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
    p.add_argument("--home", metavar="LAT,LON,ALT[,HEADING]",
                   help="SITL: where the vehicle starts, degrees and metres above mean sea level, nose HEADING "
                        "degrees clockwise from North (sets [home] and [sitl] heading_deg)")
    p.add_argument("--out", action="append", default=[], metavar="LINK",
                   help="one more MAVLink link (repeatable): udp:HOST:PORT or udpout:HOST:PORT (send there), "
                        "udpin:HOST:PORT, tcpin:HOST:PORT (listen), tcp:HOST:PORT (connect), serial:DEVICE:BAUD")
    p.add_argument("--sysid", type=int, metavar="N", help="MAVLink system id, 1..255 (sets [links] sysid)")
    p.add_argument("--instance", type=int, metavar="N",
                   help=f"SITL: run as instance N, 0..{MAX_INSTANCE}, beside the others: default links on UDP "
                        "14550+10N and 14540+N, TCP 5760+10N; system id N+1 unless --sysid")
    level = p.add_mutually_exclusive_group()
    level.add_argument("-v", "--verbose", action="store_const", const="debug", dest="log_level",
                       help="log at debug level (sets [logs] level)")
    level.add_argument("-q", "--quiet", action="store_const", const="warning", dest="log_level",
                       help="log warnings and errors only")
    p.add_argument("--print-config", action="store_true", help="print the effective config and exit")
    # A southern or western home starts with a minus: argparse takes "-35.36,149.17,584" for an option unless
    # its (private) negative-number pattern says otherwise.  No option of fcd run starts with a digit.
    p._negative_number_matcher = re.compile(r"^-\.?\d")
    p.set_defaults(handler=run)


def _home(text: str) -> dict:
    """The ``[home]`` and ``[sitl]`` values of ``--home LAT,LON,ALT[,HEADING]`` (ValueError: not 3 or 4 numbers)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (3, 4):
        raise ValueError("not LAT,LON,ALT or LAT,LON,ALT,HEADING (numbers: degrees, metres, degrees)")
    home = {"home": dict(zip(("lat_deg", "lon_deg", "alt_amsl_m"), values))}
    if len(values) == 4:
        home["sitl"] = {"heading_deg": values[3]}
    return home


def _command_line_config(args: argparse.Namespace) -> tuple[dict, str | None]:
    """The config sections the options set, or the one-line refusal of a bad option."""
    from fcd.mavlink.link_spec import parse_link

    overrides: dict = {}
    if args.home is not None:
        try:
            overrides.update(_home(args.home))
        except ValueError as error:
            return {}, f"--home {args.home!r}: {error}"
    if args.instance is not None and not 0 <= args.instance <= MAX_INSTANCE:
        return {}, f"--instance {args.instance}: must be in 0..{MAX_INSTANCE}"
    if (args.home is not None or args.instance is not None) and not args.sitl:
        return {}, "--home and --instance need --sitl: a vehicle's home is where it is"
    sysid = args.sysid if args.sysid is not None else (args.instance + 1 if args.instance is not None else None)
    if sysid is not None:
        overrides["links"] = {"sysid": sysid}
    if args.log_level:
        overrides["logs"] = {"level": args.log_level}
    for link in args.out:
        try:
            parse_link(link)
        except ValueError as error:
            return {}, f"--out: {error}"
    return overrides, None


def _fail(message: str) -> int:
    print(f"fcd run: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """``fcd run``: load the config, then serve until stopped; returns the exit status (module docstring)."""
    from fcd.daemon.config import ConfigError, format_config, load_config, state_paths
    from fcd.daemon.notify import Notifier
    from fcd.kernels import BUILD_TIMEOUT_S, KernelsUnavailable, ensure_built

    overrides, refusal = _command_line_config(args)
    if refusal:
        return _fail(refusal)

    def building() -> None:  # under systemd, a build on a slow board may outlast the start timeout
        Notifier().notify(f"EXTEND_TIMEOUT_USEC={int(BUILD_TIMEOUT_S * 1e6)}\nSTATUS=building the kernels")

    try:  # before the config's checks import the flight core, whose modules define the kernels
        kernels_note = None if args.print_config else ensure_built(building)
    except KernelsUnavailable as error:
        return _fail(str(error))
    try:
        config = load_config(args.config, sitl=args.sitl, overrides=overrides, instance=args.instance or 0,
                             extra_links=args.out)
        from sitl.vehicle import check_sitl_config  # the entry point: [sitl] names sitl's tables

        check_sitl_config(config["sitl"])
    except ConfigError as error:
        option = next((name for name, keys in _OPTION_KEYS.items()
                       if getattr(args, name[2:]) is not None and error.key.startswith(keys)), None)
        return _fail(f"{option}: {error}" if option else str(error))
    if args.print_config:
        print(format_config(config), end="")
        return 0
    config = state_paths(config)  # here, not in the printed config: the state directory is this process's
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
    from fcd.flight.core import FlightCore
    from fcd.geodesy.projection import HomeLocation
    from fcd.mission.fence import validate_fence, validate_rally
    from fcd.mission.store import list_store_path, load_mission
    from fcd.params.store import load_parameters
    from fcd.parameter_table import vehicle_parameters
    from fcd.models.vehicle import load_vehicle
    from fcd.mavlink.links import LinkError, open_links
    from sitl.vehicle import PROCESS_GATEWAYS, make_sitl_gateway_vehicle

    from fcd.mavlink.signing import load_key

    key_path = config["signing"]["key_path"]
    try:  # a key that is there but cannot be read: refused, never flown unsigned past signing.require
        load_key(key_path)
    except OSError as error:
        return _fail(f"config: signing.key_path: cannot read {key_path} ({error.strerror})")
    try:  # then: a vehicle that cannot be reached where its config says does not start
        links = await open_links(config["links"]["mavlink"])
    except LinkError as error:
        return _fail(str(error))
    params = vehicle_parameters()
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
    for name, validate, take in (("fence", validate_fence, core.set_fence), ("rally", validate_rally, core.set_rally)):
        items, problems = load_mission(list_store_path(mission_store, name), validate, name)
        for problem in problems:
            log.warning("%s", problem)
        if items and not (outcome := take(items)).ok:
            log.warning("stored %s not loaded: %s", name, outcome.reason)
    if not args.sitl:
        return await _serve_hardware(config, core, store, mission_store, links)
    gateway = config["sitl"]["gateway"]
    record = None
    if gateway in PROCESS_GATEWAYS:  # its reports outlive the daemon: what it did after a crash
        try:
            Path(config["logs"]["directory"]).mkdir(parents=True, exist_ok=True)
            record = Path(config["logs"]["directory"]) / "sitl-gateway.log"
        except OSError as error:  # the flight log's pre-arm check reports the directory
            log.warning("no record of the simulated gateway: %s", error)
    try:
        plant_vehicle = load_vehicle(config["sitl"]["vehicle"]) if config["sitl"]["vehicle"] else core.vehicle
        hardware = make_sitl_gateway_vehicle(plant_vehicle, core.period_s, gateway, lockstep=args.lockstep,
                                             initial_state=_on_the_ground(config["sitl"]["heading_deg"]),
                                             record_path=record, noise=config["sitl"]["noise"],
                                             seed=config["sitl"]["seed"], home=home,
                                             device=config["gateway"]["port"], baudrate=config["gateway"]["baud"],
                                             sensor_path=config["sitl"]["sensor_path"],
                                             sensors_config=config["sensors"])
    except (RuntimeError, OSError, ValueError) as error:
        log.critical("cannot start the simulated gateway %s: %s", gateway, error)
        return 1
    from sitl.bench_user import BenchUser
    from sitl.hardware import SitlHardware

    # What calibrations ask of whoever holds the vehicle: the simulated user turns the standing plant.
    simulation = hardware.simulation if isinstance(hardware, SitlHardware) else hardware.sensors.simulation
    user = BenchUser(simulation.plant)
    core.sensors.on_position, core.sensors.on_turn = user.place, user.turn
    if gateway != "in-process":
        process = hardware.sensors.gateway.pid if gateway in PROCESS_GATEWAYS else None
        log.info("%s gateway %s on %s%s%s", "real" if gateway == "serial" else "simulated", gateway,
                 hardware.driver.device,
                 f", pid {process}" if process else "", f", record {record}" if record else "")
    if config["sitl"]["sensor_path"] == "iio-gpsd":
        real = hardware.sensors
        log.info("SITL sensors through IIO at %s and gpsd on %s, port %s", real.tree.devices_dir,
                 real.gpsd.device if real.gpsd else "-", config["sensors"]["gnss"]["port"])
    hub = hardware.sensors.hub if config["sitl"]["sensor_path"] == "iio-gpsd" else None  # the real sources
    return await _fly(config, args, core, hardware, store, mission_store, links, hub)


def _on_the_ground(heading_deg: float):
    """The plant's start (thesis state, eq. 2.30): at home, at rest, its nose ``heading_deg`` clockwise from North."""
    import numpy as np

    from fcd.frames import thesis_euler_from_mavlink

    state = np.zeros(12)
    state[6] = thesis_euler_from_mavlink(0.0, 0.0, math.radians(heading_deg))[0]
    return state


def _front_end(config: dict, sitl: bool):
    """The core's sensor front end for the config: attitude source, expected sensors, AHRS gains."""
    from fcd.flight.sensor_front_end import SensorFrontEnd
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


async def _serve_hardware(config: dict, core, store, mission_store, links) -> int:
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
                      mission_store, links, hub)


async def _fly(config: dict, args, core, hardware, store, mission_store, links, hub=None) -> int:
    """Run the daemon on ``hardware`` until stopped: the open ``links``, flight log, parameters (``hub``: its
    sensor sources)."""
    from fcd.daemon.parameter_service import ParameterService
    from fcd.daemon.runtime import Daemon, Pacing
    from fcd.daemon.scheduler import format_loop_statistics
    from fcd.gateway.driver import GatewayHardware
    from fcd.mavlink.endpoint import VehicleEndpoint
    from fcd.mavlink.tlog import FlightLog
    from fcd.sensors.hub import injection_source

    endpoint: VehicleEndpoint | None = None
    # The log's state reaches the core as a queued call: a pre-arm failure, SYS_STATUS's logging bit.
    flight_log = FlightLog(config["logs"]["directory"], config["logs"]["max_files"], config["logs"]["max_bytes"],
                           config["links"]["sysid"], on_fault=lambda fault: daemon.call(core.logging_status, fault))
    flight_log.projection = core.projection

    def on_output(item) -> None:
        if isinstance(item, tuple):  # an event
            flight_log.statustext(int(item[1]), item[2])
            if endpoint is not None:
                endpoint.on_event(item)
            return
        flight_log.period(item)

    daemon = Daemon(core, hardware, Pacing(args.speedup, args.lockstep, config["loop"]["rt_priority"]), on_output)
    flight_log.check()  # before the first period: an ARM is judged with the log directory's state
    daemon.parameters = ParameterService(daemon, store)
    endpoint = VehicleEndpoint(daemon, config["links"]["mavlink"], config["links"]["sysid"], mission_store,
                               Path(config["signing"]["key_path"]), config["signing"]["require"],
                               sensor_injection=injection_source(hub.sources) if hub is not None else None)
    endpoint.adopt_links(links)
    endpoint.recorder = flight_log
    core.sensors.on_stored = core.on_params_changed = daemon.parameters.store_soon
    log.info("fcd running: %s, %s, system %d, links %s", "SITL" if args.sitl else "hardware",
             "lockstep" if args.lockstep else f"{args.speedup:g}x real time", config["links"]["sysid"],
             ", ".join(config["links"]["mavlink"]) or "none")
    try:
        status = await daemon.run([lambda d: endpoint.run()])
    finally:
        flight_log.close()
        daemon.parameters.close()
    if isinstance(hardware, GatewayHardware):
        driver = hardware.driver
        log.info("gateway %s: %s", driver.device, ", ".join(f"{k} {v}" for k, v in driver.counters().items()))
    out = daemon.latest
    log.info("loop statistics: %s", format_loop_statistics(daemon.stats.summary()))
    log.info("exit (%s): %s, mode %s, motors stopped", daemon.exit_reason or "stopped",
             "armed" if out and out.armed else "disarmed", out.mode if out else "-")
    return status
