"""The daemon's configuration file (TOML, read with the standard library's tomllib).

Every key has a default, so no file is needed; ``fcd run --print-config`` prints
the effective configuration.  An unknown key, a wrong type or an impossible value
raises :class:`ConfigError` naming the key, and ``fcd run`` exits with status 2
and that one line.  The ``[sitl]`` names of profiles and gateways are sitl's: ``fcd run``
checks them against its tables (:func:`sitl.vehicle.check_sitl_config`), so that this
module, like the rest of the daemon, does not import sitl.

Sections and keys (defaults in :data:`DEFAULTS`):

``[links]`` ``mavlink``: MAVLink link strings (``udpout:HOST:PORT``, ``udpin:HOST:PORT``,
``tcpin:HOST:PORT``, ``tcp:HOST:PORT``, ``serial:DEVICE:BAUD``, and MAVProxy's ``udp:HOST:PORT``
and ``HOST:PORT`` for udpout: :mod:`fcd.mavlink.link_spec`); ``sysid`` (1..255).  With ``--sitl``
and no links here, :func:`sitl_links` (``fcd run --instance`` offsets their ports).
``[gateway]`` ``port`` (serial device of the ESC gateway), ``baud``.
``[sensors]`` ``source``: ``sitl`` (the built-in plant, with ``--sitl``) or ``hardware`` (the sources
below, without ``--sitl``); ``attitude``: ``rotation-vector`` (the hardware's fused attitude: a phone's
rotation-vector sensor, or SITL's model of it) or ``ahrs`` (fcd's AHRS from gyro, accelerometer and
magnetometer, :mod:`fcd.estimation.ahrs`); ``stuck_check``: a sample repeated for ``SENS_STUCK_S`` is a
stuck sensor; ``injection``: take the sensors a companion or an external simulator sends over MAVLink
(:mod:`fcd.sensors.injection`; hardware, or SITL through ``iio-gpsd``); ``injection_position``: what an
injected ATT_POS_MOCAP or VISION_POSITION_ESTIMATE is: ``ignore``, or ``as-gnss`` (its frame's origin is
home: a fix for the filter).  Per source (docs/sensors.md):
``[sensors.iio]`` ``devices`` (IIO ``name`` values, ``[]``: no IIO), ``root``, ``dev_root``, ``rotation``
(board to body: ``none``, ``yaw90``, ``roll180``, ... or a matrix ``"a, b, c; d, e, f; g, h, i"``),
``sampling_frequency_hz`` (0: leave the driver's), ``buffered`` (``auto``: the character device where
there is one; ``no``: sysfs only).
``[sensors.gnss]`` ``kind`` (``gpsd``, ``nmea``, ``ubx`` or ``none``), ``host``, ``port`` (gpsd),
``device``, ``baud`` (a serial receiver).
``[sensors.ahrs]`` ``accel_gain``, ``mag_gain``, ``bias_gain``, ``declination_deg``,
``gyro_cal_at_start``.
``[sitl]`` ``noise`` (a profile of :mod:`sitl.sensors.noise`), ``seed``, ``sensor_path``: ``models`` (the
plant's samples straight to the core) or ``iio-gpsd`` (the plant writes an IIO tree and NMEA to a gpsd,
and the daemon reads them through ``[sensors.iio]`` and gpsd like real hardware), ``gateway``: the simulated ESC
gateway the motors go through (:data:`sitl.vehicle.GATEWAYS`: ``emulated``, the default, the
Python emulator on a pty in simulated time; ``simavr`` the real sketch on a simulated MCU and
``emulator-process`` the emulator in its own process, both in real time; ``serial`` the real
gateway at ``[gateway] port`` on the bench, in real time; ``in-process`` no serial link at
all); ``vehicle``: a ``[vehicle]`` file (:func:`fcd.models.vehicle.load_vehicle`) the plant flies
in place of the configured vehicle, which the controllers are still designed for (a build the
user has not measured: its mass, CG offset, motors); empty: the configured vehicle;
``heading_deg``: where the simulated vehicle's nose points at start, clockwise from North (0..360;
the default 90 is East, the thesis's start).  Only ``serial`` uses ``[gateway] port``: the
simulated gateways make their own pty.
``[logs]`` ``directory``, ``level``, ``max_files`` (flight logs kept), ``max_bytes`` (per log).
``[params]`` ``path``: the parameter store.
``[mission]`` ``path``: the mission store (the last accepted upload, kept across restarts); the
geofence and the rally points are kept beside it (``mission.fence.json``, ``mission.rally.json``).
``[signing]`` ``key_path``: the MAVLink 2 signing key SETUP_SIGNING stores (mode 0600); ``require``:
drop unsigned and replayed messages once a key exists (RADIO_STATUS excepted).

The four paths above default to ``""``: the daemon's state directory, found when it
starts (:func:`state_paths`), so that ``--print-config`` writes no machine's path into a
config file.

``[home]`` ``lat_deg``, ``lon_deg``, ``alt_amsl_m``: origin of the local frame (and SITL's start).
``[vehicle]`` ``frame``: ``X`` or ``+`` (sets ``FRAME`` at start).
``[loop]`` ``rt_priority``: SCHED_FIFO priority of the control thread (1..99; 0: an
ordinary thread); refused by the kernel without CAP_SYS_NICE or ``LimitRTPRIO=``,
which the daemon reports and flies on.
"""

