"""Benchmark ``campaign``: robustness-campaign throughput on Dask, against calling the simulation directly.

The same runs (``althold-step``, 60 s or ``--seconds``, perturbed mass and motor lag) are flown
directly, one after another (:func:`sitl.campaign.runner.run_job`, the reference), and
through :func:`sitl.campaign.engine.run_campaign` on the engine's own local cluster
(:func:`sitl.campaign.engine.local_cluster`) of 1 and of 2 workers.

The direct runs are flown in a process of their own started with the environment Dask's
nanny gives its workers (``distributed.nanny.pre-spawn-environ``: one BLAS and OpenMP
thread), so that both sides use the same libraries the same way and the overhead is the
engine's alone.  In a process with OpenBLAS's default threads, the runs also keep a second
core busy (about 0.1 s of CPU per 0.5 s run, docs/robustness.md).

Every process first flies the warm-up, one 2 s run of each controller (imports, numba's
kernels, both designs); that and the cluster's start are the campaign's one-time cost,
reported as ``worker_start_s`` and excluded from the rates.  Everything a campaign pays
per run is timed: each engine figure is the wall time of whole ``run_campaign`` calls
(client, submission, scheduling, serialization, the table's fsynced rows).  There are
``ROUNDS`` rounds, each of one sample (its two runs, LQI and H-infinity) flown directly
and as a whole 1-worker campaign, directly first in even rounds and the campaign first in
odd ones, so that a machine whose speed drifts, or that runs the second of two alike
faster or slower, slows both sides alike; a campaign's fixed costs (connecting, opening
the table, about 0.05 s) are then charged to two runs, more than a longer campaign pays.
The 2-worker figure is one campaign of all the rounds' samples.  Scaling efficiency is
``rate_2 / (2 rate_1)``.  The engine's overhead per run is the median over the rounds of
``(t_campaign - t_direct) / t_direct`` (``engine_overhead``): one round's figure moves by
10 % and more with the other jobs of a shared machine, which a median of paired rounds
does not follow; ``engine_overhead_pooled`` is the same from the rounds' sums.

``engine_cpu_overhead`` moves less than the wall times: the CPU time of the 1-worker
campaigns (this process, which holds the client, the scheduler and the nanny, and the
worker) against that of the direct runs.  The load averages are reported too.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import statistics
import tempfile
import time
from typing import Iterator

from bench.registry import benchmark

#: Issue 9's targets: scaling efficiency from 1 to 2 workers, engine overhead per run.
TARGET_SCALING = 0.80
TARGET_OVERHEAD = 0.05

#: Rounds of one direct batch and one 1-worker campaign, each of one sample (two runs).
ROUNDS = 8


def _spec(samples: int, duration_s: float | None, name: str, seed: int = 1):
    from sitl.campaign.spec import parse_spec

    return parse_spec({"campaign": {"name": name, "scenarios": ["althold-step"], "controllers": ["lqi", "hinf"],
                                    "designs": ["tuned"], "samples": samples, "seed": seed,
                                    **({} if duration_s is None else {"duration_s": duration_s})},
                       "uncertainty": {"mass_kg": {"relative": 0.2},
                                       "motor_time_constant_s": {"low": 0.0, "high": 0.04}}})


def _warm_up_jobs():
    from sitl.campaign.sampling import jobs

    return jobs(_spec(1, 2.0, "warm-up"))


def _fly_all(batch) -> tuple[float, float]:
    """Fly ``batch`` one after another; return the wall time and this process's CPU time [s]."""
    from sitl.campaign.runner import run_job

    wall_s, cpu_s = time.perf_counter(), time.process_time()
    for job in batch:
        run_job(job)
    return time.perf_counter() - wall_s, time.process_time() - cpu_s


