"""Campaigns on real Dask clusters: a LocalCluster, and a scheduler and workers as processes on loopback."""

import csv
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl.campaign.engine import run_campaign
from sitl.campaign.runner import row_columns, run_job
from sitl.campaign.sampling import jobs
from sitl.campaign.spec import load_spec
from sitl.campaign.store import ResultStore

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
SPEC = """\
[campaign]
name = "tiny"
scenarios = ["althold-step"]
controllers = ["lqi", "hinf"]
designs = ["tuned"]
samples = {samples}
seed = 2
duration_s = 12.0

[uncertainty]
mass_kg = {{ relative = 0.2 }}
motor_time_constant_s = {{ low = 0.0, high = 0.04 }}
cg_offset_x_m = {{ low = -0.01, high = 0.01 }}
"""


def rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def write_spec(tmp_path, samples):
    path = tmp_path / "spec.toml"
    path.write_text(SPEC.format(samples=samples))
    return path


def test_a_local_cluster_runs_the_campaign_and_a_restart_resumes_without_loss(tmp_path):
    spec = load_spec(str(write_spec(tmp_path, 3)))
    out = tmp_path / "out"
    first = run_campaign(spec, str(out), workers=2, progress=None)
    assert (first.total_runs, first.ran, first.already_done) == (6, 6, 0)
    table = rows(first.table_path)
    assert sorted(r["run_id"] for r in table) == sorted(j.run_id for j in jobs(spec))
    assert all(r["status"] == "ok" for r in table), table
    offsets = {float(r["in_cg_offset_x_m"]) for r in table}
    assert len(offsets) == 3 and all(-0.01 <= x <= 0.01 for x in offsets)

    # An interruption: two rows kept, then a torn line from a write cut short.
    lines = Path(first.table_path).read_text().splitlines(keepends=True)
    Path(first.table_path).write_text("".join(lines[:3]) + lines[3][:25])
    kept = {r["run_id"]: r for r in rows(first.table_path)[:2]}
    again = run_campaign(spec, str(out), workers=2, progress=None)
    assert (again.already_done, again.ran) == (2, 4)
    table = rows(again.table_path)
    assert len(table) == 6 and len({r["run_id"] for r in table}) == 6
    for r in table:
        if r["run_id"] in kept:
            assert r == kept[r["run_id"]]
    # Runs are reproducible: the re-run rows equal the first ones but for their wall time.
    first_rows = {r["run_id"]: r for r in table}
    for r in table:
        assert {k: v for k, v in r.items() if k != "wall_s"} == \
               {k: v for k, v in first_rows[r["run_id"]].items() if k != "wall_s"}


def test_a_run_through_the_engine_gives_the_row_of_the_same_run_called_directly(tmp_path):
    spec = load_spec(str(write_spec(tmp_path, 1)))
    engine = run_campaign(spec, str(tmp_path / "engine"), workers=1, progress=None)
    all_jobs = jobs(spec)
    with ResultStore(str(tmp_path / "direct"), spec.name, row_columns([n for n, _ in all_jobs[0].inputs]),
                     spec.token) as store:
        for job in all_jobs:
            store.write(run_job(job))
        direct_path = store.path

    def without_wall_time(path):
        return {r["run_id"]: {k: v for k, v in r.items() if k != "wall_s"} for r in rows(path)}

    assert without_wall_time(engine.table_path) == without_wall_time(direct_path)
    assert len(without_wall_time(direct_path)) == 2


def test_a_restart_with_another_spec_is_refused(tmp_path, capsys):
    from fcd.cli import main

    out = tmp_path / "out"
    spec = load_spec(str(write_spec(tmp_path, 1)))
    run_campaign(spec, str(out), workers=1, progress=None,
                 task=lambda job: {"run_id": job.run_id, "status": "ok"})
    other = write_spec(tmp_path, 2)
    assert main(["campaign", str(other), "--out", str(out)]) == 2
    assert "another spec" in capsys.readouterr().err


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(args):
    return subprocess.Popen([str(BIN / "dask"), *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def wait_until(condition, what: str, timeout_s: float = 240.0) -> None:
    """Poll ``condition()`` until it holds; only a hang reaches the timeout."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout_s} s: {what}"
        time.sleep(0.05)


def test_an_external_cluster_survives_a_worker_killed_mid_campaign(tmp_path):
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    worker_args = [address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"]
    procs = [start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"])]
    campaign = None
    try:
        procs += [start(["worker", *worker_args]), start(["worker", *worker_args])]
        victim = procs[1]
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=90)
            victim_address = next(w for w, pid in client.run(os.getpid).items() if pid == victim.pid)
        # The victim is frozen before the campaign starts: the runs the scheduler hands it stay in its
        # hands until it is killed, so that however fast the machine, the campaign cannot end first.
        os.kill(victim.pid, signal.SIGSTOP)
        spec_path = write_spec(tmp_path, 5)
        out = tmp_path / "out"
        table = out / "tiny.csv"
        campaign = subprocess.Popen([str(BIN / "fcd"), "campaign", str(spec_path), "--scheduler", address,
                                     "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True, start_new_session=True)

        def running():
            assert campaign.poll() is None, campaign.communicate()
            return True

        with Client(address, timeout=60) as client:
            wait_until(lambda: running() and any(str(k).startswith("campaign-")
                                                 for k in client.processing().get(victim_address, ())),
                       "a run handed to the victim")
        # The other worker writes rows meanwhile; the victim dies mid-campaign, holding its runs.
        wait_until(lambda: running() and table.exists() and len(rows(table)) >= 1, "a first row")
        stop(victim)
        stdout, stderr = campaign.communicate(timeout=240)
        assert campaign.returncode == 0, stderr
        assert "10 runs" in stdout
        assert "runs done" in stderr and "left" in stderr
        table_rows = rows(table)
        ids = [r["run_id"] for r in table_rows]
        assert len(ids) == 10 and len(set(ids)) == 10
        assert all(r["status"] == "ok" for r in table_rows)
    finally:
        if campaign is not None and campaign.poll() is None:
            os.killpg(campaign.pid, signal.SIGKILL)
            campaign.wait(timeout=30)
        for proc in reversed(procs):
            stop(proc)
