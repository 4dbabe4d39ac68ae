"""What a print farm sees: build-to-build learning over many seeds, with confidence intervals and tests.

For each pattern and evaluation seed (25 layers, 100 x 100, default printer): the single print
(the clipped ``silc_mpc`` law of test 4 printed once, build 0, what a lone job prints) and a
campaign of ``--builds`` builds with the build-to-build learner on top of the same law
(``run_campaign``, what ``silc-sim --test 4 --builds K --pattern P --seeds ...`` runs). Figures
after the last layer from the scan (:func:`silc_ros.model.patterns.pattern_errors`): total error
and film roughness (nm).

Patterns: the pad, the ring, a pad with a keep-out hole of another size and place than
``compare_constrained.py``'s (22 x 22 px, off centre), and an L-shaped part given as a user
heightmap (:func:`silc_ros.model.patterns.heightmap_reference`, as ``--pattern L.npy`` loads it);
``flat`` (the constrained law, as in ``docs/build_to_build.md``) is paired per build with the law
alone on the same builds' noise.

Criteria (docs/build_to_build.md, "What a print farm sees"):

- expectation: for every pattern and figure, no step ``k -> k+1`` (``k = 1..K-1``) rises
  significantly: paired one-sided Wilcoxon signed-rank test (``scipy.stats.wilcoxon``,
  ``alternative="greater"`` on ``x_{k+1} - x_k`` over the seeds) at 5 %, Holm-corrected over the
  ``K-1`` steps; and the seed mean at build ``K`` <= the seed mean at build 2;
- per part: at build 3 and every later build both figures below the single print's in >= 90 % of
  the (seed, pattern) pairs, and no pair worse than its single print by more than the seed-to-seed
  standard deviation of build 1 of that pattern;
- flat: per seed, the mean over builds 2..K of the total error not above the law alone's by more
  than one standard error of the paired difference, and the roughness equal (within one standard error).

The seeds must not be the tuning seeds (:data:`TUNING_SEEDS`). Every finished (pattern, seed) is
appended to ``--results`` (JSON lines) at once, and a run with the same file skips what is there:
a killed run continues where it stopped. ``--report-only`` reads the file and reports.

Run: ``nice -n 10 .venv/bin/python benchmarks/compare_builds.py --seeds 100-119 --builds 10
--results out/farm.jsonl --plot docs/build_to_build_farm.png [--workers 2]``
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
import scipy.stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from silc_ros.laws.build_to_build_lpv import STEPS, LpvBuildToBuildOptions  # noqa: E402
from silc_ros.laws.design import DesignOptions, build_design  # noqa: E402
from silc_ros.loop.campaign import run_campaign  # noqa: E402
from silc_ros.loop.simulator import simulate  # noqa: E402
from silc_ros.model.patterns import (  # noqa: E402
    DEFAULT_INCREMENT_NM,
    heightmap_reference,
    pattern_errors,
    ring,
    square_pad,
    with_keep_out,
)
from silc_ros.model.plant import PrinterConfig  # noqa: E402
from silc_ros.model.references import flat_film  # noqa: E402

FIGURES = ("total_error", "roughness_nm")
#: Seeds the learner's weights and the certificate's defaults were tuned on (never evaluation seeds).
TUNING_SEEDS = tuple(range(0, 5))
ALPHA = 0.05
SHARE = 0.90


def pad_with_offset_keep_out(shape):
    """Square pad with a 22 % keep-out hole off its centre (another size and place than the centred fifth)."""
    rows, cols = shape
    hole = np.zeros(shape, bool)
    hole[int(0.30 * rows):int(0.52 * rows), int(0.46 * cols):int(0.68 * cols)] = True
    return with_keep_out(square_pad(shape), hole, "square pad with an off-centre keep-out hole")


def l_shape_heightmap(shape):
    """A user's L-shaped part as a 0/1 heightmap (what ``--pattern L.npy`` loads)."""
    rows, cols = shape
    part = np.zeros(shape)
    part[int(0.2 * rows):int(0.8 * rows), int(0.2 * cols):int(0.45 * cols)] = 1.0
    part[int(0.55 * rows):int(0.8 * rows), int(0.2 * cols):int(0.8 * cols)] = 1.0
    return heightmap_reference(part, increment_nm=DEFAULT_INCREMENT_NM, name="L-shaped heightmap")


PATTERNS = {"pad": square_pad, "ring": ring, "pad_keep_out": pad_with_offset_keep_out,
            "l_shape": l_shape_heightmap, "flat": flat_film}


def figures(reference, layers, scan):
    m = pattern_errors(reference, layers, scan)
    return {k: float(m[k]) for k in FIGURES}


