"""Build-to-build learning against the within-build laws, over the build index (issue #15 §2).

For each pattern and seed (25 layers, 100 x 100, default printer): a campaign of
``--builds`` builds with the build-to-build learner (eq. B1-B6,
docs/build_to_build.md) on top of a within-build law, and, as horizontal
references on the same seed (paired), the clipped ``silc_mpc`` law (test 4) and
the within-build constrained SILC-MPC (test 4 weights), each printed once
(build 0, the build a lone job prints). Figures after the last layer from the
scan (:func:`silc_ros.model.patterns.pattern_errors`): total error and film roughness.

The learner rides on the clipped law for pad, ring and pad + keep-out, and on the
constrained law for the staircases and flat (``--inner`` overrides).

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
from silc_ros.laws.design import DesignOptions, build_design  # noqa: E402
from silc_ros.loop.campaign import run_campaign  # noqa: E402
from silc_ros.loop.simulator import simulate  # noqa: E402
from silc_ros.model.patterns import pattern_errors  # noqa: E402
from silc_ros.model.plant import PrinterConfig  # noqa: E402

FIGURES = ("total_error", "roughness_nm")
EDGE = ("pad", "ring", "pad_keep_out")


def laws(reference):
    clipped = build_design(DesignOptions(preset="test4"), reference=reference)
    constrained = build_design(DesignOptions(preset="test4", algorithm="silc_mpc_constrained"), reference=reference)
    return {"clipped": clipped, "constrained": constrained}


def final_figures(reference, layers, scan):
    m = pattern_errors(reference, layers, scan)
    return {k: m[k] for k in FIGURES}


def run_pattern(name, seeds, builds, layers, shape, inner, options):
    reference = PATTERN_BUILDERS[name](shape)
    designs = laws(reference)
    rows = []
    for seed in seeds:
        config = PrinterConfig(rows=shape[0], cols=shape[1], seed=seed)
        refs = {label: final_figures(reference, layers, simulate(d, config, layers, reference=reference,
                                                                  keep_maps=True).scans_nm[-1])
                for label, d in designs.items()}
        law = inner or ("clipped" if name in EDGE else "constrained")
        campaign = run_campaign(designs[law], config, layers, builds, reference, options, keep_maps=True)
        per_build = [final_figures(reference, layers, run.scans_nm[-1]) for run in campaign.builds]
        rows.append({"seed": seed, "inner": law, "references": refs, "builds": per_build,
                     "mean_total_error": campaign.mean_over_layers("total_error").tolist()})
    return rows


def verdicts(name, rows):
    """The issue's criteria, per seed."""
    out = []
    for row in rows:
        builds, refs = row["builds"], row["references"]
        if name in EDGE:
            target = refs["clipped"]
            hit = [k + 1 for k, b in enumerate(builds) if all(b[f] < target[f] for f in FIGURES)]
            out.append(f"seed {row['seed']}: below clipped on both at builds {hit or 'none'}")
        else:
            target = refs["constrained"]
            ok = all(all(b[f] <= target[f] for f in FIGURES) for b in builds[1:])
            out.append(f"seed {row['seed']}: at least as good as constrained from build 2: {'yes' if ok else 'no'}")
    return out


def table(results, builds):
    print("| pattern | inner law | figure | clipped (build 0) | constrained (build 0) | "
          + " | ".join(f"build {k + 1}" for k in range(builds)) + " |")
    print("|---|---|---|---|---|" + "---|" * builds)
    for name, rows in results.items():
        for figure in FIGURES:
            def ms(values):
                return f"{np.mean(values):.4g} ± {np.std(values):.2g}"
            cells = [ms([r["builds"][k][figure] for r in rows]) for k in range(builds)]
            clipped = ms([r['references']['clipped'][figure] for r in rows])
            constrained = ms([r['references']['constrained'][figure] for r in rows])
            print(f"| {name} | {rows[0]['inner']} | {figure} | {clipped} | {constrained} | " + " | ".join(cells) + " |")


def plot(results, path, builds):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(FIGURES), len(results), figsize=(3.2 * len(results), 5.5), squeeze=False)
    for col, (name, rows) in enumerate(results.items()):
        for row_index, figure in enumerate(FIGURES):
            ax = axes[row_index, col]
            for i, row in enumerate(rows):
                color = f"C{i}"
                ax.plot(range(1, builds + 1), [b[figure] for b in row["builds"]], "o-", color=color, ms=3,
                        label=f"seed {row['seed']}")
                ax.axhline(row["references"]["clipped"][figure], color=color, ls="--", lw=0.8)
                ax.axhline(row["references"]["constrained"][figure], color=color, ls=":", lw=0.8)
            ax.set_title(f"{name}: {figure}", fontsize=8)
            ax.set_xlabel("build")
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("build-to-build (solid) vs clipped (dashed) and constrained (dotted), same seeds", fontsize=9)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--patterns", default="pad,ring,pad_keep_out,staircase,stopping_staircase,flat")
    parser.add_argument("--seeds", default="0-4", help="e.g. 0-4 or 0,2")
    parser.add_argument("--builds", type=int, default=5)
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--inner", choices=("clipped", "constrained"), help="within-build law under the learner")
    parser.add_argument("--input-weight", type=float, default=BuildToBuildOptions().input_weight)
    parser.add_argument("--plot", type=Path)
    args = parser.parse_args(argv)
    if "-" in args.seeds:
        low, high = (int(v) for v in args.seeds.split("-"))
        seeds = list(range(low, high + 1))
    else:
        seeds = [int(v) for v in args.seeds.split(",")]
    options = BuildToBuildOptions(input_weight=args.input_weight)
    start = time.perf_counter()
    results = {name: run_pattern(name, seeds, args.builds, args.layers, (args.size, args.size), args.inner, options)
               for name in args.patterns.split(",")}
    print(f"seeds {seeds}, {args.builds} builds x {args.layers} layers, {args.size} x {args.size}, "
          f"input weight {args.input_weight:g}, mean ± std over seeds (final layer)\n")
    table(results, args.builds)
    print()
    for name, rows in results.items():
        print(f"{name}: " + "; ".join(verdicts(name, rows)))
        print(f"{name}: mean total error over layers, per build (seed mean): "
              + ", ".join(f"{v:.4f}" for v in np.mean([r['mean_total_error'] for r in rows], axis=0)))
    if args.plot:
        plot(results, args.plot, args.builds)
        print(f"wrote {args.plot}")
    print(f"\n({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
