"""Benchmark of the seed B Fig. 4a sweep: ``silc_ros.rmc.rmc_map`` (exact, analytic reduction) vs broadcasting.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_rmc.py``. Prints one table row per
(map size, grid): the median wall time over repeats of one complete map (kernel FFT, distinct
moduli, every design), and once the broadcast reference at 201x201 for comparison.
"""
from __future__ import annotations

from timing import median_seconds

from silc_ros.kernels import gaussian_kernel
from silc_ros.rmc import IntervalKernel, log_weight_grid, rmc_map, rmc_map_broadcast


def main() -> None:
    interval = IntervalKernel.from_sigma(gaussian_kernel(), 1.0, 1)
    print("| method | map size (r x s) | grid | median seconds |")
    print("|---|---|---|---|")
    for points in (51, 201, 401, 1001):
        for grid in ((100, 100), (512, 512)):
            weights = log_weight_grid(points)
            seconds = median_seconds(lambda: rmc_map(interval, grid, weights, weights), 7)
            print(f"| rmc_map (analytic) | {points}x{points} | {grid[0]}x{grid[1]} | {seconds:.4f} |")
    weights = log_weight_grid(201)
    seconds = median_seconds(lambda: rmc_map_broadcast(interval, (100, 100), weights, weights), 3)
    print(f"| rmc_map_broadcast (reference) | 201x201 | 100x100 | {seconds:.4f} |")


if __name__ == "__main__":
    main()