def run_pair(pattern, seed, builds, layers, size, fields):
    """One (pattern, seed): the single print and the campaign's builds (and, flat, the paired law alone)."""
    shape = (size, size)
    reference = PATTERNS[pattern](shape)
    algorithm = "silc_mpc_constrained" if pattern == "flat" else "silc_mpc"
    design = build_design(DesignOptions(preset="test4", algorithm=algorithm), reference=reference)
    config = PrinterConfig(rows=size, cols=size, seed=seed)
    options = LpvBuildToBuildOptions(**fields)
    campaign = run_campaign(design, config, layers, builds, reference, options, keep_maps=True)
    built = [figures(reference, layers, b.scans_nm[-1]) for b in campaign.builds]
    # build 1 of a campaign is the lone job bit for bit (test_first_build_is_simulate_bit_for_bit): the single print
    row = {"pattern": pattern, "seed": seed, "builds": built, "single": dict(built[0]), "options": options.as_dict(),
           "layers": layers, "size": size}
    if pattern == "flat":
        row["paired"] = [figures(reference, layers, simulate(design, config.with_(build=b), layers,
                                                             reference=reference, keep_maps=True).scans_nm[-1])
                         for b in range(builds)]
    return row


def same_learner(recorded, wanted):
    """The recorded options are the wanted ones; an option a row predates must be at its default.

    (A row written before an option existed ran the learner without it, which is the option's default
    behaviour on that part: ``shrink`` changes only parts invariant under some translation, e.g. flat.)
    """
    defaults = LpvBuildToBuildOptions().as_dict()
    return all(recorded.get(k, defaults[k]) == v for k, v in wanted.items())


def key(row):
    return row["pattern"], row["seed"], json.dumps(row["options"], sort_keys=True), len(row["builds"])


def holm(p_values):
    """Holm's step-down adjusted p-values (scipy has no Holm; statsmodels is not installed)."""
    p = np.asarray(p_values, dtype=float)
    order = np.argsort(p)
    adjusted = np.maximum.accumulate((len(p) - np.arange(len(p))) * p[order])
    out = np.empty_like(p)
    out[order] = np.minimum(adjusted, 1.0)
    return out


