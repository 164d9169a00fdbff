"""Benchmark ``campaign``: robustness-campaign throughput on Dask, against calling the simulation directly.

The same runs (``althold-step``, 60 s or ``--seconds``, perturbed mass and motor lag) are flown
three ways: one after another in this process (:func:`sitl.campaign.runner.run_job`,
the reference), and through :func:`sitl.campaign.engine.run_campaign` on a local
cluster of 1 and of 2 worker processes, started and warmed up (kernels loaded)
before the clock starts, so the figures are the steady state of a long campaign.
Scaling efficiency is ``rate_2 / (2 rate_1)``; the engine's overhead per run is
``(1 / rate_1 - t_direct) / t_direct``.
"""

from __future__ import annotations

import tempfile
import time

from bench.registry import benchmark

#: Issue 9's targets: scaling efficiency from 1 to 2 workers, engine overhead per run.
TARGET_SCALING = 0.80
TARGET_OVERHEAD = 0.05


def _spec(samples: int, duration_s: float | None, name: str):
    from sitl.campaign.spec import parse_spec

    return parse_spec({"campaign": {"name": name, "scenarios": ["althold-step"], "controllers": ["lqi", "hinf"],
                                    "designs": ["tuned"], "samples": samples, "seed": 1,
                                    **({} if duration_s is None else {"duration_s": duration_s})},
                       "uncertainty": {"mass_kg": {"relative": 0.2},
                                       "motor_time_constant_s": {"low": 0.0, "high": 0.04}}})


def _engine_rate(spec, workers: int) -> float:
    from distributed import Client, LocalCluster

    from sitl.campaign.engine import run_campaign
    from sitl.campaign.runner import run_job
    from sitl.campaign.sampling import jobs

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        for warm in jobs(_spec(1, 2.0, "warm-up")):   # every worker loads the kernels and both designs first
            client.run(run_job, warm)
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            outcome = run_campaign(spec, out, scheduler=cluster.scheduler_address, progress=None)
            wall = time.perf_counter() - t0
    return outcome.ran / wall


@benchmark("campaign", "robustness campaign runs/s on a local Dask cluster of 1 and 2 workers, "
                       "scaling efficiency and engine overhead per run against direct calls")
def run(seconds: float | None = None) -> dict:
    from sitl.campaign.runner import run_job
    from sitl.campaign.sampling import jobs

    duration_s = None if seconds is None else max(11.0, seconds)
    spec = _spec(5, duration_s, "bench")
    all_jobs = jobs(spec)
    for warm in jobs(_spec(1, 2.0, "warm-up")):
        run_job(warm)
    t0 = time.perf_counter()
    for job in all_jobs:
        run_job(job)
    direct_s = (time.perf_counter() - t0) / len(all_jobs)
    rate_1 = _engine_rate(spec, 1)
    rate_2 = _engine_rate(spec, 2)
    scaling = rate_2 / (2.0 * rate_1)
    overhead = (1.0 / rate_1 - direct_s) / direct_s
    return {"runs": len(all_jobs), "sim_s_per_run": duration_s or 60.0, "direct_s_per_run": direct_s,
            "runs_per_s_1_worker": rate_1, "runs_per_s_2_workers": rate_2, "scaling_efficiency": scaling,
            "engine_overhead": overhead, "target_scaling": TARGET_SCALING, "target_overhead": TARGET_OVERHEAD,
            "met": bool(scaling >= TARGET_SCALING and overhead <= TARGET_OVERHEAD)}
