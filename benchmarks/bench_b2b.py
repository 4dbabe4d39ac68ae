"""Speed and memory of the build-to-build step (benchmark, not a test).

At 100 x 100, 25 layers, test 4 weights, pad: the controller's whole update per layer
with and without the build-to-build wrapper, builds interleaved, medians measured in
one run, for both learners of docs/build_to_build.md:

- ``lpv`` (default): per layer, after the scan, the nominal LPV kernels of the scan,
  one convolution, the running sum of (L2) and, from build 2 on, the deviation law (L7);
  after the last layer of a build, (L3) and the iterations of (L5) (the update of layer
  25 carries them, so it is reported on its own);
- ``h0``: eq. B5-B6, one record of the error spectrum, the next build's correction
  spectra in place, one inverse FFT.

The box is shared (2 cores, other jobs): next to the controller's wall-clock ``update_ms``
the law call is also timed in CPU time of this process (``time.process_time``), which
waiting for a core does not inflate. Also the learner's state in bytes after build 1 and
after the last build (it must not grow with the number of builds) and the one-off design time.

Run: ``.venv/bin/python benchmarks/bench_b2b.py [--size 100] [--rounds 4]``
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from silc_ros.laws.build_to_build import BuildToBuildOptions  # noqa: E402
from silc_ros.laws.build_to_build_lpv import LpvBuildToBuildOptions  # noqa: E402
from silc_ros.laws.presets import preset  # noqa: E402
from silc_ros.loop.campaign import CampaignLaw  # noqa: E402
from silc_ros.loop.simulator import simulate  # noqa: E402
from silc_ros.model.patterns import square_pad  # noqa: E402
from silc_ros.model.plant import PrinterConfig  # noqa: E402


class CpuTimed:
    """A design whose law's ``next_input`` calls are timed in CPU time (ms), the rest delegated."""

    def __init__(self, design):
        self.design, self.cpu_ms = design, []

    def build_law(self, transfer):
        law, log = self.design.build_law(transfer), self.cpu_ms

        class Law:
            def __getattr__(self, name):
                return getattr(law, name)

            def next_input(self, *args):
                begin = time.process_time()
                out = law.next_input(*args)
                log.append(1e3 * (time.process_time() - begin))
                return out
        return Law()

    def __getattr__(self, name):
        return getattr(self.design, name)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--rounds", type=int, default=4, help="builds timed per law (interleaved)")
    args = parser.parse_args(argv)
    config = PrinterConfig(rows=args.size, cols=args.size)
    reference = square_pad(config.shape)
    design = preset("test4")
    campaigns, design_ms = {}, {}
    for name, options in (("lpv", LpvBuildToBuildOptions()), ("h0", BuildToBuildOptions())):
        begin = time.perf_counter()
        campaigns[name] = CampaignLaw(design, config, reference, args.layers, options)
        if name == "lpv":
            assert campaigns[name].learner.certificate is not None   # (C5): once per process, a design cost
        design_ms[name] = 1e3 * (time.perf_counter() - begin)
    plain, plain_timed = [], CpuTimed(design)
    timed = {name: CpuTimed(campaign) for name, campaign in campaigns.items()}
    per_layer = {name: [] for name in campaigns}
    closing = {name: [] for name in campaigns}
    sizes = {name: [] for name in campaigns}
    for build in range(args.rounds):
        build_config = config.with_(build=build)
        plain += simulate(plain_timed, build_config, args.layers, reference=reference).series("update_ms").tolist()
        for name, campaign in campaigns.items():
            run = simulate(timed[name], build_config, args.layers, reference=reference,
                           first_pulse_width_us=campaign.first_pulse_width_us(build_config, reference))
            times = run.series("update_ms")
            per_layer[name] += times[:-1].tolist()
            closing[name].append(float(times[-1]))
            sizes[name].append(campaign.learner.memory_bytes)
    base = statistics.median(plain)
    print(f"grid {args.size} x {args.size}, {args.layers} layers, {args.rounds} builds per law, test 4 (silc_mpc), "
          "pad\n")
    print(f"controller update, within-build law only, median: {base:.3f} ms\n")
    print("| learner | added per layer (layers 1..L-1), median | p90 / max | update after layer L (median) "
          "| added per layer, mean over the build incl. layer L | state after build 1 / last | design |")
    print("|---|---|---|---|---|---|---|")
    for name in campaigns:
        times = np.array(per_layer[name])
        mean_added = (times.sum() + sum(closing[name])) / (len(times) + len(closing[name])) - base
        print(f"| {name} | **{statistics.median(times) - base:.2f} ms** | {np.percentile(times, 90):.2f} / "
              f"{times.max():.2f} ms | {statistics.median(closing[name]):.1f} ms | {mean_added:.2f} ms | "
              f"{sizes[name][0] / 2**20:.2f} / {sizes[name][-1] / 2**20:.2f} MiB | {design_ms[name]:.0f} ms |")
    cpu_base = statistics.median(plain_timed.cpu_ms)
    print("\nCPU time of the law call (this process only), median over layers 1..L-1 / after layer L:\n")
    print(f"| law | median | added by the learner | after layer L |\n|---|---|---|---|\n"
          f"| within-build law only | {cpu_base:.2f} ms | – | – |")
    for name in campaigns:
        cpu = np.array(timed[name].cpu_ms).reshape(args.rounds, args.layers)
        print(f"| {name} | {np.median(cpu[:, :-1]):.2f} ms | **{np.median(cpu[:, :-1]) - cpu_base:.2f} ms** | "
              f"{np.median(cpu[:, -1]):.1f} ms |")
    lpv = campaigns["lpv"].learner.last_solution
    print(f"\nlpv: (L5) {lpv.iterations} iterations, natural residual (L8) {lpv.residual:.2e} after the last build")
    for name in campaigns:
        added = statistics.median(per_layer[name]) - base
        print(f"ratio {name}: added per layer / 5 ms target = {added / 5.0:.2f}; "
              f"state growth over builds = {sizes[name][-1] / sizes[name][0]:.2f}x")


if __name__ == "__main__":
    main()
