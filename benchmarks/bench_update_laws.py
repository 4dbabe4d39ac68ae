"""Per-layer cost of the update laws, the dense reference, the FFT floor and the plant.

Prints one table and the ratios the README quotes: every law's between-layer update
(``LayerController.update``: scan in, pulse-width map out) over one FFT pair (one forward and one
inverse real 2-D FFT of the grid) at 100², 256² and 1024²: NO-SILC, HO-SILC (Afkhami et al. 2022
Table 1, tests 1-3), SILC-MPC (tests 4-6) and, for reference, the constrained law (ADMM, test 4's
weights), which iterates. Targets: ≤ 1.5 × the FFT pair for the linear laws; ≤ 1 ms per layer at
100x100 (Afkhami et al. 2022 Table 1: 1.22 s, 2.59 s, 20.9 s); ≤ 150 ms at 1024x1024; one plant layer
≤ 20 ms at 100x100 (the printer from 100² to 1024², before and after the compiled deposition, with
its FFT-pair ratios and memory: ``benchmarks/bench_plant.py``).

The row "3 FFTs (rfft2 of scan+input, irfft2)" is the transforms an update does: the spectrum of the
applied input is transformed every layer (see ``silc_ros/loop/controller.py`` for why it cannot be
kept from the previous update), batched with the scan's. It is the floor of the linear laws.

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

from silc_ros.laws.constrained_mpc import constrained_design  # noqa: E402
from silc_ros.laws.presets import no_silc_design, preset  # noqa: E402
from silc_ros.laws.silc_mpc_dense import DenseSilcMpc  # noqa: E402
from silc_ros.laws.spectral_kernels import warm_up as warm_up_law  # noqa: E402
from silc_ros.loop.simulator import build_controller  # noqa: E402
from silc_ros.loop.update_kernels import warm_up as warm_up_update  # noqa: E402
from silc_ros.model.plant import EjetPrinter, PrinterConfig  # noqa: E402
from silc_ros.model.references import flat_film  # noqa: E402

LINEAR = (("NO-SILC q=1 s=0.03 r=0.01", "no_silc"), ("HO-SILC (test 1)", "test1"), ("HO-SILC (test 2)", "test2"),
          ("HO-SILC (test 3)", "test3"), ("SILC-MPC N=2 (test 4)", "test4"), ("SILC-MPC N=2 (test 5)", "test5"),
          ("SILC-MPC N=5 (test 6)", "test6"))
CONSTRAINED = ("constrained N=2 (test 4)", "constrained")
#: the laws of the dense comparison (issue 2's ratios)
LAWS = (LINEAR[2], LINEAR[4], LINEAR[6])


def design(name):
    if name == "no_silc":
        return no_silc_design(1.0, 0.03, 0.01)
    if name == "constrained":
        return constrained_design(preset("test4").weights)
    return preset(name)


def fft_floor_step(shape):
    """One forward and one inverse real 2-D FFT of ``shape`` (the floor every law is compared to)."""
    x = np.random.default_rng(0).random(shape)
    return lambda: scipy.fft.irfft2(scipy.fft.rfft2(x), s=shape)


def three_fft_step(shape):
    """The transforms of one update: ``rfft2`` of the (scan, input) stack and one ``irfft2``."""
    x = np.random.default_rng(0).random((2,) + shape)
    return lambda: scipy.fft.irfft2(scipy.fft.rfft2(x)[0], s=shape)


def law_step(name, shape):
    """Set-up time and a callable doing one layer update of the fast path."""
    config = PrinterConfig(rows=shape[0], cols=shape[1])
    reference = flat_film(shape)
    rng = np.random.default_rng(1)
    substrate = rng.normal(0, 5, shape).astype(np.float32)
    scans = [(150.0 * (k + 1) + rng.normal(0, 5, shape)).astype(np.float32) for k in range(3)]
    start = time.perf_counter()
    controller = build_controller(design(name), config, reference)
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


def interleaved_medians(steps: dict, repeats: int) -> dict:
    """Median time of each step, the steps called in turn (one call each per round), so that the load of a
    shared machine, which comes in bursts, hits all alike."""
    samples = {key: [] for key in steps}
    for _ in range(repeats):
        for key, step in steps.items():
            start = time.perf_counter()
            step()
            samples[key].append(time.perf_counter() - start)
    return {key: statistics.median(values) for key, values in samples.items()}


def dense_law(name, shape, repeats):
    weights = preset(name).weights
    config = PrinterConfig(rows=shape[0], cols=shape[1])
    start = time.perf_counter()
    solver = DenseSilcMpc(config.kernel / 1000.0, shape, weights)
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
    parser.add_argument("--no-memory", action="store_true", help="skip the peak-memory column (a slow traced pass)")
    args = parser.parse_args()
    sizes = [(100, 100), (256, 256)] + ([] if args.quick else [(1024, 1024)])
    repeats = {100: 300, 256: 100, 1024: 15}
    constrained_repeats = {100: 20, 256: 6, 1024: 3}
    if args.quick:
        repeats = {k: max(5, v // 10) for k, v in repeats.items()}
        constrained_repeats = {k: max(2, v // 4) for k, v in constrained_repeats.items()}
    print(f"{'law':28s} {'grid':>9s} {'setup ms':>9s} {'update ms':>10s} {'x FFT pair':>10s} {'peak MiB':>9s}")
    # the plant first, in a fresh process as a printer node runs it (timings of the same numpy code
    # were seen to vary several-fold later in a long benchmark process on this VM)
    for shape in sizes[:2]:
        print(f"{'plant: one layer':28s} {shape[0]:>4d}x{shape[1]:<4d} {'':>9s} "
              f"{1e3 * plant_layer(shape, 30 if shape[0] == 100 else 10):10.4f}")
    warm_up_law()       # compile or load the update's loops before any set-up is timed
    warm_up_update()
    results = {}
    for shape in sizes:
        setups, steps = {}, {"floor": fft_floor_step(shape), "three": three_fft_step(shape)}
        for _, name in LINEAR:
            setups[name], steps[name] = law_step(name, shape)
        medians = interleaved_medians(steps, repeats[shape[0]])
        floor = medians["floor"]
        results[("floor", shape)] = floor
        print(f"{'FFT pair (rfft2+irfft2)':28s} {shape[0]:>4d}x{shape[1]:<4d} {'':>9s} {1e3 * floor:10.4f} "
              f"{1.0:10.2f}")
        three = results[("three", shape)] = medians["three"]
        print(f"{'3 FFTs (rfft2 x2, irfft2)':28s} {shape[0]:>4d}x{shape[1]:<4d} {'':>9s} {1e3 * three:10.4f} "
              f"{three / floor:10.2f}")
        for label, name in LINEAR:
            update = results[(name, shape)] = medians[name]
            memory = "" if args.no_memory else f"{peak_memory(name, shape) / 2 ** 20:9.1f}"
            print(f"{label:28s} {shape[0]:>4d}x{shape[1]:<4d} {1e3 * setups[name]:9.2f} {1e3 * update:10.4f} "
                  f"{update / floor:10.2f} {memory}")
        label, name = CONSTRAINED
        setup, step = law_step(name, shape)
        step()                                   # the first solve starts cold; later ones are warm-started
        pair = interleaved_medians({"floor": fft_floor_step(shape), name: step}, constrained_repeats[shape[0]])
        update = pair[name]
        results[(name, shape)] = update / pair["floor"]
        print(f"{label:28s} {shape[0]:>4d}x{shape[1]:<4d} {1e3 * setup:9.2f} {1e3 * update:10.4f} "
              f"{update / pair['floor']:10.2f}")
    for shape, (label, name) in [((20, 20), LAWS[1]), ((40, 40), LAWS[1]), ((20, 20), LAWS[2]), ((30, 30), LAWS[2])]:
        setup, update = dense_law(name, shape, 5)
        print(f"{'dense ' + label:28s} {shape[0]:>4d}x{shape[1]:<4d} {1e3 * setup:9.1f} {1e3 * update:10.4f}")
    print()
    for shape in sizes:
        floor = results[("floor", shape)]
        worst = max(LINEAR, key=lambda law: results[(law[1], shape)])
        best = min(LINEAR, key=lambda law: results[(law[1], shape)])
        print(f"{shape[0]}x{shape[1]}: linear laws {results[(best[1], shape)] / floor:.2f}-"
              f"{results[(worst[1], shape)] / floor:.2f} x FFT pair (target <= 1.5; worst {worst[0]}), "
              f"their 3 FFTs {results[('three', shape)] / floor:.2f} x, constrained "
              f"{results[('constrained', shape)]:.1f} x")
    base = (100, 100)
    worst = max(results[(name, base)] for _, name in LINEAR)
    print(f"worst linear law at 100x100: {1e3 * worst:.3f} ms (target <= 1 ms; Afkhami et al. 2022: 1.22 s, 2.59 s, "
          f"20.9 s)")
    print(f"SILC-MPC N=5 / HO-SILC (test 2) at 100x100: {results[('test6', base)] / results[('test2', base)]:.2f}")
    if (1024, 1024) in sizes:
        worst_big = max(results[(name, (1024, 1024))] for _, name in LINEAR)
        print(f"worst linear law at 1024x1024: {1e3 * worst_big:.1f} ms (target <= 150 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
