"""One printer layer (LPV deposition, noise, scan) at 100² … 1024²: time, FFT-pair ratio, peak memory, old vs new.

Targets (issue 16 §1): one layer at 1024 × 1024 ≤ 300 ms; ≤ 20 × the rfft2 + irfft2 pair of the same
grid at every size; peak memory of a layer at 1024² ≤ 300 MB.

"new" is ``EjetPrinter.print_layer`` + ``scan`` as shipped (compiled row-block deposition,
:mod:`silc_ros.model.deposition`, on its default threads), "new 1T" the same on one thread (the FFT
pair runs on one); "old" is the same printer with ``deposit`` replaced by
``deposit_by_stack``, the array formulation that was the implementation before (K x M x N stack and one
``np.roll`` per tap; the same numbers bit for bit, see tests/test_plant.py). Times are medians of
interleaved rounds (every variant and the FFT pair in each round, so drift of this shared machine hits
all alike); ratios are taken within this run. Peak memory is tracemalloc's peak of the allocations made
during one layer, in a separate pass (tracemalloc slows allocation), plus for "new" the work arrays the
deposition keeps between layers (allocated with the printer, so not seen by that pass). The
resident-set peak (VmHWM) of a whole process printing three 1024² layers, numba and its compiled code
included, is measured in child processes. The JIT cost is the first ``EjetPrinter`` of a fresh
process with an empty numba cache (compilation) and with the cache filled (loading).

Run: ``.venv/bin/python benchmarks/bench_plant.py [--quick] [--rounds 5] [--no-old-1024]``
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy.fft

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from silc_ros.model.deposition import LpvDeposition, default_threads  # noqa: E402
from silc_ros.model.plant import EjetPrinter, PrinterConfig  # noqa: E402

SIZES = (100, 256, 512, 1024)
#: calls per round and variant (new, FFT pair; old is a tenth, at least one)
REPEATS = {100: 20, 256: 6, 512: 2, 1024: 1}
TARGET_MS_1024, TARGET_RATIO, TARGET_PEAK_MB = 300.0, 20.0, 300.0

CHILD_RSS = """
import sys, numpy as np
sys.path.insert(0, {repo!r})
from silc_ros.model.plant import EjetPrinter, PrinterConfig
printer = EjetPrinter(PrinterConfig(rows=1024, cols=1024))
if {old}:
    printer.deposit = printer.deposit_by_stack
pulse = np.random.default_rng(0).uniform(500.0, 3000.0, (1024, 1024))
for _ in range(3):
    printer.print_layer(pulse)
    printer.scan()