from __future__ import annotations

import copy
import math
import os
import tomllib
from pathlib import Path

from fcd.geodesy.projection import THESIS_HOME

__all__ = ["ConfigError", "DEFAULTS", "load_config", "format_config", "state_paths", "STATE_PATHS", "SITL_LINKS",
           "sitl_links", "BAUD_RATES", "GNSS_KINDS", "SITL_SENSOR_PATHS", "SENSOR_SOURCES"]

BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 250000, 460800, 500000, 921600, 1000000, 2000000)
#: The links of ``--sitl`` when the config names none, as the common simulators open them: (kind, port of
#: instance 0, step per instance).  ArduPilot's SITL (``sim_vehicle.py -I N``): a ground station on UDP
#: 14550 + 10 N, a TCP server on 5760 + 10 N; PX4's: the offboard API (MAVSDK's default) on UDP 14540 + N.
_SITL_PORTS = (("udpout", 14550, 10), ("udpout", 14540, 1), ("tcpin", 5760, 10))


def sitl_links(instance: int = 0) -> list[str]:
    """The default links of SITL instance ``instance`` (``fcd run --sitl --instance N``), on the loopback.

    Examples
    --------
    >>> sitl_links(1)
    ['udpout:127.0.0.1:14560', 'udpout:127.0.0.1:14541', 'tcpin:127.0.0.1:5770']
    """
    return [f"{kind}:127.0.0.1:{port + step * instance}" for kind, port, step in _SITL_PORTS]


#: The links of ``fcd run --sitl`` (instance 0) when the config names none.
SITL_LINKS = sitl_links(0)
SENSOR_SOURCES = ("sitl", "hardware")
ATTITUDE_SOURCES = ("rotation-vector", "ahrs")
GNSS_KINDS = ("gpsd", "nmea", "ubx", "none")
SITL_SENSOR_PATHS = ("models", "iio-gpsd")
LOG_LEVELS = ("debug", "info", "warning", "error")


