"""``fcd run``'s configuration: defaults, overrides, and a one-line refusal naming the bad key."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from fcd.daemon.config import DEFAULTS, SITL_LINKS, STATE_PATHS, ConfigError, format_config, load_config, state_paths

pytestmark = pytest.mark.e2e


def _fcd(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "fcd", *args], capture_output=True, text=True, timeout=120, **kwargs)


def test_print_config_shows_every_default_and_reads_back_unchanged(tmp_path):
    result = _fcd("run", "--sitl", "--print-config")
    assert result.returncode == 0
    for section in DEFAULTS:
        assert f"[{section}]" in result.stdout
    path = tmp_path / "effective.toml"
    path.write_text(result.stdout)
    assert load_config(path) == load_config(None, sitl=True)
    assert load_config(None, sitl=True)["links"]["mavlink"] == SITL_LINKS


@pytest.mark.unit
def test_a_file_overrides_the_defaults(tmp_path):
    path = tmp_path / "fcd.toml"
    path.write_text('[links]\nmavlink = ["udpin:0.0.0.0:14551"]\n[home]\nlat_deg = 45\n[vehicle]\nframe = "+"\n')
    config = load_config(path, sitl=True)
    assert config["links"]["mavlink"] == ["udpin:0.0.0.0:14551"]
    assert config["home"]["lat_deg"] == 45.0 and config["vehicle"]["frame"] == "+"
    assert "lat_deg = 45.0" in format_config(config)


@pytest.mark.unit
@pytest.mark.parametrize("text, key", [
    ("[links]\nmavlnk = []\n", "links.mavlnk: unknown key"),
    ("[radio]\nx = 1\n", "radio: unknown section"),
    ("[gateway]\nbaud = \"fast\"\n", "gateway.baud: 'fast' must be of type int"),
    ("[gateway]\nbaud = 12345\n", "gateway.baud: 12345 is not one of"),
    ("[home]\nlat_deg = 91.0\n", "home.lat_deg: 91.0 must be a number in -90..90"),
    ("[links]\nmavlink = [\"udpout:localhost\"]\n", "links.mavlink[0]: 'udpout:localhost' is not udpout:HOST:PORT"),
    ("[links]\nmavlink = [\"carrier-pigeon:1\"]\n", "links.mavlink[0]"),
    ("[vehicle]\nframe = \"H\"\n", "vehicle.frame"),
    ("[sitl]\nnoise = \"loud\"\n", "sitl.noise: 'loud': one of"),
    ("[sitl]\ngateway = \"arduino\"\n", "sitl.gateway: 'arduino': one of emulated, simavr"),
    ("[sitl]\nvehicle = 3\n", "sitl.vehicle: 3 must be of type str"),
    ("[sitl]\nvehicle = \"no-such-vehicle.toml\"\n", "sitl.vehicle: vehicle file"),
    ("[logs]\nmax_files = true\n", "logs.max_files"),
    ("[loop]\nrt_priority = 100\n", "loop.rt_priority: 100 must be an integer in 0..99"),
    ("not toml at all", "file: "),
])
def test_a_bad_config_is_refused_naming_the_key(tmp_path, text, key):
    """As fcd run checks it: the config module, then sitl's own check of the [sitl] names."""
    from sitl.vehicle import check_sitl_config

    path = tmp_path / "fcd.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as refused:
        check_sitl_config(load_config(path)["sitl"])
    assert key in str(refused.value) and "\n" not in str(refused.value)


@pytest.mark.parametrize("text, key", [("[links]\nmavlnk = []\n", "config: links.mavlnk: unknown key"),
                                       ("[home]\nlat_deg = 91.0\n", "config: home.lat_deg"),
                                       ("[sitl]\nnoise = \"loud\"\n", "config: sitl.noise: 'loud': one of")])
def test_fcd_run_exits_2_with_one_line_for_a_bad_config(tmp_path, text, key):
    path = tmp_path / "fcd.toml"
    path.write_text(text)
    result = _fcd("run", "--sitl", "--config", str(path))
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and key in lines[0], result.stderr


