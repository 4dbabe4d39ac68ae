"""Timing helper shared by the benchmark scripts."""
from __future__ import annotations

import statistics
import time
from typing import Callable


def median_seconds(function: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``function`` (s)."""
    times = []
    for _ in range(repeats):
        begin = time.perf_counter()
        function()
        times.append(time.perf_counter() - begin)
    return statistics.median(times)


def median_wall_and_cpu_seconds(function: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Medians of the wall time and of this process's CPU time over ``repeats`` calls (s).

    On a loaded machine the CPU time of single-threaded work is what the wall time would be on an idle one.
    """
    walls, cpus = [], []
    for _ in range(repeats):
        begin, begin_cpu = time.perf_counter(), time.process_time()
        function()
        walls.append(time.perf_counter() - begin)
        cpus.append(time.process_time() - begin_cpu)
    return statistics.median(walls), statistics.median(cpus)
