"""The parameter table, the store on disk and its atomic replacement."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from fcd.errors import ParameterError
from fcd.parameter_table import vehicle_parameters, vehicle_table
from fcd.params.registry import NAME_MAX_CHARS
from fcd.params.store import STORE_FORMAT, load_parameters, save_parameters

pytestmark = pytest.mark.unit


def test_every_parameter_is_declared_with_a_short_name_unit_range_and_description():
    table = vehicle_table()
    assert len(table) > 90
    for name, p in table.items():
        assert len(name) <= NAME_MAX_CHARS and name.isupper() or "_" in name
        assert p.minimum <= p.default <= p.maximum and p.description
    for required in ("LOOP_RATE_HZ", "RTL_ALT", "WP_SPEED", "FS_GCS_TIMEOUT", "VEH_MASS", "VEH_JXX", "VEH_ARM",
                     "VEH_KM", "THR_A", "WLQ_G_Q1", "WLQ_S_R4", "WHI_A_WS", "FRAME", "CTL_TYPE"):
        assert required in table


@pytest.mark.parametrize("name, value, words", [
    ("RTL_ALT", -1.0, "RTL_ALT = -1.0 is invalid: allowed a number in 0..300 m"),
    ("LOOP_RATE_HZ", 401, "LOOP_RATE_HZ = 401 is invalid: allowed an integer in 50..400 Hz"),
    ("LOOP_RATE_HZ", 100.5, "an integer"),
    ("WP_SPEED", float("nan"), "WP_SPEED = nan"),
    ("CTL_TYPE", True, "CTL_TYPE"),
    ("NO_SUCH_PARAM", 1.0, "a declared parameter name"),
])
def test_a_bad_value_is_refused_naming_the_parameter_and_nothing_changes(name, value, words):
    params = vehicle_parameters()
    before = params.values()
    with pytest.raises(ParameterError, match=words.replace("(", r"\(").replace(".", r"\.")):
        params.set(name, value)
    assert params.values() == before


def test_the_store_keeps_only_changes_and_reads_them_back(tmp_path):
    params = vehicle_parameters()
    params.set("RTL_ALT", 25.0)
    params.set("LOOP_RATE_HZ", 200)
    store = tmp_path / "params.json"
    save_parameters(params, store)
    assert json.loads(store.read_text()) == {"format": STORE_FORMAT, "values": {"LOOP_RATE_HZ": 200, "RTL_ALT": 25.0}}
    fresh = vehicle_parameters()
    report = load_parameters(store, fresh)
    assert report.loaded == 2 and not report.problems
    assert fresh.values() == params.values()


def test_a_corrupt_store_is_moved_aside_and_the_defaults_used(tmp_path):
    store = tmp_path / "params.json"
    store.write_text('{"format": "fcd-parameters/1", "values": {"RTL_ALT": 2')
    params = vehicle_parameters()
    report = load_parameters(store, params)
    assert report.moved_aside_to is not None and report.moved_aside_to.exists()
    assert "unreadable" in report.problems[0] and not store.exists()
    assert params.values() == vehicle_parameters().values()


def test_a_bad_value_in_the_store_is_skipped_alone(tmp_path):
    store = tmp_path / "params.json"
    store.write_text(json.dumps({"format": STORE_FORMAT, "values": {"RTL_ALT": 9999.0, "WP_SPEED": 3.0,
                                                                   "GONE_PARAM": 1}}))
    params = vehicle_parameters()
    report = load_parameters(store, params)
    assert report.loaded == 1 and params["WP_SPEED"] == 3.0 and params["RTL_ALT"] == 15.0
    assert len(report.problems) == 2 and any("RTL_ALT" in p for p in report.problems)


WRITER = textwrap.dedent("""
    import sys
    from fcd.parameter_table import vehicle_parameters
    from fcd.params.store import save_parameters
    params = vehicle_parameters()
    i = 0
    while True:
        i += 1
        params.set("RTL_ALT", float(i % 300))
        for n in range(1, 17):  # a store of some size, so that a kill can land mid-write
            params.set(f"WLQ_G_Q{n}", float(i % 1000) + n)
        save_parameters(params, sys.argv[1])
        if i == 1:  # one whole write is on disk: from now on a kill may land anywhere
            print("written", flush=True)
""")


@pytest.mark.e2e
def test_the_store_survives_a_kill_during_a_write(tmp_path):
    """SIGKILL a process that rewrites the store continuously: every read after finds a whole store.

    The kill lands wherever the writer happens to be (a spread of delays after its first whole
    write); what is asserted holds at every instant of a write, so the machine's speed only moves
    where the kills land.
    """
    store = tmp_path / "params.json"
    kills = 0
    for attempt in range(12):
        writer = subprocess.Popen([sys.executable, "-c", WRITER, str(store)], stdout=subprocess.PIPE, text=True)
        assert writer.stdout.readline().strip() == "written"
        time.sleep(0.013 * attempt)
        writer.send_signal(signal.SIGKILL)
        writer.wait()
        kills += 1
        assert store.exists()
        params = vehicle_parameters()
        report = load_parameters(store, params)
        assert report.moved_aside_to is None and not report.problems, report.problems
        i = params["WLQ_G_Q1"] - 1.0  # every value of one write belongs together
        assert all(params[f"WLQ_G_Q{n}"] == i + n for n in range(1, 17))
    assert kills == 12 and store.exists()
    load_parameters(store, vehicle_parameters())
    assert os.listdir(tmp_path) == ["params.json"]  # an interrupted write's temporary file is cleared