DEFAULTS: dict[str, dict] = {
    "links": {"mavlink": [], "sysid": 1},
    "gateway": {"port": "/dev/ttyACM0", "baud": 115200},
    "sensors": {"source": "sitl", "attitude": "rotation-vector", "stuck_check": True, "injection": False,
                "injection_position": "ignore",
                "iio": {"devices": [], "root": "/sys/bus/iio/devices", "dev_root": "/dev", "rotation": "none",
                        "sampling_frequency_hz": 200.0, "buffered": "auto"},
                "gnss": {"kind": "none", "host": "127.0.0.1", "port": 2947, "device": "/dev/ttyACM1",
                         "baud": 9600},
                "ahrs": {"accel_gain": 0.05, "mag_gain": 0.5, "bias_gain": 0.005, "declination_deg": 0.0,
                         "gyro_cal_at_start": True}},
    "sitl": {"noise": "ideal", "seed": 0, "sensor_path": "models", "gateway": "emulated", "vehicle": "",
             "heading_deg": 90.0},
    "logs": {"directory": "", "level": "info", "max_files": 20, "max_bytes": 64_000_000},
    "params": {"path": ""},
    "mission": {"path": ""},
    "signing": {"key_path": "", "require": False},
    "home": {"lat_deg": THESIS_HOME.lat_deg, "lon_deg": THESIS_HOME.lon_deg, "alt_amsl_m": THESIS_HOME.alt_amsl_m},
    "vehicle": {"frame": "X"},
    "loop": {"rt_priority": 20},
}


#: The paths that default to the state directory: (section, key) -> the name in it (``logs``: see state_paths).
STATE_PATHS = {("logs", "directory"): "logs", ("params", "path"): "params.json",
               ("mission", "path"): "mission.json", ("signing", "key_path"): "signing.key"}


def state_paths(config: dict, environ=os.environ) -> dict:
    """``config`` with every empty path of :data:`STATE_PATHS` resolved for this process.

    The state directory is systemd's ``$STATE_DIRECTORY`` (``StateDirectory=``; the
    first of several), else ``$XDG_STATE_HOME/fcd``, else ``~/.local/state/fcd``; the
    flight logs go to ``$LOGS_DIRECTORY`` (``LogsDirectory=``) when it is set, else to
    ``logs`` in the state directory.  A path the config names is kept as it is.

    Examples
    --------
    >>> paths = state_paths(load_config(), {"STATE_DIRECTORY": "/var/lib/fcd", "LOGS_DIRECTORY": "/var/log/fcd"})
    >>> paths["params"]["path"], paths["logs"]["directory"]
    ('/var/lib/fcd/params.json', '/var/log/fcd')
    """
    state = (environ.get("STATE_DIRECTORY") or "").split(":")[0] or os.path.join(
        environ.get("XDG_STATE_HOME") or os.path.join(environ.get("HOME") or os.path.expanduser("~"), ".local", "state"), "fcd")
    logs = (environ.get("LOGS_DIRECTORY") or "").split(":")[0] or os.path.join(state, "logs")
    resolved = copy.deepcopy(config)
    for (section, key), name in STATE_PATHS.items():
        if not resolved[section][key]:
            resolved[section][key] = logs if name == "logs" else os.path.join(state, name)
    return resolved