def test_bad_command_lines_exit_2():
    assert _fcd("run", "--sitl", "--speedup", "-3").returncode == 2
    assert _fcd("run", "--lockstep").returncode == 2  # lockstep is for SITL only
    missing = _fcd("run", "--sitl", "--config", "/nonexistent/fcd.toml")
    assert missing.returncode == 2 and "cannot read" in missing.stderr


def test_a_real_time_gateway_refuses_lockstep_and_speedup(tmp_path):
    path = tmp_path / "fcd.toml"
    path.write_text('[sitl]\ngateway = "simavr"\n')
    for pacing in (["--lockstep"], ["--speedup", "5"]):
        result = _fcd("run", "--sitl", *pacing, "--config", str(path))
        assert result.returncode == 2 and "runs in real time" in result.stderr, result.stderr
    assert load_config(None, sitl=True)["sitl"]["gateway"] == "emulated"


@pytest.mark.unit
def test_a_bad_sitl_vehicle_file_is_refused_naming_its_key(tmp_path):
    vehicle = tmp_path / "quad.toml"
    vehicle.write_text("[vehicle]\nmass_kg = -1.0\n")
    path = tmp_path / "fcd.toml"
    path.write_text(f'[sitl]\nvehicle = "{vehicle}"\n')
    with pytest.raises(ConfigError) as refused:
        load_config(path)
    assert str(refused.value).startswith("config: sitl.vehicle: vehicle.mass_kg = -1.0 is invalid")


def test_print_config_writes_no_state_path_of_the_machine_it_runs_on(tmp_path):
    # As the install runs it: as root, with a home of its own; the unit's user must not inherit root's paths.
    env = {**os.environ, "HOME": str(tmp_path / "root-home"), "XDG_STATE_HOME": str(tmp_path / "xdg")}
    env.pop("STATE_DIRECTORY", None)
    printed = _fcd("run", "--print-config", env=env).stdout
    assert str(tmp_path) not in printed and ".local/state" not in printed
    for (section, key) in STATE_PATHS:
        assert load_config(None)[section][key] == ""
        assert f'[{section}]' in printed and f'{key} = ""' in printed


@pytest.mark.unit
@pytest.mark.parametrize("environ, state, logs", [
    ({"STATE_DIRECTORY": "/var/lib/fcd", "LOGS_DIRECTORY": "/var/log/fcd"}, "/var/lib/fcd", "/var/log/fcd"),
    ({"STATE_DIRECTORY": "/var/lib/fcd:/var/lib/other"}, "/var/lib/fcd", "/var/lib/fcd/logs"),
    ({"XDG_STATE_HOME": "/x/state", "HOME": "/h"}, "/x/state/fcd", "/x/state/fcd/logs"),
    ({"HOME": "/h"}, "/h/.local/state/fcd", "/h/.local/state/fcd/logs"),
])
def test_empty_paths_follow_the_service_manager_then_xdg(environ, state, logs):
    paths = state_paths(load_config(None), environ)
    assert paths["logs"]["directory"] == logs
    assert paths["params"]["path"] == f"{state}/params.json"
    assert paths["mission"]["path"] == f"{state}/mission.json"
    assert paths["signing"]["key_path"] == f"{state}/signing.key"


@pytest.mark.unit
def test_a_path_the_config_names_is_kept(tmp_path):
    path = tmp_path / "fcd.toml"
    path.write_text('[params]\npath = "/data/params.json"\n[logs]\ndirectory = "/data/logs"\n')
    paths = state_paths(load_config(path), {"STATE_DIRECTORY": "/var/lib/fcd", "LOGS_DIRECTORY": "/var/log/fcd"})
    assert paths["params"]["path"] == "/data/params.json" and paths["logs"]["directory"] == "/data/logs"
    assert paths["mission"]["path"] == "/var/lib/fcd/mission.json"
