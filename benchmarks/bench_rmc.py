"""Benchmark of the Fig. 4a sweep of Altın et al.: ``silc_ros.analysis.rmc.rmc_map`` (exact) vs broadcasting.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_rmc.py``. Prints one table row per
(map size, grid): the median wall time over repeats of one complete map (kernel FFT, distinct
moduli, every design), and once the broadcast reference at 201x201 for comparison. Then the
exact worst spatially invariant vertex (``silc_ros.analysis.worst_vertex``, eq. V1-V2) of one design
per grid and kernel size, beside the ``2^K`` vertices a brute-force search would evaluate.
"""
from __future__ import annotations

from timing import median_seconds

from silc_ros.analysis.rmc import IntervalKernel, log_weight_grid, no_silc_rmc, rmc_map, rmc_map_broadcast
from silc_ros.analysis.worst_vertex import worst_vertex
from silc_ros.model.kernels import gaussian_kernel


def main() -> None:
    interval = IntervalKernel.from_sigma(gaussian_kernel(), 1.0, 1)
    print("| method | map size (r x s) | grid | median seconds |")
    print("|---|---|---|---|")
    for points in (51, 201, 401, 1001):
        for grid in ((100, 100), (512, 512)):
            weights = log_weight_grid(points)
            seconds = median_seconds(lambda grid=grid, weights=weights: rmc_map(interval, grid, weights, weights), 7)
            print(f"| rmc_map (analytic) | {points}x{points} | {grid[0]}x{grid[1]} | {seconds:.4f} |")
    weights = log_weight_grid(201)
    seconds = median_seconds(lambda: rmc_map_broadcast(interval, (100, 100), weights, weights), 3)
    print(f"| rmc_map_broadcast (reference) | 201x201 | 100x100 | {seconds:.4f} |")
    print()
    print("| worst_vertex (Altın et al. far design, 3σ) | kernel | grid | median seconds | vertices of a brute force |")
    print("|---|---|---|---|---|")
    for size in (3, 5):
        interval = IntervalKernel.from_sigma(gaussian_kernel(size), 1.0, 3)
        for grid in ((100, 100), (256, 256)):
            analysis = no_silc_rmc(interval, 1.0, 1e-4, 1e-2, grid)
            seconds = median_seconds(
                lambda a=analysis, i=interval, g=grid: worst_vertex(a.closed_loop, a.error_filter, i, g), 5)
            print(f"| worst_vertex | {size}x{size} | {grid[0]}x{grid[1]} | {seconds:.4f} | 2^{size * size} |")


if __name__ == "__main__":
    main()
