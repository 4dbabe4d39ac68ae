"""Per-layer update time of constrained SILC-MPC with binding bounds, beside the unconstrained law.

Targets (issue 16 §1, after issue 6): at 100x100 with N_mpc = 5 and binding constraints, median
≤ 30 ms per layer update for the weighted law (spatial error weight, 1 on the pad and
``--margin-weight`` off it; eq. W1-W7 of ``docs/constrained.md``; and the same with the film-roughness
weight ``--roughness-weight``, eq. R1-R2) and ≤ 20 ms for the unweighted
constrained law, with the ADMM iteration count; N = 2 rows beside them.

Each row is a closed-loop job on the default printer printing a square pad
with a zero margin (the unconstrained plan wants f < 0 around the pad, so the
lower bound binds on ~2/3 of the pixels and the upper bound at the pad edge).
The time is the controller's own ``update_ms`` (FFT of the scan, the law,
calibration, saturation), layers 2..L of several seeds; the unconstrained
law (``silc_mpc``, clipped by the controller) runs the same jobs.

Run: ``.venv/bin/python benchmarks/bench_constrained.py [--quick] [--size 100] [--layers 25] [--margin-weight 0.2]``
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from silc_ros.laws.constrained_mpc import constrained_design  # noqa: E402
from silc_ros.laws.presets import preset  # noqa: E402
from silc_ros.loop.simulator import build_controller  # noqa: E402
from silc_ros.model.patterns import square_pad  # noqa: E402
from silc_ros.model.plant import EjetPrinter, PrinterConfig  # noqa: E402

#: median update targets at N = 5 (ms): unweighted and weighted constrained law
TARGET_MS = {"unweighted": 20.0, "weighted": 30.0}


def run_job(design, config, reference, layers):
    """One closed-loop job; returns per-update times (ms), ADMM iterations, residuals, bound-active fractions."""
    printer = EjetPrinter(config)
    controller = build_controller(design, config, reference)
    law = controller.law
    lower_f, upper_f = config.calibration.input_limits_um
    pulse = controller.start(printer.scan())
    times, cpu_times, active = [], [], []
    for _ in range(layers):
        printer.print_layer(pulse)
        scan = printer.scan()
        cpu = time.process_time()
        pulse, info = controller.update(scan)
        cpu_times.append(1e3 * (time.process_time() - cpu))
        times.append(info.update_ms)
        f = controller.input_um
        active.append(float(np.mean((f <= lower_f + 1e-9) | (f >= upper_f - 1e-6))))
    return (times[1:], cpu_times[1:], list(getattr(law, "iteration_history", []))[1:],
            list(getattr(law, "residual_history", []))[1:], active[1:])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="one seed, 8 layers")
    parser.add_argument("--margin-weight", type=float, default=0.2,
                        help="off-film error weight of the weighted rows (default 0.2, the choice of "
                             "benchmarks/compare_constrained.py)")
    parser.add_argument("--roughness-weight", type=float, default=4.0,
                        help="film-roughness weight λ_ρ (eq. R1) of the rows weighted on both (default 4)")
    args = parser.parse_args(argv)
    seeds, layers = (1, 8) if args.quick else (args.seeds, args.layers)
    shape = (args.size, args.size)
    reference = square_pad(shape)
    designs = []
    for test in ("test4", "test6"):
        weights = preset(test).weights
        weighted = constrained_design(weights, margin_weight=args.margin_weight, reference=reference)
        both = constrained_design(weights, margin_weight=args.margin_weight,
                                  roughness_weight=args.roughness_weight, reference=reference)
        designs += [(f"silc_mpc {test} (clipped)", weights.horizon, preset(test)),
                    (f"silc_mpc_constrained {test}", weights.horizon, constrained_design(weights)),
                    (f"constrained {test} m={args.margin_weight:g}", weights.horizon, weighted),
                    (f"constrained {test} m={args.margin_weight:g} λρ={args.roughness_weight:g}", weights.horizon,
                     both)]
    samples = {label: [[], [], [], [], []] for label, _, _ in designs}
    for seed in range(seeds):            # seeds outer, laws inner: a burst of load on this shared box hits all rows
        config = PrinterConfig(rows=shape[0], cols=shape[1], seed=seed)
        for label, _, design in designs:
            for store, values in zip(samples[label], run_job(design, config, reference, layers)):
                store += values
    rows = [(label, horizon, *samples[label]) for label, horizon, _ in designs]
    print(f"grid {shape[0]}x{shape[1]}, square pad with zero margin, {seeds} seed(s) x {layers - 1} timed updates; "
          f"load average (1, 5, 15 min) at the end {tuple(round(v, 2) for v in os.getloadavg())}, "
          f"{os.cpu_count()} CPUs")
    print(f"| {'law':34s} | N | wall ms median | wall ms p90 | CPU ms median | ADMM iters median (min-max) "
          f"| KKT residual max | f at a bound |")
    print("|---|---|---|---|---|---|---|---|")
    for label, horizon, times, cpu_times, iterations, residuals, active in rows:
        its = (f"{statistics.median(iterations):.0f} ({min(iterations)}-{max(iterations)})" if iterations else "-")
        res = f"{max(residuals):.1e}" if residuals else "-"
        print(f"| {label:34s} | {horizon} | {statistics.median(times):.2f} | {np.percentile(times, 90):.2f} "
              f"| {statistics.median(cpu_times):.2f} | {its} | {res} | {100 * np.mean(active):.1f}% |")
    unconstrained_n5 = statistics.median(rows[-4][2])
    print()
    for kind, (label, _, times, cpu_times, iterations, _, _) in zip(("unweighted", "weighted", "weighted"),
                                                                    rows[-3:]):
        median_n5 = statistics.median(times)
        verdict = "meets" if median_n5 <= TARGET_MS[kind] else "MISSES"
        print(f"{label} (N=5): {median_n5:.2f} ms wall median ({statistics.median(cpu_times):.2f} ms CPU; "
              f"{median_n5 / unconstrained_n5:.1f}x the unconstrained law), {verdict} the {TARGET_MS[kind]:.0f} ms "
              f"target; ≈ {median_n5 / max(statistics.median(iterations), 1):.2f} ms per ADMM iteration")


if __name__ == "__main__":
    main()