class ConfigError(ValueError):
    """A bad configuration: ``key`` (``section.name``) and what is wrong."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"config: {key}: {problem}")
        self.key = key


def _check_link(key: str, link: str) -> None:
    from fcd.mavlink.link_spec import parse_link

    try:
        spec = parse_link(link)
    except ValueError as error:
        raise ConfigError(key, str(error)) from None
    if spec.kind == "serial" and spec.port not in BAUD_RATES:
        raise ConfigError(key, f"{link!r}: {spec.port} is not a standard baud rate ({', '.join(map(str, BAUD_RATES))})")


def _validate(config: dict) -> None:
    # [sitl] noise and gateway name sitl's own tables: fcd run checks them (sitl.vehicle.check_sitl_config).
    def number(key, value, lo, hi, integer=False):
        kinds = (int,) if integer else (int, float)
        if isinstance(value, bool) or not isinstance(value, kinds) or not math.isfinite(value) \
                or not lo <= value <= hi:
            kind = "an integer" if integer else "a number"
            raise ConfigError(key, f"{value!r} must be {kind} in {lo}..{hi}")

    links = config["links"]["mavlink"]
    for i, link in enumerate(links):
        _check_link(f"links.mavlink[{i}]", link)
    number("links.sysid", config["links"]["sysid"], 1, 255, integer=True)
    if config["gateway"]["baud"] not in BAUD_RATES or isinstance(config["gateway"]["baud"], bool):
        raise ConfigError("gateway.baud", f"{config['gateway']['baud']!r} is not one of {BAUD_RATES}")
    _validate_sensors(config, number)
    if config["sitl"]["sensor_path"] not in SITL_SENSOR_PATHS:
        raise ConfigError("sitl.sensor_path", f"{config['sitl']['sensor_path']!r}: one of {', '.join(SITL_SENSOR_PATHS)}")
    number("sitl.seed", config["sitl"]["seed"], 0, 2**32 - 1, integer=True)
    number("sitl.heading_deg", config["sitl"]["heading_deg"], 0, 360)
    number("loop.rt_priority", config["loop"]["rt_priority"], 0, 99, integer=True)
    if config["sitl"]["vehicle"]:
        from fcd.errors import ParameterError
        from fcd.models.vehicle import load_vehicle

        try:
            load_vehicle(config["sitl"]["vehicle"])
        except ParameterError as error:
            raise ConfigError("sitl.vehicle", str(error)) from None
    if config["logs"]["level"] not in LOG_LEVELS:
        raise ConfigError("logs.level", f"{config['logs']['level']!r}: one of {', '.join(LOG_LEVELS)}")
    number("logs.max_files", config["logs"]["max_files"], 1, 10000, integer=True)
    number("logs.max_bytes", config["logs"]["max_bytes"], 100_000, 2**40, integer=True)
    number("home.lat_deg", config["home"]["lat_deg"], -90, 90)
    number("home.lon_deg", config["home"]["lon_deg"], -180, 180)
    number("home.alt_amsl_m", config["home"]["alt_amsl_m"], -500, 9000)
    if config["vehicle"]["frame"] not in ("X", "+"):
        raise ConfigError("vehicle.frame", f"{config['vehicle']['frame']!r} must be 'X' or '+'")


def _validate_sensors(config: dict, number) -> None:
    from fcd.sensors.iio import rotation_matrix

    sensors = config["sensors"]
    if sensors["source"] not in SENSOR_SOURCES:
        raise ConfigError("sensors.source", f"{sensors['source']!r}: one of {', '.join(SENSOR_SOURCES)}")
    if sensors["attitude"] not in ATTITUDE_SOURCES:
        raise ConfigError("sensors.attitude", f"{sensors['attitude']!r}: one of {', '.join(ATTITUDE_SOURCES)}")
    if sensors["injection_position"] not in ("ignore", "as-gnss"):
        raise ConfigError("sensors.injection_position", f"{sensors['injection_position']!r}: 'ignore' or 'as-gnss'")
    iio = sensors["iio"]
    for i, name in enumerate(iio["devices"]):
        if not name or "/" in name:
            raise ConfigError(f"sensors.iio.devices[{i}]", f"{name!r} is not an IIO device name")
    for key in ("root", "dev_root"):
        if not iio[key].startswith("/"):
            raise ConfigError(f"sensors.iio.{key}", f"{iio[key]!r} must be an absolute path")
    try:
        rotation_matrix(iio["rotation"])
    except ValueError as error:
        raise ConfigError("sensors.iio.rotation", str(error)) from None
    number("sensors.iio.sampling_frequency_hz", iio["sampling_frequency_hz"], 0, 8000)
    if iio["buffered"] not in ("auto", "no"):
        raise ConfigError("sensors.iio.buffered", f"{iio['buffered']!r}: 'auto' or 'no'")
    gnss = sensors["gnss"]
    if gnss["kind"] not in GNSS_KINDS:
        raise ConfigError("sensors.gnss.kind", f"{gnss['kind']!r}: one of {', '.join(GNSS_KINDS)}")
    if not gnss["host"]:
        raise ConfigError("sensors.gnss.host", "must not be empty")
    number("sensors.gnss.port", gnss["port"], 1, 65535, integer=True)
    if gnss["baud"] not in (4800,) + BAUD_RATES or isinstance(gnss["baud"], bool):
        raise ConfigError("sensors.gnss.baud", f"{gnss['baud']!r} is not a standard baud rate")
    ahrs = sensors["ahrs"]
    for key, high in (("accel_gain", 20.0), ("mag_gain", 20.0), ("bias_gain", 5.0)):
        number(f"sensors.ahrs.{key}", ahrs[key], 0.0, high)
    number("sensors.ahrs.declination_deg", ahrs["declination_deg"], -180.0, 180.0)
    if sensors["injection"] and sensors["source"] == "sitl" and config["sitl"]["sensor_path"] == "models":
        raise ConfigError("sensors.injection", "needs source = 'hardware', or [sitl] sensor_path = 'iio-gpsd'")
    if sensors["source"] == "hardware":
        if not iio["devices"]:
            raise ConfigError("sensors.iio.devices", "a hardware source needs at least one IIO device")
        if sensors["attitude"] == "rotation-vector":
            raise ConfigError("sensors.attitude", "no hardware source delivers a rotation vector: use 'ahrs'")


def _merge(section: str, defaults: dict, values: dict, into: dict) -> None:
    """Check ``values`` against ``defaults`` key by key (nested tables too) and store them in ``into``."""
    for key, value in values.items():
        name = f"{section}.{key}"
        if key not in defaults:
            raise ConfigError(name, f"unknown key; keys: {', '.join(defaults)}")
        default = defaults[key]
        expected = type(default)
        if expected is dict:
            if not isinstance(value, dict):
                raise ConfigError(name, "must be a table")
            _merge(name, default, value, into[key])
            continue
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, expected) or isinstance(value, bool) != isinstance(default, bool):
            raise ConfigError(name, f"{value!r} must be of type {expected.__name__}")
        if expected is list and not all(isinstance(v, str) for v in value):
            raise ConfigError(name, "must be a list of strings")
        into[key] = value


def load_config(path: str | Path | None = None, sitl: bool = False, overrides: dict | None = None,
                instance: int = 0, extra_links=()) -> dict:
    """The effective configuration: defaults, overridden by the file at ``path``, then by ``overrides``.

    Parameters
    ----------
    path : str or Path, optional
        The TOML file (none: the defaults).
    sitl : bool
        ``--sitl``: with no links in the file, the default links of SITL ``instance`` (:func:`sitl_links`).
    overrides : dict, optional
        Sections of keys set on the command line (``{"home": {"lat_deg": ...}}``), checked as the file's.
    instance : int
        The SITL instance whose default links ``sitl`` takes.
    extra_links : sequence of str
        Links added to the others (``fcd run --out``).

    Raises
    ------
    ConfigError
        Naming the first bad key.
    """
    config = copy.deepcopy(DEFAULTS)
    if path is not None:
        try:
            with open(path, "rb") as f:
                document = tomllib.load(f)
        except OSError as error:
            raise ConfigError("file", f"cannot read {path}: {error.strerror}") from None
        except tomllib.TOMLDecodeError as error:
            raise ConfigError("file", f"{path} is not valid TOML ({error})") from None
        for section, values in document.items():
            if section not in DEFAULTS:
                raise ConfigError(section, f"unknown section; sections: {', '.join(DEFAULTS)}")
            if not isinstance(values, dict):
                raise ConfigError(section, "must be a table")
            _merge(section, DEFAULTS[section], values, config[section])
    for section, values in (overrides or {}).items():
        _merge(section, DEFAULTS[section], values, config[section])
    if sitl and not config["links"]["mavlink"]:
        config["links"]["mavlink"] = sitl_links(instance)
    config["links"]["mavlink"] = config["links"]["mavlink"] + list(extra_links)
    _validate(config)
    return config


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def format_config(config: dict) -> str:
    """The configuration as TOML that :func:`load_config` reads back unchanged."""
    lines = []

    def table(name: str, values: dict) -> None:
        lines.append(f"[{name}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in values.items() if not isinstance(value, dict))
        lines.append("")
        for key, value in values.items():
            if isinstance(value, dict):
                table(f"{name}.{key}", value)

    for section, values in config.items():
        table(section, values)
    return "\n".join(lines)
