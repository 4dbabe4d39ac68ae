"""Speed and memory of the build-to-build step (benchmark, not a test).

At 100 x 100, 25 layers, test 4 weights: the controller's whole update per layer
with and without the build-to-build wrapper (eq. B1-B6 of docs/build_to_build.md:
one record of the layer's error spectrum, the next build's correction spectra
updated in place, one inverse FFT for the next layer's correction), medians of
interleaved rounds measured in one run; the learner's state in bytes after 1 and
after 4 builds (it must not grow with the number of builds) and its one-off
design time (the per-frequency solve of (B4)).

Run: ``.venv/bin/python benchmarks/bench_b2b.py [--size 100] [--rounds 5]``
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from silc_ros.laws.presets import preset  # noqa: E402
from silc_ros.loop.campaign import CampaignLaw  # noqa: E402
from silc_ros.loop.simulator import simulate  # noqa: E402
from silc_ros.model.patterns import square_pad  # noqa: E402
from silc_ros.model.plant import PrinterConfig  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--rounds", type=int, default=4, help="builds timed per law (interleaved)")
    args = parser.parse_args(argv)
    config = PrinterConfig(rows=args.size, cols=args.size)
    reference = square_pad(config.shape)
    design = preset("test4")
    begin = time.perf_counter()
    campaign = CampaignLaw(design, config, reference, args.layers)
    design_s = time.perf_counter() - begin
    plain, learned, sizes = [], [], []
    for build in range(args.rounds):
        build_config = config.with_(build=build)
        plain += simulate(design, build_config, args.layers, reference=reference).series("update_ms").tolist()
        run = simulate(campaign, build_config, args.layers, reference=reference,
                       first_pulse_width_us=campaign.first_pulse_width_us(build_config, reference))
        learned += run.series("update_ms").tolist()
        sizes.append(campaign.learner.memory_bytes)
    base, with_b2b = statistics.median(plain), statistics.median(learned)
    print(f"grid {args.size} x {args.size}, {args.layers} layers, {args.rounds} builds per law, test 4 (silc_mpc)\n")
    print("| what | value |\n|---|---|")
    print(f"| controller update, within-build law only, median | {base:.3f} ms |")
    print(f"| controller update with the build-to-build step, median | {with_b2b:.3f} ms |")
    print(f"| **added by the build-to-build step, median** | **{with_b2b - base:.3f} ms** (target <= 5 ms) |")
    print(f"| with the step, p90 / max | {np.percentile(learned, 90):.3f} / {max(learned):.3f} ms |")
    print(f"| learner state after build 1 / build {args.rounds} | "
          f"{sizes[0] / 2**20:.2f} / {sizes[-1] / 2**20:.2f} MiB |")
    print(f"| learner design (K of B4, once per campaign) | {design_s * 1e3:.0f} ms, "
          f"{campaign.learner._gain_by_column.nbytes / 2**20:.1f} MiB |")
    print(f"\nratio added / target = {(with_b2b - base) / 5.0:.2f}; state growth over builds = "
          f"{sizes[-1] / sizes[0]:.2f}x")


if __name__ == "__main__":
    main()