@contextlib.contextmanager
def _direct_process() -> Iterator[concurrent.futures.Executor]:
    """One warmed-up process with the workers' environment, for the direct runs."""
    import dask
    import distributed  # noqa: F401  (loads Dask's distributed.* settings)

    environ = {k: str(v) for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items()}
    saved = {k: os.environ.get(k) for k in environ}
    os.environ.update(environ)
    try:
        with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            pool.submit(_fly_all, _warm_up_jobs()).result()
            yield pool
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextlib.contextmanager
def _warm_cluster(workers: int):
    """The engine's local cluster of ``workers``, each worker warmed up; yields it, a client and its start time [s]."""
    from distributed import Client

    from sitl.campaign.engine import local_cluster
    from sitl.campaign.runner import run_job

    start = time.perf_counter()
    with local_cluster(workers) as cluster, Client(cluster) as client:
        client.wait_for_workers(workers)
        for address in client.scheduler_info()["workers"]:
            client.gather([client.submit(run_job, job, workers=[address], pure=False) for job in _warm_up_jobs()])
        yield cluster, client, time.perf_counter() - start


def _cpu_s(client) -> float:
    """CPU time used so far by this process and every worker process [s].

    This process holds the client, the table, and the local cluster's scheduler and nannies.
    """
    return time.process_time() + sum(client.run(time.process_time).values())


def _campaign(spec, cluster, client) -> tuple[float, float]:
    """Wall time of one whole campaign of ``spec`` on ``cluster``, and the CPU time it took [s]."""
    from sitl.campaign.engine import run_campaign

    with tempfile.TemporaryDirectory() as out:
        cpu_s = _cpu_s(client)
        start = time.perf_counter()
        outcome = run_campaign(spec, out, scheduler=cluster.scheduler_address, progress=None)
        wall_s = time.perf_counter() - start
        cpu_s = _cpu_s(client) - cpu_s
    assert outcome.ran == outcome.total_runs, outcome
    return wall_s, cpu_s


@benchmark("campaign", "robustness campaign runs/s on a local Dask cluster of 1 and 2 workers, "
                       "scaling efficiency and engine overhead per run against direct calls")
def run(seconds: float | None = None) -> dict:
    from sitl.campaign.sampling import jobs

    duration_s = None if seconds is None else max(11.0, seconds)
    rounds = [_spec(1, duration_s, f"bench-{k}", seed=k + 1) for k in range(ROUNDS)]
    runs = sum(len(jobs(spec)) for spec in rounds)
    load_before = os.getloadavg()[0]
    direct, engine_1 = [], []  # per round: wall, CPU [s]
    with _direct_process() as pool, _warm_cluster(1) as (cluster, client, start_s):
        for k, spec in enumerate(rounds):
            if k % 2:
                engine_1.append(_campaign(spec, cluster, client))
            direct.append(pool.submit(_fly_all, jobs(spec)).result())
            if not k % 2:
                engine_1.append(_campaign(spec, cluster, client))
    with _warm_cluster(2) as (cluster, client, _):
        engine_2_s, _ = _campaign(_spec(runs // 2, duration_s, "bench"), cluster, client)
    direct_wall_s, direct_cpu_s = (sum(column) for column in zip(*direct))
    engine_wall_s, engine_cpu_s = (sum(column) for column in zip(*engine_1))
    direct_s_per_run = direct_wall_s / runs
    rate_1 = runs / engine_wall_s
    rate_2 = runs / engine_2_s
    scaling = rate_2 / (2.0 * rate_1)
    by_round = [(e[0] - d[0]) / d[0] for d, e in zip(direct, engine_1)]
    overhead = statistics.median(by_round)
    return {"runs": runs, "rounds": ROUNDS, "sim_s_per_run": duration_s or 60.0,
            "direct_s_per_run": direct_s_per_run, "runs_per_s_1_worker": rate_1, "runs_per_s_2_workers": rate_2,
            "worker_start_s": start_s, "scaling_efficiency": scaling, "engine_overhead": overhead,
            "engine_overhead_pooled": (engine_wall_s - direct_wall_s) / direct_wall_s,
            "engine_overhead_by_round": [round(r, 3) for r in by_round],
            "direct_cpu_s_per_run": direct_cpu_s / runs,
            "engine_cpu_overhead": (engine_cpu_s - direct_cpu_s) / direct_cpu_s,
            "load_avg_1min_before": load_before, "load_avg_1min_after": os.getloadavg()[0],
            "target_scaling": TARGET_SCALING, "target_overhead": TARGET_OVERHEAD,
            "met": bool(scaling >= TARGET_SCALING and overhead <= TARGET_OVERHEAD)}