print(next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM")))
"""

CHILD_JIT = """
import sys, time
t0 = time.perf_counter()
sys.path.insert(0, {repo!r})
from silc_ros.laws.constrained_mpc import constrained_design
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import build_controller
from silc_ros.model.patterns import square_pad
from silc_ros.model.plant import EjetPrinter, PrinterConfig
t1 = time.perf_counter()
EjetPrinter(PrinterConfig())
t2 = time.perf_counter()
pad = square_pad((100, 100))
build_controller(constrained_design(preset("test6").weights, margin_weight=0.2, reference=pad), PrinterConfig(), pad)
t3 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2)
"""


def layer_step(size: int, old: bool, threads: int | None = None):
    """A printer of ``size²`` and a callable printing and scanning one layer."""
    printer = EjetPrinter(PrinterConfig(rows=size, cols=size))
    if old:
        printer.deposit = printer.deposit_by_stack
    elif threads is not None:
        cfg = printer.config
        printer._deposition = LpvDeposition(printer.kernel, cfg.shape, cfg.spreading_per_nm,
                                            cfg.spreading_saturation_nm, threads=threads)
    pulse = np.random.default_rng(size).uniform(500.0, 3000.0, (size, size))

    def step():
        printer.print_layer(pulse)
        return printer.scan()
    step.held_bytes = 0 if old else printer._deposition.work_bytes
    return step


def fft_pair_step(size: int):
    x = np.random.default_rng(0).random((size, size))
    return lambda: scipy.fft.irfft2(scipy.fft.rfft2(x), s=x.shape)


def peak_mb(step) -> float:
    """tracemalloc's peak during one layer plus the deposition's work arrays held between layers (MB)."""
    step()                                   # warm (first-layer allocations, caches)
    tracemalloc.start()
    step()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return (peak + step.held_bytes) / 2 ** 20


def child(code: str, env: dict | None = None) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900,
                         env=env, check=True)
    return out.stdout.strip()


def jit_costs() -> tuple[float, tuple[float, float], tuple[float, float]]:
    """Import (s); (printer, constrained law) warm-up with an empty numba cache and with it filled (s)."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        code = CHILD_JIT.format(repo=str(REPO))
        _, *cold = map(float, child(code, env).split())
        imports, *warm = map(float, child(code, env).split())
    return imports, tuple(cold), tuple(warm)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds (default 5)")
    parser.add_argument("--quick", action="store_true", help="3 rounds, no 1024² old variant, no child processes")
    parser.add_argument("--no-old-1024", action="store_true",
                        help="skip the old variant at 1024² (about 1.5 s a layer)")
    args = parser.parse_args(argv)
    rounds = 3 if args.quick else args.rounds
    load_before = os.getloadavg()
    steps = {}
    for size in SIZES:
        steps[("new", size)] = layer_step(size, old=False)
        steps[("new1", size)] = layer_step(size, old=False, threads=1)
        if not (size == 1024 and (args.quick or args.no_old_1024)):
            steps[("old", size)] = layer_step(size, old=True)
        steps[("fft", size)] = fft_pair_step(size)
    for step in steps.values():
        step()                               # first calls (JIT load, first-layer allocations) out of the timings
    samples = {key: [] for key in steps}
    for _ in range(rounds):
        for key, step in steps.items():
            repeats = REPEATS[key[1]] if key[0] != "old" else max(1, REPEATS[key[1]] // 10)
            for _ in range(repeats):
                begin = time.perf_counter()
                step()
                samples[key].append(time.perf_counter() - begin)
    ms = {key: 1e3 * statistics.median(values) for key, values in samples.items()}
    peaks = {key: peak_mb(step) for key, step in steps.items() if key[0] in ("new", "old")}
    load_after = os.getloadavg()

    threads = default_threads()
    print(f"one printer layer = print_layer + scan, default PrinterConfig; medians of {rounds} interleaved rounds; "
          f"new = {threads} deposition thread(s) (the default here), new 1T = one thread")
    print(f"load average (1, 5, 15 min) before {tuple(round(v, 2) for v in load_before)}, "
          f"after {tuple(round(v, 2) for v in load_after)}, {os.cpu_count()} CPUs")
    print("| grid | new layer ms | new 1T ms | old layer ms | speed-up | FFT pair ms | new / FFT | new 1T / FFT "
          "| old / FFT | new peak MB | old peak MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for size in SIZES:
        new, one, fft = ms[("new", size)], ms[("new1", size)], ms[("fft", size)]
        old = ms.get(("old", size))
        cells = [f"{new:.2f}", f"{one:.2f}", f"{old:.1f}" if old else "–", f"{old / new:.1f}×" if old else "–",
                 f"{fft:.3f}", f"{new / fft:.1f}", f"{one / fft:.1f}", f"{old / fft:.1f}" if old else "–",
                 f"{peaks[('new', size)]:.1f}", f"{peaks[('old', size)]:.1f}" if old else "–"]
        print(f"| {size} × {size} | " + " | ".join(cells) + " |")
    print()
    for label, key in (("", "new"), (" (1 thread)", "new1")):
        worst = max(ms[(key, s)] / ms[("fft", s)] for s in SIZES)
        big = ms[(key, 1024)]
        print(f"1024² layer{label}: {big:.0f} ms (target ≤ {TARGET_MS_1024:.0f} ms): "
              f"{'meets' if big <= TARGET_MS_1024 else 'MISSES'}; worst layer / FFT pair over the sizes: "
              f"{worst:.1f} (target ≤ {TARGET_RATIO:.0f}): {'meets' if worst <= TARGET_RATIO else 'MISSES'}")
    big_peak = peaks[("new", 1024)]
    print(f"1024² peak (tracemalloc, one layer): {big_peak:.0f} MB (target ≤ {TARGET_PEAK_MB:.0f} MB): "
          f"{'meets' if big_peak <= TARGET_PEAK_MB else 'MISSES'}")
    if args.quick:
        return 0
    rss_new = int(child(CHILD_RSS.format(repo=str(REPO), old=False))) / 1024
    rss_old = int(child(CHILD_RSS.format(repo=str(REPO), old=True))) / 1024
    print(f"resident-set peak (VmHWM) of a process printing three 1024² layers: new {rss_new:.0f} MB, "
          f"old {rss_old:.0f} MB (interpreter, numpy, scipy, numba and the printer's state included)")
    imports, cold, warm = jit_costs()
    print(f"numba JIT, fresh process: imports {1e3 * imports:.0f} ms; first EjetPrinter (deposition warm-up) "
          f"{cold[0]:.2f} s with an empty cache (compilation), {1e3 * warm[0]:.0f} ms with the cache filled; "
          f"first constrained law (ADMM kernels) {cold[1]:.2f} s / {1e3 * warm[1]:.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
