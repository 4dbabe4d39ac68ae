"""Per-layer cost of the update laws, the dense reference, the FFT floor and the plant.

Prints one table and the ratios the README quotes. Targets (issue 2): ≤ 1 ms per
layer at 100x100 for SILC, SILC-MPC N=2 and N=5 (seed A Table 1: 1.22 s, 2.59 s,
20.9 s); SILC-MPC N=5 within 1.5x of SILC; within 3x of the FFT floor (one
forward + one inverse real 2-D FFT); ≤ 150 ms at 1024x1024; one plant layer
≤ 20 ms at 100x100 (the printer from 100² to 1024², before and after the compiled deposition, with
its FFT-pair ratios and memory: ``benchmarks/bench_plant.py``).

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

from timing import median_seconds  # noqa: E402

from silc_ros.laws.presets import preset  # noqa: E402
from silc_ros.laws.silc_mpc_dense import DenseSilcMpc  # noqa: E402
from silc_ros.loop.simulator import build_controller  # noqa: E402
from silc_ros.model.plant import EjetPrinter, PrinterConfig  # noqa: E402
from silc_ros.model.references import flat_film  # noqa: E402

LAWS = (("SILC (test 2)", "test2"), ("SILC-MPC N=2 (test 4)", "test4"), ("SILC-MPC N=5 (test 6)", "test6"))


def fft_floor_step(shape):
    """One forward and one inverse real 2-D FFT of ``shape`` (the floor every law is compared to)."""
    x = np.random.default_rng(0).random(shape)
    return lambda: scipy.fft.irfft2(scipy.fft.rfft2(x), s=shape)


def law_step(name, shape):
    """Set-up time and a callable doing one layer update of the fast path."""
    config = PrinterConfig(rows=shape[0], cols=shape[1])
    reference = flat_film(shape)
    rng = np.random.default_rng(1)
    substrate = rng.normal(0, 5, shape).astype(np.float32)
    scans = [(150.0 * (k + 1) + rng.normal(0, 5, shape)).astype(np.float32) for k in range(3)]
    start = time.perf_counter()
    controller = build_controller(preset(name), config, reference)
    setup = time.perf_counter() - start
    controller.start(substrate)
    state = iter(range(10 ** 9))
    return setup, lambda: controller.update(scans[next(state) % 3])


def peak_memory(name, shape):
    """Peak traced allocation of set-up plus three updates (separate pass: tracemalloc slows allocation)."""
    tracemalloc.start()
    _, step = law_step(name, shape)
    for _ in range(3):
        step()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def interleaved_medians(steps: dict, repeats: int, rounds: int = 5) -> dict:
    """Median time of each step, sampled in interleaved rounds so that drift of the machine hits all alike."""
    samples = {key: [] for key in steps}
    for _ in range(rounds):
        for key, step in steps.items():
            for _ in range(max(1, repeats // rounds)):
                start = time.perf_counter()
                step()
                samples[key].append(time.perf_counter() - start)
    return {key: statistics.median(values) for key, values in samples.items()}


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
    # the plant first, in a fresh process as a printer node runs it (timings of the same numpy code
    # were seen to vary several-fold later in a long benchmark process on this VM)
    for shape in sizes[:2]:
        print(f"{'plant: one layer':24s} {shape[0]:>4d}x{shape[1]:<4d} {'':>9s} "
              f"{1e3 * plant_layer(shape, 30 if shape[0] == 100 else 10):10.4f}")
    results = {}
    for shape in sizes:
        setups, steps = {}, {"floor": fft_floor_step(shape)}
        for _, name in LAWS:
            setups[name], steps[name] = law_step(name, shape)
        medians = interleaved_medians(steps, repeats[shape[0]])
        floor = medians["floor"]
        results[("floor", shape)] = floor
        print(f"{'FFT floor (rfft2+irfft2)':24s} {shape[0]:>4d}x{shape[1]:<4d} {'':>9s} {1e3 * floor:10.4f} "
              f"{1.0:11.2f}")
        for label, name in LAWS:
            update = results[(name, shape)] = medians[name]
            print(f"{label:24s} {shape[0]:>4d}x{shape[1]:<4d} {1e3 * setups[name]:9.2f} {1e3 * update:10.4f} "
                  f"{update / floor:11.2f} {peak_memory(name, shape) / 2 ** 20:9.1f}")
    for shape, (label, name) in [((20, 20), LAWS[1]), ((40, 40), LAWS[1]), ((20, 20), LAWS[2]), ((30, 30), LAWS[2])]:
        setup, update = dense_law(name, shape, 5)
        print(f"{'dense ' + label:24s} {shape[0]:>4d}x{shape[1]:<4d} {1e3 * setup:9.1f} {1e3 * update:10.4f}")
    base = (100, 100)
    print()
    ratio = results[('test6', base)] / results[('test2', base)]
    print(f"ratio SILC-MPC N=5 / SILC at 100x100: {ratio:.2f} (target ≤ 1.5)")
    worst = max(results[(name, base)] for _, name in LAWS)
    print(f"worst law / FFT floor at 100x100:    {worst / results[('floor', base)]:.2f} (target ≤ 3)")
    print(f"worst law at 100x100:                {1e3 * worst:.3f} ms (target ≤ 1 ms; seed A: 1.22 s, 2.59 s, 20.9 s)")
    if (1024, 1024) in sizes:
        worst_big = max(results[(name, (1024, 1024))] for _, name in LAWS)
        print(f"worst law at 1024x1024:              {1e3 * worst_big:.1f} ms (target ≤ 150 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