def mean_ci(values, confidence=0.95):
    """Seed mean and the half width of its t confidence interval."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return float(values.mean()), float("nan")
    return float(values.mean()), float(scipy.stats.t.ppf(0.5 + confidence / 2, len(values) - 1)
                                       * values.std(ddof=1) / np.sqrt(len(values)))


def series(rows, figure):
    """``(seeds, builds)`` of one figure and the single prints ``(seeds,)``."""
    return (np.array([[b[figure] for b in r["builds"]] for r in rows]),
            np.array([r["single"][figure] for r in rows]))


def step_tests(values):
    """Per step ``k -> k+1``: Wilcoxon one-sided p (rise), Holm-adjusted p."""
    raw = []
    for k in range(values.shape[1] - 1):
        diff = values[:, k + 1] - values[:, k]
        raw.append(1.0 if np.all(diff == 0) else float(scipy.stats.wilcoxon(diff, alternative="greater").pvalue))
    return np.array(raw), holm(raw)


def analyse(by_pattern):
    """The criteria per pattern and figure (and pooled over the edge patterns' pairs)."""
    report = {}
    pooled = {}
    for pattern, rows in by_pattern.items():
        if pattern == "flat":
            report[pattern] = flat_verdicts(rows)
            continue
        entry = {}
        both_below = np.array([[all(b[f] < r["single"][f] for f in FIGURES) for b in r["builds"]] for r in rows])
        for figure in FIGURES:
            values, single = series(rows, figure)
            raw, adjusted = step_tests(values)
            spread = values[:, 0].std(ddof=1)
            excess = values - single[:, None]
            entry[figure] = {
                "mean_ci": [mean_ci(values[:, k]) for k in range(values.shape[1])], "single_ci": mean_ci(single),
                "p_rise": raw.tolist(), "p_rise_holm": adjusted.tolist(),
                "no_significant_rise": bool(np.all(adjusted >= ALPHA)),
                "last_at_or_below_build_2": bool(values[:, -1].mean() <= values[:, 1].mean()),
                "build_1_spread": float(spread),
                "worst_excess_from_build_3": float(excess[:, 2:].max()),
                "within_spread": bool(excess[:, 2:].max() <= spread)}
        share = both_below.mean(axis=0)
        entry["share_both_below"] = share.tolist()
        entry["share_met"] = bool(np.all(share[2:] >= SHARE))
        report[pattern] = entry
        pooled[pattern] = both_below
    if pooled:
        stacked = np.concatenate(list(pooled.values()))
        report["pooled"] = {"pairs": int(stacked.shape[0]), "share_both_below": stacked.mean(axis=0).tolist(),
                            "share_met": bool(np.all(stacked.mean(axis=0)[2:] >= SHARE))}
    return report


def flat_verdicts(rows):
    out = []
    for r in rows:
        entry = {"seed": r["seed"]}
        for figure in FIGURES:
            learned = np.array([b[figure] for b in r["builds"][1:]])
            paired = np.array([p[figure] for p in r["paired"][1:]])
            diff = learned - paired
            se = diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("nan")
            entry[figure] = {"learned": float(learned.mean()), "paired": float(paired.mean()), "se": float(se),
                             "met": bool(diff.mean() <= se)}
        out.append(entry)
    return out


def print_report(by_pattern, report, builds):
    shown = [k for k in (1, 2, 3, 5, builds) if k <= builds]
    shown = sorted(set(shown))
    print("Seed mean ± 95 % CI (t), final layer.\n")
    print("| pattern | figure | single print | " + " | ".join(f"build {k}" for k in shown)
          + " | no significant rise (min Holm p) | build K ≤ build 2 | worst excess from build 3 / build-1 spread |")
    print("|---|---|---|" + "---|" * len(shown) + "---|---|---|")
    for pattern, entry in report.items():
        if pattern in ("pooled", "flat"):
            continue
        for figure in FIGURES:
            e = entry[figure]
            cells = [f"{e['mean_ci'][k - 1][0]:.4g} ± {e['mean_ci'][k - 1][1]:.2g}" for k in shown]
            print(f"| {pattern} | {figure} | {e['single_ci'][0]:.4g} ± {e['single_ci'][1]:.2g} | "
                  + " | ".join(cells)
                  + f" | {'yes' if e['no_significant_rise'] else 'NO'} ({min(e['p_rise_holm']):.3g}) | "
                    f"{'yes' if e['last_at_or_below_build_2'] else 'NO'} | "
                    f"{e['worst_excess_from_build_3']:+.4g} / {e['build_1_spread']:.4g} "
                    f"({'yes' if e['within_spread'] else 'NO'}) |")
    print("\nSummary (total error / film roughness nm, seed means):\n")
    print("| pattern | seeds | single print | build 2 | build 3 | build K | no significant rise | build K ≤ build 2 "
          "| both below the single print from build 3 (worst build) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for pattern, entry in report.items():
        if pattern in ("pooled", "flat"):
            continue
        te, ro = entry["total_error"], entry["roughness_nm"]

        def pair(k, te=te, ro=ro):
            return f"{te['mean_ci'][k][0]:.4f} / {ro['mean_ci'][k][0]:.1f}"
        share = entry["share_both_below"][2:]
        print(f"| {pattern} | {len(by_pattern[pattern])} | {te['single_ci'][0]:.4f} / {ro['single_ci'][0]:.1f} | "
              f"{pair(1)} | {pair(2)} | {pair(builds - 1)} | "
              f"{'yes' if te['no_significant_rise'] and ro['no_significant_rise'] else 'NO'} | "
              f"{'yes' if te['last_at_or_below_build_2'] else 'NO'} / "
              f"{'yes' if ro['last_at_or_below_build_2'] else 'NO'} | "
              f"{100 * min(share):.0f} % (build {3 + int(np.argmin(share))}) |")
    print("\nShare of seeds with both figures below the single print, builds 1..K:\n")
    for pattern, entry in report.items():
        if pattern == "flat":
            continue
        share = entry["share_both_below"]
        label = f"pooled ({entry['pairs']} pairs)" if pattern == "pooled" else pattern
        print(f"- {label}: " + ", ".join(f"{100 * s:.0f} %" for s in share)
              + f" -> {'met' if entry['share_met'] else 'NOT met'} (>= {100 * SHARE:.0f} % from build 3)")
    if "flat" in report:
        print("\nFlat film, builds 2..K, learned / law alone on the same builds (mean, one SE of the difference):\n")
        for e in report["flat"]:
            print(f"- seed {e['seed']}: " + "; ".join(
                f"{f} {e[f]['learned']:.4g} / {e[f]['paired']:.4g} (SE {e[f]['se']:.2g}, "
                f"{'met' if e[f]['met'] else 'NOT met'})" for f in FIGURES))
    print("\nHolm-adjusted p of a rise per step 1->2 .. (K-1)->K:\n")
    for pattern, entry in report.items():
        if pattern in ("pooled", "flat"):
            continue
        for figure in FIGURES:
            print(f"- {pattern} {figure}: " + ", ".join(f"{p:.2g}" for p in entry[figure]["p_rise_holm"]))


def plot(by_pattern, report, path, builds):
    """Builds on the x axis, seed mean ± 95 % CI per pattern; the single print as a band (mean ± CI)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [p for p in by_pattern if p != "flat"]
    fig, axes = plt.subplots(len(FIGURES), len(names), figsize=(3.3 * len(names), 5.6), squeeze=False)
    index = np.arange(1, builds + 1)
    for col, name in enumerate(names):
        for row, figure in enumerate(FIGURES):
            ax, e = axes[row, col], report[name][figure]
            mean = np.array([m for m, _ in e["mean_ci"]])
            half = np.array([h for _, h in e["mean_ci"]])
            single, single_half = e["single_ci"]
            ax.axhspan(single - single_half, single + single_half, color="0.8", label="single print (mean ± CI)")
            ax.axhline(single, color="0.5", lw=0.8)
            ax.errorbar(index, mean, yerr=half, fmt="o-", ms=3, capsize=2, color="C0", label="learner (mean ± CI)")
            ax.set_xticks(index)
            ax.set_title(f"{name}: {figure}", fontsize=8)
            ax.set_xlabel("build")
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6)
    seeds = len(next(iter(by_pattern.values())))
    fig.suptitle(f"build-to-build learner over {seeds} evaluation seeds: seed mean ± 95 % CI; "
                 "grey band: the single print (clipped law)", fontsize=9)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def parse_seeds(text):
    if "-" in text:
        low, high = (int(v) for v in text.split("-"))
        return list(range(low, high + 1))
    return [int(v) for v in text.split(",")]


def load(path):
    rows = []
    if path and Path(path).exists():
        with open(path) as handle:
            rows = [json.loads(line) for line in handle if line.strip()]
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--patterns", default="pad,ring,pad_keep_out,l_shape",
                        help=f"comma-separated, of {', '.join(PATTERNS)}")
    parser.add_argument("--seeds", default="100-119", help="evaluation seeds, e.g. 100-119 (not the tuning seeds "
                        f"{TUNING_SEEDS[0]}-{TUNING_SEEDS[-1]})")
    parser.add_argument("--builds", type=int, default=10)
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--step", choices=STEPS, default=LpvBuildToBuildOptions().step,
                        help="the learner's build-to-build step (default: the certified gain)")
    parser.add_argument("--workers", type=int, default=1, help="processes (the box is shared: keep it small)")
    parser.add_argument("--results", type=Path, help="JSON lines, appended per (pattern, seed); reused on rerun")
    parser.add_argument("--report-only", action="store_true", help="report what --results holds, run nothing")
    parser.add_argument("--plot", type=Path)
    parser.add_argument("--allow-tuning-seeds", action="store_true", help="for tuning runs only")
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    patterns = args.patterns.split(",")
    unknown = [p for p in patterns if p not in PATTERNS]
    if unknown:
        parser.error(f"unknown pattern(s) {', '.join(unknown)}")
    if set(seeds) & set(TUNING_SEEDS) and not args.allow_tuning_seeds:
        parser.error(f"seeds {sorted(set(seeds) & set(TUNING_SEEDS))} are tuning seeds; evaluate on others")
    options = LpvBuildToBuildOptions(step=args.step)
    done = {key(r): r for r in load(args.results)}
    todo = [(p, s) for s in seeds for p in patterns            # seed by seed: a partial run covers every pattern
            if not any(r["pattern"] == p and r["seed"] == s and len(r["builds"]) == args.builds
                       and same_learner(r["options"], options.as_dict()) for r in done.values())]
    start = time.perf_counter()
    if todo and not args.report_only:
        print(f"{len(todo)} (pattern, seed) to run, {len(done)} in {args.results}", flush=True)
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = [pool.submit(run_pair, p, s, args.builds, args.layers, args.size,
                                   dataclasses.asdict(options))
                       for p, s in todo]
            for future in as_completed(futures):
                row = future.result()
                done[key(row)] = row
                if args.results:
                    args.results.parent.mkdir(parents=True, exist_ok=True)
                    with open(args.results, "a") as handle:
                        handle.write(json.dumps(row) + "\n")
                print(f"  {row['pattern']} seed {row['seed']} done ({time.perf_counter() - start:.0f} s)", flush=True)
    by_pattern = {p: sorted((r for r in done.values() if r["pattern"] == p and r["seed"] in seeds
                             and same_learner(r["options"], options.as_dict())
                             and len(r["builds"]) == args.builds), key=lambda r: r["seed"]) for p in patterns}
    by_pattern = {p: rows for p, rows in by_pattern.items() if rows}
    if not by_pattern:
        print("nothing to report")
        return
    print(f"\nseeds {sorted({r['seed'] for rows in by_pattern.values() for r in rows})} "
          f"({', '.join(f'{p}: {len(rows)}' for p, rows in by_pattern.items())}), {args.builds} builds x "
          f"{args.layers} layers, {args.size} x {args.size}, learner {options.as_dict()}\n")
    report = analyse(by_pattern)
    print_report(by_pattern, report, args.builds)
    if args.plot:
        plot(by_pattern, report, args.plot, args.builds)
        print(f"\nwrote {args.plot}")
    print(f"\n({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
