"""Build-to-build learning against the within-build laws, over the build index (issue #15 §2).

For each pattern and seed (25 layers, 100 x 100, default printer): a campaign of
``--builds`` builds with a build-to-build learner on top of a within-build law, and,
as horizontal references on the same seed (paired), the clipped ``silc_mpc`` law
(test 4) and the within-build constrained SILC-MPC (test 4 weights), each printed
once (build 0, the build a lone job prints). Figures after the last layer from the
scan (:func:`silc_ros.model.patterns.pattern_errors`): total error and film roughness.

- ``--model lpv`` (default): the nominal LPV learner (eq. L1-L8 of docs/build_to_build.md);
  ``--model h0``: the ``h0`` learner (eq. B1-B6).
- The learner rides on the clipped law for pad, ring and pad + keep-out, and on the
  constrained law for the staircases and flat (``--inner`` overrides).
- Edge patterns: open-loop achievable points of each seed, constructed as (S2) of
  ``benchmarks/edge_tradeoff.py`` with the cost (L4) for each ``λ`` of ``--open-loop-weights``:
  the (S1) input on the printer's *true* frozen kernels (LPV at the clipped law's final
  scan plus the repetitive error), then ``--open-loop-passes`` Gauss–Newton passes on the
  printer itself (print ``F/L`` open loop on build 0's noise, freeze the true kernels at
  the printed topography, re-solve), every pass printed and measured. They use what a
  learner must not (the printer's repetitive error, the same noise draw every pass): a
  reference, not a law. The best point for a seed is the one the learner's last build is
  closest to on both figures: ``min_p max(TE/TE_p, R/R_p)``.
- Verdicts per seed (the issue's criteria): edge patterns, both figures below the clipped
  law's at build 3 and every later build; at the last build, within 10 % of the best
  open-loop point on both figures (``min_p max(TE/TE_p, R/R_p) <= 1.1``: no constructed
  point is more than 10 % better on both).
  Staircases: from build 2 on, both figures ``<=`` the constrained law's. Flat: against the
  inner law printed alone on the same builds' noise (paired per build): the mean of each
  figure over builds 2..K ``<=`` the paired mean.

Run: ``.venv/bin/python benchmarks/compare_builds.py [--seeds 0-4] [--builds 5] [--plot docs/build_to_build.png]``
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare_constrained import PATTERN_BUILDERS  # noqa: E402

from silc_ros.laws.build_to_build import BuildToBuildOptions  # noqa: E402
from silc_ros.laws.build_to_build_lpv import DropletKernels, LpvBuildToBuildOptions, solve_feed_forward  # noqa: E402
from silc_ros.laws.design import DesignOptions, build_design  # noqa: E402
from silc_ros.loop.campaign import run_campaign  # noqa: E402
from silc_ros.loop.simulator import simulate  # noqa: E402
from silc_ros.model.patterns import pattern_errors  # noqa: E402
from silc_ros.model.plant import EjetPrinter, PrinterConfig  # noqa: E402

FIGURES = ("total_error", "roughness_nm")
EDGE = ("pad", "ring", "pad_keep_out")
WITHIN = 1.10          # "within 10 %" of the best open-loop point: each figure <= 1.1 x its value


def laws(reference):
    clipped = build_design(DesignOptions(preset="test4"), reference=reference)
    constrained = build_design(DesignOptions(preset="test4", algorithm="silc_mpc_constrained"), reference=reference)
    return {"clipped": clipped, "constrained": constrained}


def final_figures(reference, layers, scan):
    m = pattern_errors(reference, layers, scan)
    return {k: m[k] for k in FIGURES}


def true_kernels_um(config, topography_nm):
    """The printer's own frozen kernels at a topography: LPV plus the repetitive error and offset (µm/µm)."""
    taps = np.asarray(config.kernel, dtype=float).ravel()[:, None, None]
    kernels = EjetPrinter(config).lpv_kernels(np.asarray(topography_nm, float)) + config.repetitive_error * taps
    if config.kernel_offset is not None:
        kernels = kernels + np.asarray(config.kernel_offset, float).ravel()[:, None, None]
    return kernels / 1000.0


def print_open_loop(config, reference, layers, total_input_um):
    printer = EjetPrinter(config)
    f_max = config.calibration.input_limits_um[1]
    upper = reference.input_upper_bound_um(f_max) if hasattr(reference, "input_upper_bound_um") else f_max
    pulse = config.calibration.pulse_width_us(np.clip(total_input_um / layers, 0.0, upper))
    for _ in range(layers):
        printer.print_layer(pulse)
    return printer.scan(), printer.topography_nm.copy()


