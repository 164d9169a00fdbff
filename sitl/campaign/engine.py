"""The campaign's Dask shell: submit the runs not yet in the table, write each as it arrives.

By default a :class:`distributed.LocalCluster` of processes is started (one worker
per core, one thread each: the simulation is single-threaded and holds the GIL),
configured by :data:`CLUSTER_CONFIG`; with ``scheduler="tcp://HOST:PORT"`` the same
code runs on an existing cluster.  Each task's key is the campaign token plus the
run id, so the scheduler never runs two copies of one run; a task whose worker
dies is re-run by the scheduler, and the table de-duplicates by run id whatever
arrives.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass
from typing import Callable, Iterator, TextIO

import dask

from sitl.campaign.runner import row_columns, run_job
from sitl.campaign.sampling import jobs
from sitl.campaign.spec import CampaignSpec
from sitl.campaign.store import ResultStore

__all__ = ["CLUSTER_CONFIG", "CampaignOutcome", "format_progress", "local_cluster", "run_campaign"]

#: Dask settings of the local cluster (its scheduler, nannies and workers).  A worker's event
#: loop wakes for each of these periodic callbacks and takes the GIL from the run.  With Dask's
#: defaults (statistical profiler every 10 ms, tick every 20 ms, memory monitor every 100 ms,
#: system monitor every 500 ms) the worker process used 21 to 23 ms of CPU outside the run's
#: thread per 0.5 s run (4 %); without the profiler 11 to 15 ms; with these settings 2 to 5 ms
#: (docs/robustness.md, Benchmark).  The profiler only feeds the dashboard, which a campaign
#: does not start; the tick and the monitors keep their purpose at these intervals (the tick
#: still warns of a loop blocked for 3 s, the memory limits are still checked every second).
#: ``--scheduler`` users start their workers with the same settings as environment variables
#: (docs/robustness.md).
CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
}


@contextlib.contextmanager
def local_cluster(workers: int | None = None) -> Iterator:
    """A :class:`distributed.LocalCluster` of ``workers`` processes (default one per core), one thread each,
    no dashboard, with :data:`CLUSTER_CONFIG`."""
    from distributed import LocalCluster

    with dask.config.set(CLUSTER_CONFIG), \
            LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                         dashboard_address=None) as cluster:
        yield cluster


@dataclass(frozen=True)
class CampaignOutcome:
    """What one invocation of a campaign did."""

    table_path: str
    total_runs: int
    already_done: int
    ran: int
    failed: int
    elapsed_s: float


def format_progress(done: int, total: int, failed: int, elapsed_s: float, ran_now: int) -> str:
    """The progress line: runs done, failures and the estimated time left.

    Examples
    --------
    >>> format_progress(30, 120, 2, 60.0, 30)
    'campaign: 30/120 runs done (25%), 2 failed, 0.5 run/s, about 3 min left'
    """
    rate = ran_now / elapsed_s if elapsed_s > 0 and ran_now else 0.0
    left = total - done
    if rate > 0:
        eta_s = left / rate
        eta = f"about {eta_s / 60:.0f} min left" if eta_s >= 120 else f"about {eta_s:.0f} s left"
    else:
        eta = "time left unknown"
    return (f"campaign: {done}/{total} runs done ({100 * done // max(total, 1)}%), {failed} failed, "
            f"{rate:.1f} run/s, {eta}")


def run_campaign(spec: CampaignSpec, out_dir: str, scheduler: str | None = None, workers: int | None = None,
                 progress: TextIO | None = sys.stderr, task: Callable = run_job,
                 progress_interval_s: float = 1.0) -> CampaignOutcome:
    """Run every run of ``spec`` not yet in ``out_dir``'s table; return what was done.

    Parameters
    ----------
    spec : CampaignSpec
    out_dir : str
        Folder of the campaign's CSV table (created; reused on restart).
    scheduler : str, optional
        Address of an existing Dask scheduler; default a local cluster.
    workers : int, optional
        Local cluster size (default: one per core); ignored with ``scheduler``.
    progress : file, optional
        Where the progress line goes (None: nowhere).
    task : callable
        ``Job -> row``; :func:`sitl.campaign.runner.run_job` unless testing.
    progress_interval_s : float
        At most one progress line per this interval [s] (and a last one).
    """
    from distributed import Client, as_completed

    all_jobs = jobs(spec)
    input_names = [name for name, _ in all_jobs[0].inputs]
    store = ResultStore(out_dir, spec.name, row_columns(input_names), spec.token,
                        meta={"scenarios": spec.scenarios, "controllers": spec.controllers,
                              "designs": spec.designs, "samples": spec.samples, "seed": spec.seed,
                              "sampling": spec.sampling,
                              "uncertainty": {k: [iv.low, iv.high] for k, iv in spec.uncertainty},
                              "noise_profiles": spec.noise_profiles, "duration_s": spec.duration_s,
                              "per_part": {k: [v.low, v.high] if hasattr(v, "low") else v for k, v in spec.per_part},
                              "sensor_biases": spec.sensor_biases})
    already = len(store.done & {j.run_id for j in all_jobs})
    todo = [j for j in all_jobs if j.run_id not in store.done]
    total = len(all_jobs)
    start = time.perf_counter()
    ran = 0
    with contextlib.ExitStack() as stack:
        stack.callback(store.close)
        if todo:
            if scheduler:
                client = stack.enter_context(Client(scheduler))
            else:
                client = stack.enter_context(Client(stack.enter_context(local_cluster(workers))))
            futures = [client.submit(task, job, key=f"campaign-{spec.token}-{job.run_id}", pure=False)
                       for job in todo]
            by_key = {f.key: job for f, job in zip(futures, todo)}
            last = 0.0
            for future in as_completed(futures):
                job = by_key[future.key]
                try:
                    row = future.result()
                except Exception as exc:  # the task itself could not run (e.g. it killed its workers)
                    row = {"run_id": job.run_id, "sample": job.sample, "scenario": job.scenario,
                           "controller": job.controller, "design": job.design, "status": "failed",
                           "reason": f"engine: {type(exc).__name__}: {exc}",
                           **{f"in_{k}": v for k, v in job.inputs}}
                if store.write(row):
                    ran += 1
                future.release()
                now = time.perf_counter()
                if progress is not None and now - last >= progress_interval_s:
                    last = now
                    print(format_progress(already + ran, total, store.failed, now - start, ran),
                          file=progress, flush=True)
            if progress is not None:
                print(format_progress(already + ran, total, store.failed, time.perf_counter() - start, ran),
                      file=progress, flush=True)
        elif progress is not None:
            print(format_progress(total, total, store.failed, 0.0, 0) + " (nothing to do)", file=progress,
                  flush=True)
    return CampaignOutcome(store.path, total, already, ran, store.failed, time.perf_counter() - start)
