"""Benchmark of the geofence checker: ``fence-check``, its cost per control period on the flight core's thread."""

from __future__ import annotations

import math
import time

from bench.registry import benchmark, percentile_us

#: Vertices of the inclusion polygon measured (a hand-drawn field, a detailed boundary, a large one).
VERTICES = (4, 32, 128)


@benchmark("fence-check", "per-period cost of the geofence check: an inclusion polygon of 4, 32, 128 vertices, "
                          "an exclusion circle and the altitude and home-circle limits")
def fence_check(seconds: float | None = None) -> dict:
    from fcd.flight.fence import FenceGeometry, FenceMonitor
    from fcd.mission.items import MissionItem
    from fcd.parameter_table import vehicle_parameters

    params = vehicle_parameters({"FENCE_ENABLE": 1, "FENCE_TYPE": 15})
    periods = int((2.0 if seconds is None else seconds) * 100)
    figures: dict = {"periods": periods}
    clock = time.perf_counter
    for count in VERTICES:
        # A circle of vertices 100 m about the origin (1e-5 deg = 1 m in this flat test frame).
        items = [MissionItem(5001, 1e-3 * math.sin(2 * math.pi * k / count), 1e-3 * math.cos(2 * math.pi * k / count),
                             p1=float(count)) for k in range(count)]
        items.append(MissionItem(5004, 2e-4, 0.0, p1=10.0))
        monitor = FenceMonitor(FenceGeometry.from_items(items, lambda lat, lon: (lon * 1e5, lat * 1e5)))
        costs = []
        for k in range(periods):
            position = (50.0 * math.cos(k * 0.01), 50.0 * math.sin(k * 0.01), 10.0)  # inside, moving
            t0 = clock()
            monitor.check(k * 0.01, position, (0.0, 0.0, 0.0), params, True, True, False)
            costs.append(clock() - t0)
        figures[f"check_{count}_vertices_p50_us"] = percentile_us(costs, 50)
        figures[f"check_{count}_vertices_p99_us"] = percentile_us(costs, 99)
    return figures
