"""The benchmark registry: names, descriptions and the functions that measure."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

__all__ = ["Benchmark", "benchmark", "registry", "percentile_us"]

#: Modules whose import registers benchmarks; later issues append theirs here.
BENCHMARK_MODULES = ("bench.plant", "bench.control", "bench.gateway", "bench.loop_jitter", "bench.mavlink",
                     "bench.campaign", "bench.sensors", "bench.ahrs_compare", "bench.gcs", "bench.footprint",
                     "bench.fence", "bench.ipc")


@dataclass(frozen=True)
class Benchmark:
    name: str
    description: str
    run: Callable[..., dict]


_REGISTRY: dict[str, Benchmark] = {}


def benchmark(name: str, description: str) -> Callable[[Callable[..., dict]], Callable[..., dict]]:
    """Register ``fn(seconds: float | None) -> dict`` under ``name``."""
    def register(fn: Callable[..., dict]) -> Callable[..., dict]:
        if name in _REGISTRY:
            raise ValueError(f"benchmark {name!r} registered twice")
        _REGISTRY[name] = Benchmark(name, description, fn)
        return fn
    return register


def registry() -> dict[str, Benchmark]:
    """Every benchmark, by name, in the order of BENCHMARK_MODULES, whatever imported them first."""
    for module in BENCHMARK_MODULES:
        importlib.import_module(module)
    rank = {module: i for i, module in enumerate(BENCHMARK_MODULES)}
    return dict(sorted(_REGISTRY.items(), key=lambda item: rank.get(item[1].run.__module__, len(rank))))


def percentile_us(samples_s, q: float) -> float:
    """The q-th percentile of durations given in seconds, in microseconds."""
    import numpy as np

    return float(np.percentile(np.asarray(samples_s) * 1e6, q))
