"""Constrained SILC-MPC against the clipped unconstrained law on patterns where the bounds bind.

All laws use the weights of Afkhami et al. Table 1 test 4 (SILC-MPC, N = 2, P_N = 1)
on the default 100x100 printer (LPV spreading, layer noise, 10 % repetitive
model error) for 25 layers and several seeds:

- (a) ``silc_mpc (clipped)``: the unconstrained receding-horizon law; its output
  is saturated to the pulse-width limits by the controller (and, on keep-out
  patterns, clipped to 0 there by :class:`ClippedSilcMpcLaw`);
- (b) ``silc_mpc_constrained``: the same cost minimised over the whole horizon
  under the same bounds (:mod:`silc_ros.laws.constrained_mpc`);
- (c) ``constrained m=...``: cost (8) with the spatial error weight ``W`` = 1 on
  the film and ``m`` off it (eq. W1), minimised under the bounds;
- (d) ``weighted clipped m=...``: the unconstrained minimiser of the same
  weighted cost, ``f_{l+1}`` clipped (the fair "clip the optimum" baseline);
- (e) ``constrained rho=...``: cost (8) plus the roughness weight ``λ_ρ`` times the
  film variance of every predicted error (eq. R1, :mod:`silc_ros.laws.error_norm`),
  minimised under the bounds; (f) ``roughness clipped rho=...``: its clipped
  unconstrained optimum (skipped with ``--no-weighted-clipped``).

``m = 1`` is (b) and (a) bit for bit (``W ≡ 1`` takes the unweighted path),
so it is not run again; on flat and the staircases the film is the whole grid, so
(c) = (b) and (d) = (a) there for every ``m``.

Choice of the default margin weight (one for all patterns): the ``m`` whose
worst ratio to the clipped law, over the patterns where the bounds bind and
over the four figures (total error and roughness at the last layer and their
means over layers, seed means), is smallest: the weight closest to winning on
both everywhere.

Metrics after each layer ``l`` from the scan ``s_l`` (:func:`silc_ros.model.patterns.pattern_errors`):
total error ``‖g_d(l) - s_l‖ / ‖g_d(l)‖`` over the whole grid, roughness = std
of ``e_l = g_d(l) - s_l`` over the film, and the RMS height outside the film.

Run: ``.venv/bin/python benchmarks/compare_constrained.py [--seeds 0-4] [--plot docs/constrained.png]``
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from silc_ros.laws.constrained_mpc import ClippedDesign, constrained_design  # noqa: E402
from silc_ros.laws.presets import preset  # noqa: E402
from silc_ros.loop.simulator import simulate  # noqa: E402
from silc_ros.model.patterns import pattern_errors, ring, square_pad, staircase, stopping_staircase, with_keep_out  # noqa: E402
from silc_ros.model.plant import PrinterConfig  # noqa: E402
from silc_ros.model.references import flat_film  # noqa: E402

METRICS = ("total_error", "roughness_nm", "interior_roughness_nm", "outside_rms_nm")


def pad_with_keep_out(shape):
    """Square pad with a square keep-out hole in its centre (a fifth of the side)."""
    pad = square_pad(shape)
    rows, cols = shape
    hole = np.zeros(shape, bool)
    hole[2 * rows // 5:3 * rows // 5, 2 * cols // 5:3 * cols // 5] = True
    return with_keep_out(pad, hole, "square pad with keep-out hole")


PATTERN_BUILDERS = {
    "flat": lambda shape: flat_film(shape),
    "pad": square_pad,
    "ring": ring,
    "staircase": lambda shape: staircase(shape, steps=4),
    "stopping_staircase": lambda shape: stopping_staircase(shape, steps=4, layers_per_step=5),
    "pad_keep_out": pad_with_keep_out,
}


CLIPPED, CONSTRAINED = "silc_mpc (clipped)", "silc_mpc_constrained"
#: the figures the issue asks about: at the last layer and averaged over layers 1..L
HEADLINE = ("total_error", "roughness_nm", "total_error_mean_over_layers", "roughness_nm_mean_over_layers")


def weighted_label(margin_weight, bounded=True):
    return f"{'constrained' if bounded else 'weighted clipped'} m={margin_weight:g}"


def roughness_label(roughness_weight, bounded=True):
    return f"{'constrained' if bounded else 'roughness clipped'} rho={roughness_weight:g}"


def designs(reference, calibration, margin_weights=(), unconstrained_weighted=True, roughness_weights=()):
    """The laws (a)-(f) of the module docstring for one reference."""
    weights = preset("test4").weights
    f_max = calibration.input_limits_um[1]
    bound = reference.input_upper_bound_um(f_max) if getattr(reference, "keep_out_mask", None) is not None else None
    limits = calibration.input_limits_um
    laws = {CLIPPED: ClippedDesign(weights=weights, label="silc_mpc clipped", input_limits_um=limits,
                                   upper_bound_um=bound),
            CONSTRAINED: constrained_design(weights, calibration, upper_bound_um=bound)}
    if reference.film_mask.all():
        margin_weights = ()   # no margin: W ≡ 1, (c) = (b) and (d) = (a) for every m
    for m in margin_weights:
        for bounded in (True, False) if unconstrained_weighted else (True,):
            laws[weighted_label(m, bounded)] = constrained_design(
                weights, calibration, upper_bound_um=bound, label=weighted_label(m, bounded), margin_weight=m,
                reference=reference, bound_horizon=bounded)
    for rho in roughness_weights:
        for bounded in (True, False) if unconstrained_weighted else (True,):
            laws[roughness_label(rho, bounded)] = constrained_design(
                weights, calibration, upper_bound_um=bound, label=roughness_label(rho, bounded),
                roughness_weight=rho, reference=reference, bound_horizon=bounded)
    return laws


def run_one(design, config, reference, layers):
    """Simulate and return per-layer pattern metrics plus solver diagnostics and the final scan."""
    result = simulate(design, config, layers, reference=reference, keep_maps=True)
    per_layer = [pattern_errors(reference, layer, scan) for layer, scan in enumerate(result.scans_nm, start=1)]
    return {"layers": per_layer, "update_ms": result.series("update_ms").tolist(),
            "iterations": [s["solver_iterations"] for s in result.solver],
            "residuals": [s["solver_residual"] for s in result.solver],
            "final_scan": result.scans_nm[-1], "final_pulse": result.pulse_widths_us[-1]}


def compare(patterns, seeds, layers, shape, margin_weights=(), unconstrained_weighted=True, roughness_weights=()):
    results = {}
    for name in patterns:
        reference = PATTERN_BUILDERS[name](shape)
        results[name] = {"reference": reference, "laws": {}}
        for seed in seeds:
            config = PrinterConfig(rows=shape[0], cols=shape[1], seed=seed)
            for label, design in designs(reference, config.calibration, margin_weights,
                                         unconstrained_weighted, roughness_weights).items():
                run = run_one(design, config, reference, layers)
                results[name]["laws"].setdefault(label, []).append(run)
    return results


def summarise(results):
    """Per pattern and law: mean ± std over seeds of the layer-25 metrics and of their mean over layers."""
    rows = []
    for name, entry in results.items():
        for label, runs in entry["laws"].items():
            row = {"pattern": name, "law": label, "seeds": len(runs)}
            for metric in METRICS:
                final = np.array([run["layers"][-1][metric] for run in runs])
                average = np.array([np.mean([m[metric] for m in run["layers"]]) for run in runs])
                row[metric] = (float(final.mean()), float(final.std()))
                row[metric + "_mean_over_layers"] = (float(average.mean()), float(average.std()))
            iterations = [i for run in runs for i in run["iterations"]]
            row["iterations_median"] = float(np.median(iterations)) if iterations else None
            row["iterations_max"] = int(max(iterations)) if iterations else None
            row["residual_max"] = float(max(r for run in runs for r in run["residuals"])) if iterations else None
            row["update_ms_median"] = float(np.median([t for run in runs for t in run["update_ms"]]))
            rows.append(row)
    return rows


def run_figures(run):
    """The four headline figures of one run (last layer, mean over layers)."""
    layers = run["layers"]
    return {"total_error": layers[-1]["total_error"], "roughness_nm": layers[-1]["roughness_nm"],
            "total_error_mean_over_layers": float(np.mean([m["total_error"] for m in layers])),
            "roughness_nm_mean_over_layers": float(np.mean([m["roughness_nm"] for m in layers]))}


def wins(results):
    """Per pattern and law: in how many seeds it is lower than the clipped law, per headline figure and on all four."""
    verdict = {}
    for pattern, entry in results.items():
        clipped = [run_figures(run) for run in entry["laws"][CLIPPED]]
        verdict[pattern] = {}
        for label, runs in entry["laws"].items():
            if label == CLIPPED:
                continue
            figures = [run_figures(run) for run in runs]
            lower = {m: [b[m] < a[m] for a, b in zip(clipped, figures)] for m in HEADLINE}
            counts = {m: sum(v) for m, v in lower.items()}
            counts["all four"] = sum(all(v[i] for v in lower.values()) for i in range(len(figures)))
            verdict[pattern][label] = counts
    return verdict, len(clipped)


def binding_patterns(results):
    """Patterns where the constrained law iterated at all (some bound binds)."""
    return [p for p, entry in results.items() if any(i > 0 for run in entry["laws"][CONSTRAINED]
                                                     for i in run["iterations"])]


def choose_margin_weight(rows, patterns, margin_weights):
    """The stated rule: the ``m`` with the smallest worst ratio (weighted constrained / clipped) over the
    binding patterns and the four headline figures (seed means). Returns ``(m, worst ratio)`` per ``m``."""
    table = {(r["pattern"], r["law"]): r for r in rows}
    scores = {}
    for m in margin_weights:
        ratios = [table.get((p, weighted_label(m)), table[(p, CONSTRAINED)])[f][0] / table[(p, CLIPPED)][f][0]
                  for p in patterns for f in HEADLINE]
        scores[m] = max(ratios)
    best = min(scores, key=scores.get)
    return best, scores


def markdown_table(rows, layers):
    head = (f"| pattern | law | total error @{layers} | roughness @{layers} (nm) | interior roughness @{layers} (nm) "
            f"| outside RMS @{layers} (nm) | total error, mean l=1..{layers} | roughness, mean (nm) "
            "| ADMM iters median/max | update ms median |")
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        it = "-" if r["iterations_median"] is None else f"{r['iterations_median']:.0f}/{r['iterations_max']}"
        lines.append(
            f"| {r['pattern']} | {r['law']} | {r['total_error'][0]:.4f} ± {r['total_error'][1]:.4f} "
            f"| {r['roughness_nm'][0]:.1f} ± {r['roughness_nm'][1]:.1f} "
            f"| {r['interior_roughness_nm'][0]:.1f} ± {r['interior_roughness_nm'][1]:.1f} "
            f"| {r['outside_rms_nm'][0]:.1f} ± {r['outside_rms_nm'][1]:.1f} "
            f"| {r['total_error_mean_over_layers'][0]:.4f} ± {r['total_error_mean_over_layers'][1]:.4f} "
            f"| {r['roughness_nm_mean_over_layers'][0]:.1f} ± {r['roughness_nm_mean_over_layers'][1]:.1f} "
            f"| {it} | {r['update_ms_median']:.2f} |")
    return "\n".join(lines)


def plot(results, path, margin_weight, pattern="pad"):
    """Total error and roughness per layer, the edge cross-section, and the trade-off over margin weights."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    entry = results[pattern]
    reference = entry["reference"]
    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    chosen = {CLIPPED: "tab:red", CONSTRAINED: "tab:blue", weighted_label(margin_weight): "tab:green",
              weighted_label(margin_weight, False): "tab:orange"}
    layers_done = len(entry["laws"][CLIPPED][0]["layers"])
    row = reference.shape[0] // 2
    for label, colour in chosen.items():
        runs = entry["laws"].get(label)
        if not runs:
            continue
        for ax, metric in zip(axes[0], ("total_error", "roughness_nm")):
            series = np.array([[m[metric] for m in run["layers"]] for run in runs])
            layers = np.arange(1, series.shape[1] + 1)
            mean, std = series.mean(axis=0), series.std(axis=0)
            ax.plot(layers, mean, color=colour, label=label)
            ax.fill_between(layers, mean - std, mean + std, color=colour, alpha=0.2)
        scan = np.mean([run["final_scan"][row] for run in runs], axis=0)
        axes[1, 0].plot(scan, ".-", color=colour, label=label)
    axes[1, 0].plot(reference.total_nm(layers_done)[row], "k--", label="target $g_d$")
    # trade-off: seed-mean (total error, roughness) at the last layer for every law
    for bounded, marker, colour in ((True, "o-", "tab:green"), (False, "s--", "tab:orange")):
        points = sorted((float(label.split("m=")[1]), run_figures_mean(runs)) for label, runs in entry["laws"].items()
                        if label.startswith(weighted_label(0, bounded).split(" m=")[0] + " m="))
        if not points:
            continue
        points = [(1.0, run_figures_mean(entry["laws"][CONSTRAINED if bounded else CLIPPED]))] + points[::-1]
        xs, ys = [p[1]["total_error"] for p in points], [p[1]["roughness_nm"] for p in points]
        axes[1, 1].plot(xs, ys, marker, color=colour, label=("(c) constrained" if bounded else "(d) weighted clipped")
                        + ", m = 1 … 0")
        for (m, _), x, y in zip(points, xs, ys):
            axes[1, 1].annotate(f"{m:g}", (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    clipped = run_figures_mean(entry["laws"][CLIPPED])
    axes[1, 1].plot(clipped["total_error"], clipped["roughness_nm"], "*", color="tab:red", ms=14, label=CLIPPED)
    axes[1, 1].axvline(clipped["total_error"], color="tab:red", lw=0.7)
    axes[1, 1].axhline(clipped["roughness_nm"], color="tab:red", lw=0.7)
    axes[0, 0].set(xlabel="layer", ylabel="total error ‖e_l‖/‖g_d(l)‖", title=f"{pattern}: total error")
    axes[0, 1].set(xlabel="layer", ylabel="std of e_l over film (nm)", title=f"{pattern}: roughness")
    axes[1, 0].set(xlabel="column (px)", ylabel="height (nm)",
                   xlim=(reference.shape[1] * 0.15, reference.shape[1] * 0.4),
                   title=f"{pattern}: mid-row height at the left edge, layer {layers_done}")
    axes[1, 1].set(xlabel=f"total error @{layers_done}", ylabel=f"roughness @{layers_done} (nm)",
                   title=f"{pattern}: trade-off over the margin weight m (win = below-left of the star)")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    seeds = len(entry["laws"][CLIPPED])
    fig.suptitle(f"test 4 weights, 100x100 printer, {seeds} seeds (band: ±1 std over seeds); "
                 f"chosen margin weight m = {margin_weight:g}")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_figures_mean(runs):
    """Seed means of :func:`run_figures`."""
    figures = [run_figures(run) for run in runs]
    return {m: float(np.mean([f[m] for f in figures])) for m in HEADLINE}


def parse_seeds(text):
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def parse_weights(text):
    values = [float(v) for v in text.split(",") if v.strip()]
    if any(not 0.0 <= v <= 1.0 for v in values):
        raise argparse.ArgumentTypeError("margin weights lie in [0, 1]")
    return [v for v in values if v != 1.0]           # m = 1 is the unweighted law itself


def parse_roughness_weights(text):
    values = [float(v) for v in text.split(",") if v.strip()]
    if any(not (np.isfinite(v) and v > 0) for v in values):
        raise argparse.ArgumentTypeError("roughness weights are finite and > 0")
    return values


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--patterns", default="pad,ring,pad_keep_out,staircase,stopping_staircase,flat")
    parser.add_argument("--seeds", default="0-4", help="range like 0-4")
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--margin-weights", type=parse_weights, default=parse_weights("0.5,0.3,0.2,0.1,0.05,0"),
                        help="off-film error weights m in [0, 1] of the weighted laws (c), (d); "
                             "1 = cost (8) itself (default 0.5,0.3,0.2,0.1,0.05,0; '' = none)")
    parser.add_argument("--roughness-weights", type=parse_roughness_weights, default=[],
                        help="roughness weights rho > 0 of the laws (e), (f), e.g. 1,2,4 (default none)")
    parser.add_argument("--no-weighted-clipped", action="store_true", help="skip the baselines (d) and (f)")
    parser.add_argument("--plot", help="PNG of the pad comparison")
    parser.add_argument("--json", help="write the summary rows as JSON")
    args = parser.parse_args(argv)
    patterns = [p for p in args.patterns.split(",") if p]
    start = time.perf_counter()
    results = compare(patterns, parse_seeds(args.seeds), args.layers, (args.size, args.size), args.margin_weights,
                      not args.no_weighted_clipped, args.roughness_weights)
    rows = summarise(results)
    print(markdown_table(rows, args.layers))
    print()
    verdict, seeds = wins(results)
    print(f"seeds (of {seeds}) where a law is lower than {CLIPPED} (last layer; mean over layers; all four at once):")
    for pattern, laws in verdict.items():
        for label, counts in laws.items():
            print(f"  {pattern:13s} {label:28s} " + ", ".join(f"{m} {n}" for m, n in counts.items()))
    binding = binding_patterns(results)
    chosen = None
    if args.margin_weights and binding:
        chosen, scores = choose_margin_weight(rows, binding, args.margin_weights)
        print(f"\nbinding patterns: {', '.join(binding)}")
        print("worst ratio to the clipped law over binding patterns and the four figures, per margin weight: "
              + ", ".join(f"m={m:g}: {v:.3f}" for m, v in scores.items()))
        # on patterns without a margin (W ≡ 1) the weighted law is (b)
        wins_all = all(verdict[p].get(weighted_label(chosen), verdict[p][CONSTRAINED])["all four"] == seeds
                       for p in binding)
        print(f"chosen m = {chosen:g} (smallest worst ratio); wins on all four figures in every seed on every "
              f"binding pattern: {'yes' if wins_all else 'NO'}")
    print(f"({time.perf_counter() - start:.0f} s)")
    if args.plot:
        plot(results, args.plot, chosen if chosen is not None else 0.0, "pad" if "pad" in results else patterns[0])
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "seeds_lower_than_clipped": verdict,
                                               "chosen_margin_weight": chosen}, indent=1))


if __name__ == "__main__":
    main()