def open_loop_front(config, reference, layers, clipped_scan, weights, passes, iterations):
    """(S2) with the cost (L4) for each ``λ`` of ``weights``: every printed pass (figures, ``λ``, pass)."""
    model = DropletKernels(config)
    target = np.asarray(reference.total_nm(layers), float) / 1000.0
    film = np.asarray(reference.film_mask, bool)
    f_max = config.calibration.input_limits_um[1]
    upper = layers * (reference.input_upper_bound_um(f_max) if hasattr(reference, "input_upper_bound_um")
                      else np.full(config.shape, f_max))
    substrate = EjetPrinter(config).substrate_nm / 1000.0
    points = []
    for weight in weights:
        solver = LpvBuildToBuildOptions(roughness_weight=weight, input_weight=1e-12)
        kernels = true_kernels_um(config, clipped_scan)
        total = solve_feed_forward(model, kernels, substrate, target, film, np.zeros(config.shape), upper, solver,
                                   iterations).total_input_um
        for k in range(1, passes + 1):
            scan, topography = print_open_loop(config, reference, layers, total)
            points.append({**final_figures(reference, layers, scan), "weight": weight, "pass": k})
            kernels = true_kernels_um(config, topography)
            base = topography / 1000.0 - model.forward(kernels, total)      # g ≈ g_k + H_k (F - F_k)
            total = solve_feed_forward(model, kernels, base, target, film, total, upper, solver,
                                       iterations).total_input_um
    return points


def distance_to_front(point, front):
    """``min_p max(TE/TE_p, R/R_p)`` over the open-loop points ``p``, and the ``p`` that attains it.

    ``<= 1.1`` means: some constructed open-loop point is at most 10 % better than ``point`` on *both*
    figures (the learner is within 10 % of the front; below 1 it beats that point on both).
    """
    ratios = [max(point[f] / p[f] for f in FIGURES) for p in front]
    best = int(np.argmin(ratios))
    return ratios[best], front[best]


def run_pattern(name, seeds, builds, layers, shape, inner, options, front_weights, passes, iterations):
    reference = PATTERN_BUILDERS[name](shape)
    designs = laws(reference)
    rows = []
    for seed in seeds:
        config = PrinterConfig(rows=shape[0], cols=shape[1], seed=seed)
        runs = {label: simulate(d, config, layers, reference=reference, keep_maps=True) for label, d in designs.items()}
        refs = {label: final_figures(reference, layers, run.scans_nm[-1]) for label, run in runs.items()}
        law = inner or ("clipped" if name in EDGE else "constrained")
        campaign = run_campaign(designs[law], config, layers, builds, reference, options, keep_maps=True)
        row = {"seed": seed, "inner": law, "references": refs,
               "builds": [final_figures(reference, layers, run.scans_nm[-1]) for run in campaign.builds],
               "mean_total_error": campaign.mean_over_layers("total_error").tolist()}
        if name in EDGE and isinstance(options, LpvBuildToBuildOptions):
            front = open_loop_front(config, reference, layers, runs["clipped"].scans_nm[-1], front_weights, passes,
                                    iterations)
            row["distance"], row["open_loop"] = distance_to_front(row["builds"][-1], front)
        if name == "flat":
            row["paired"] = [final_figures(reference, layers, simulate(designs[law], config.with_(build=b), layers,
                                                                       reference=reference,
                                                                       keep_maps=True).scans_nm[-1])
                             for b in range(builds)]
        rows.append(row)
    return rows


def below(point, target):
    return all(point[f] < target[f] for f in FIGURES)


def verdicts(name, rows):
    """The issue's criteria, per seed: (text, met)."""
    out = []
    for row in rows:
        builds, refs = row["builds"], row["references"]
        if name in EDGE:
            hit = [k + 1 for k, b in enumerate(builds) if below(b, refs["clipped"])]
            stays = len(builds) >= 3 and all(below(b, refs["clipped"]) for b in builds[2:])
            text = f"seed {row['seed']}: below clipped on both at builds {hit or 'none'}"
            met = stays
            if "open_loop" in row:
                best = row["open_loop"]
                text += (f"; build {len(builds)} within {100 * (row['distance'] - 1):+.1f} % of the open-loop point "
                         f"λ={best['weight']:g} pass {best['pass']} ({best['total_error']:.4f} / "
                         f"{best['roughness_nm']:.1f} nm)")
                met = met and row["distance"] <= WITHIN
        elif name == "flat":
            pairs = list(zip(builds[1:], row["paired"][1:]))
            means = {f: (np.mean([b[f] for b, _ in pairs]), np.mean([p[f] for _, p in pairs])) for f in FIGURES}
            text = f"seed {row['seed']}: builds 2-{len(builds)}, learned / paired inner law alone: " + ", ".join(
                f"{f} {a:.4g} / {b:.4g} (worse in {sum(x[f] > y[f] for x, y in pairs)} of {len(pairs)})"
                for f, (a, b) in means.items())
            met = all(a <= b for a, b in means.values())
        else:
            target = refs["constrained"]
            met = all(all(b[f] <= target[f] for f in FIGURES) for b in builds[1:])
            text = f"seed {row['seed']}: at least as good as constrained from build 2: {'yes' if met else 'no'}"
        out.append((text, met))
    return out


def ms(values):
    return f"{np.mean(values):.4g} ± {np.std(values):.2g}"


