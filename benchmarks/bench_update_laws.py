"""Per-layer cost of the update laws, the dense reference, the FFT floor and the plant.

Prints one table and the ratios the README quotes. Targets (issue 2): ≤ 1 ms per
layer at 100x100 for SILC, SILC-MPC N=2 and N=5 (seed A Table 1: 1.22 s, 2.59 s,
20.9 s); SILC-MPC N=5 within 1.5x of SILC; within 3x of the FFT floor (one
forward + one inverse real 2-D FFT); ≤ 150 ms at 1024x1024; one plant layer
≤ 20 ms at 100x100.

Run: ``.venv/bin/python benchmarks/bench_update_laws.py [--quick]``
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy.fft

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from silc_ros.plant import EjetPrinter, PrinterConfig  # noqa: E402
from silc_ros.presets import preset  # noqa: E402
from silc_ros.references import flat_film  # noqa: E402
from silc_ros.silc_mpc_dense import DenseSilcMpc  # noqa: E402
from silc_ros.simulator import build_controller  # noqa: E402

LAWS = (("SILC (test 2)", "test2"), ("SILC-MPC N=2 (test 4)", "test4"), ("SILC-MPC N=5 (test 6)", "test6"))


def median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def fft_floor(shape, repeats):
    x = np.random.default_rng(0).random(shape)
    return median_seconds(lambda: scipy.fft.irfft2(scipy.fft.rfft2(x), s=shape), repeats)


def fast_law(name, shape, repeats):
    """Set-up time, median update time, and (in a separate pass, tracemalloc slows allocation) peak memory."""
    config = PrinterConfig(rows=shape[0], cols=shape[1])
    reference = flat_film(shape)
    rng = np.random.default_rng(1)
    substrate = rng.normal(0, 5, shape).astype(np.float32)
    scans = [(150.0 * (k + 1) + rng.normal(0, 5, shape)).astype(np.float32) for k in range(3)]

    def run(updates):
        controller = build_controller(preset(name), config, reference)
        controller.start(substrate)
        state = iter(range(10 ** 9))
        return median_seconds(lambda: controller.update(scans[next(state) % 3]), updates)

    start = time.perf_counter()
    build_controller(preset(name), config, reference)
    setup = time.perf_counter() - start
    update = run(repeats)
    tracemalloc.start()
    run(3)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return setup, update, peak


def dense_law(name, shape, repeats):
    design = preset(name)
    config = PrinterConfig(rows=shape[0], cols=shape[1])
    start = time.perf_counter()
    solver = DenseSilcMpc(config.kernel / 1000.0, shape, design.weights)
    setup = time.perf_counter() - start
    rng = np.random.default_rng(2)
    data = [rng.normal(size=shape) for _ in range(4)]
    return setup, median_seconds(lambda: solver.next_input(*data), repeats)


def plant_layer(shape, repeats):
    printer = EjetPrinter(PrinterConfig(rows=shape[0], cols=shape[1]))
    pulse = np.full(shape, 1000.0)
    return median_seconds(lambda: printer.print_layer(pulse), repeats)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repeats, no 1024x1024")
    args = parser.parse_args()
    sizes = [(100, 100), (256, 256)] + ([] if args.quick else [(1024, 1024)])
    repeats = {100: 300, 256: 100, 1024: 15}
    if args.quick:
        repeats = {k: max(5, v // 10) for k, v in repeats.items()}
    print(f"{'law':24s} {'grid':>9s} {'setup ms':>9s} {'update ms':>10s} {'x FFT floor':>11s} {'peak MiB':>9s}")
    results = {}
    for shape in sizes:
        n = repeats[shape[0]]
        floor = fft_floor(shape, n)
        print(f"{'FFT floor (rfft2+irfft2)':24s} {shape[0]:>4d}x{shape[1]:<4d} {'':>9s} {1e3 * floor:10.4f} {1.0:11.2f}")
        for label, name in LAWS:
            setup, update, peak = fast_law(name, shape, n)
            results[(name, shape)] = update
            print(f"{label:24s} {shape[0]:>4d}x{shape[1]:<4d} {1e3 * setup:9.2f} {1e3 * update:10.4f} "
                  f"{update / floor:11.2f} {peak / 2 ** 20:9.1f}")
        results[("floor", shape)] = floor
    for shape, (label, name) in [((20, 20), LAWS[1]), ((40, 40), LAWS[1]), ((20, 20), LAWS[2]), ((30, 30), LAWS[2])]:
        setup, update = dense_law(name, shape, 5)
        print(f"{'dense ' + label:24s} {shape[0]:>4d}x{shape[1]:<4d} {1e3 * setup:9.1f} {1e3 * update:10.4f}")
    for shape in sizes[:2]:
        print(f"{'plant: one layer':24s} {shape[0]:>4d}x{shape[1]:<4d} {'':>9s} "
              f"{1e3 * plant_layer(shape, 30 if shape[0] == 100 else 10):10.4f}")
    base = (100, 100)
    print()
    print(f"ratio SILC-MPC N=5 / SILC at 100x100: {results[('test6', base)] / results[('test2', base)]:.2f} (target ≤ 1.5)")
    worst = max(results[(name, base)] for _, name in LAWS)
    print(f"worst law / FFT floor at 100x100:    {worst / results[('floor', base)]:.2f} (target ≤ 3)")
    print(f"worst law at 100x100:                {1e3 * worst:.3f} ms (target ≤ 1 ms; seed A: 1.22 s, 2.59 s, 20.9 s)")
    if (1024, 1024) in sizes:
        worst_big = max(results[(name, (1024, 1024))] for _, name in LAWS)
        print(f"worst law at 1024x1024:              {1e3 * worst_big:.1f} ms (target ≤ 150 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