def table(results, builds):
    print("| pattern | inner law | figure | clipped (build 0) | constrained (build 0) | best open loop | "
          + " | ".join(f"build {k + 1}" for k in range(builds)) + " |")
    print("|---|---|---|---|---|---|" + "---|" * builds)
    for name, rows in results.items():
        for figure in FIGURES:
            cells = [ms([r["builds"][k][figure] for r in rows]) for k in range(builds)]
            clipped = ms([r['references']['clipped'][figure] for r in rows])
            constrained = ms([r['references']['constrained'][figure] for r in rows])
            best = ms([r["open_loop"][figure] for r in rows]) if "open_loop" in rows[0] else "–"
            print(f"| {name} | {rows[0]['inner']} | {figure} | {clipped} | {constrained} | {best} | "
                  + " | ".join(cells) + " |")


def plot(results, path, builds):
    """Figures against the build index, one curve per seed; the clipped (dashed) and constrained (dotted) laws
    as horizontal references; the best open-loop point of each seed (star) and, on the flat film, the paired
    inner law alone (crosses). The y range shows the learner and the reference it is judged against."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(FIGURES), len(results), figsize=(3.2 * len(results), 5.5), squeeze=False)
    index = range(1, builds + 1)
    for col, (name, rows) in enumerate(results.items()):
        judged = "clipped" if name in EDGE else "constrained"
        for row_index, figure in enumerate(FIGURES):
            ax = axes[row_index, col]
            shown = []
            for i, row in enumerate(rows):
                color = f"C{i}"
                curve = [b[figure] for b in row["builds"]]
                ax.plot(index, curve, "o-", color=color, ms=3, label=f"seed {row['seed']}")
                ax.axhline(row["references"]["clipped"][figure], color=color, ls="--", lw=0.8)
                ax.axhline(row["references"]["constrained"][figure], color=color, ls=":", lw=0.8)
                shown += curve + [row["references"][judged][figure]]
                if "open_loop" in row:
                    ax.plot([builds + 0.3], [row["open_loop"][figure]], "*", color=color, ms=7)
                    shown.append(row["open_loop"][figure])
                if "paired" in row:
                    paired = [p[figure] for p in row["paired"]]
                    ax.plot(index, paired, "x", color=color, ms=4)
                    shown += paired
            low, high = min(shown), max(shown)
            ax.set_ylim(low - 0.08 * (high - low), high + 0.08 * (high - low))
            ax.set_xticks(list(index))
            ax.set_title(f"{name}: {figure}", fontsize=8)
            ax.set_xlabel("build")
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("build-to-build learner (solid) vs clipped (dashed) and constrained (dotted) laws, same seeds; "
                 "* best open-loop point; x flat: the inner law alone on the same build", fontsize=9)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def parse_seeds(text):
    if "-" in text:
        low, high = (int(v) for v in text.split("-"))
        return list(range(low, high + 1))
    return [int(v) for v in text.split(",")]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--patterns", default="pad,ring,pad_keep_out,staircase,stopping_staircase,flat")
    parser.add_argument("--seeds", default="0-4", help="e.g. 0-4 or 0,2")
    parser.add_argument("--builds", type=int, default=5)
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--inner", choices=("clipped", "constrained"), help="within-build law under the learner")
    parser.add_argument("--model", choices=("lpv", "h0"), default="lpv", help="the learner (default lpv)")
    parser.add_argument("--input-weight", type=float, help="μ (lpv) or s_b (h0) of the build-domain cost")
    parser.add_argument("--roughness-weight", type=float, default=LpvBuildToBuildOptions().roughness_weight,
                        help="λ of (L4), lpv only")
    parser.add_argument("--open-loop-weights", default="11,20,30,50", help="λ of the (S2) open-loop points")
    parser.add_argument("--open-loop-passes", type=int, default=3, help="(S2) passes per λ")
    parser.add_argument("--open-loop-iterations", type=int, default=300, help="(L5) iterations per (S2) solve")
    parser.add_argument("--plot", type=Path)
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    if args.model == "h0":
        options = BuildToBuildOptions(**({} if args.input_weight is None else {"input_weight": args.input_weight}))
    else:
        options = LpvBuildToBuildOptions(roughness_weight=args.roughness_weight,
                                         **({} if args.input_weight is None else {"input_weight": args.input_weight}))
    start = time.perf_counter()
    results = {name: run_pattern(name, seeds, args.builds, args.layers, (args.size, args.size), args.inner, options,
                                 [float(v) for v in args.open_loop_weights.split(",")], args.open_loop_passes,
                                 args.open_loop_iterations)
               for name in args.patterns.split(",")}
    print(f"seeds {seeds}, {args.builds} builds x {args.layers} layers, {args.size} x {args.size}, "
          f"learner {options.as_dict()}, mean ± std over seeds (final layer)\n")
    table(results, args.builds)
    print()
    for name, rows in results.items():
        found = verdicts(name, rows)
        print(f"{name}: criterion met in {sum(met for _, met in found)} of {len(found)} seeds")
        for text, _ in found:
            print(f"  {text}")
        print("  mean total error over layers, per build (seed mean): "
              + ", ".join(f"{v:.4f}" for v in np.mean([r['mean_total_error'] for r in rows], axis=0)))
    if args.plot:
        plot(results, args.plot, args.builds)
        print(f"wrote {args.plot}")
    print(f"\n({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
