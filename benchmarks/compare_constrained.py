"""Constrained SILC-MPC against the clipped unconstrained law on patterns where the bounds bind.

Both laws use the weights of seed A Table 1 test 4 (SILC-MPC, N = 2, P_N = 1)
on the default 100x100 printer (LPV spreading, layer noise, 10 % repetitive
model error) for 25 layers and several seeds:

- ``silc_mpc (clipped)``: the unconstrained receding-horizon law; its output
  is saturated to the pulse-width limits by the controller (and, on keep-out
  patterns, clipped to 0 there by :class:`ClippedSilcMpcLaw`);
- ``silc_mpc_constrained``: the same cost minimised over the whole horizon
  under the same bounds (:mod:`silc_ros.constrained_mpc`).

Metrics after each layer ``l`` from the scan ``s_l`` (:func:`silc_ros.patterns.pattern_errors`):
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

from silc_ros.constrained_mpc import ClippedDesign, constrained_design  # noqa: E402
from silc_ros.patterns import pattern_errors, ring, square_pad, staircase, with_keep_out  # noqa: E402
from silc_ros.plant import PrinterConfig  # noqa: E402
from silc_ros.presets import preset  # noqa: E402
from silc_ros.references import flat_film  # noqa: E402
from silc_ros.simulator import simulate  # noqa: E402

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
    "pad_keep_out": pad_with_keep_out,
}


def designs(reference, calibration):
    weights = preset("test4").weights
    f_max = calibration.input_limits_um[1]
    bound = reference.input_upper_bound_um(f_max) if getattr(reference, "keep_out_mask", None) is not None else None
    limits = calibration.input_limits_um
    return {"silc_mpc (clipped)": ClippedDesign(weights=weights, label="silc_mpc clipped", input_limits_um=limits,
                                                upper_bound_um=bound),
            "silc_mpc_constrained": constrained_design(weights, calibration, upper_bound_um=bound)}


def run_one(design, config, reference, layers):
    """Simulate and return per-layer pattern metrics plus solver diagnostics and the final scan."""
    result = simulate(design, config, layers, reference=reference, keep_maps=True)
    per_layer = [pattern_errors(reference, layer, scan) for layer, scan in enumerate(result.scans_nm, start=1)]
    return {"layers": per_layer, "update_ms": result.series("update_ms").tolist(),
            "iterations": [s["solver_iterations"] for s in result.solver],
            "residuals": [s["solver_residual"] for s in result.solver],
            "final_scan": result.scans_nm[-1], "final_pulse": result.pulse_widths_us[-1]}


def compare(patterns, seeds, layers, shape):
    results = {}
    for name in patterns:
        reference = PATTERN_BUILDERS[name](shape)
        results[name] = {"reference": reference, "laws": {}}
        for seed in seeds:
            config = PrinterConfig(rows=shape[0], cols=shape[1], seed=seed)
            for label, design in designs(reference, config.calibration).items():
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


def wins(results):
    """Per pattern and metric: in how many seeds the constrained law's layer-25 value is lower."""
    verdict = {}
    for pattern, entry in results.items():
        clipped, constrained = entry["laws"]["silc_mpc (clipped)"], entry["laws"]["silc_mpc_constrained"]
        verdict[pattern] = {m: sum(b["layers"][-1][m] < a["layers"][-1][m] for a, b in zip(clipped, constrained))
                            for m in METRICS}
    return verdict, len(clipped)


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
            f"| {r['total_error_mean_over_layers'][0]:.4f} | {r['roughness_nm_mean_over_layers'][0]:.1f} "
            f"| {it} | {r['update_ms_median']:.2f} |")
    return "\n".join(lines)


def plot(results, path, pattern="pad"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    entry = results[pattern]
    reference = entry["reference"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    colours = {"silc_mpc (clipped)": "tab:red", "silc_mpc_constrained": "tab:blue"}
    for label, runs in entry["laws"].items():
        for ax, metric in zip(axes[:2], ("total_error", "roughness_nm")):
            series = np.array([[m[metric] for m in run["layers"]] for run in runs])
            layers = np.arange(1, series.shape[1] + 1)
            mean, std = series.mean(axis=0), series.std(axis=0)
            ax.plot(layers, mean, color=colours[label], label=label)
            ax.fill_between(layers, mean - std, mean + std, color=colours[label], alpha=0.2)
        row = reference.shape[0] // 2
        scan = np.mean([run["final_scan"][row] for run in runs], axis=0)
        axes[2].plot(scan, ".-", color=colours[label], label=label)
    layers_done = len(next(iter(entry["laws"].values()))[0]["layers"])
    axes[2].plot(reference.total_nm(layers_done)[reference.shape[0] // 2], "k--", label="target $g_d$")
    axes[0].set(xlabel="layer", ylabel="total error ‖e_l‖/‖g_d(l)‖", title=f"{pattern}: total error")
    axes[1].set(xlabel="layer", ylabel="std of e_l over film (nm)", title=f"{pattern}: roughness")
    axes[2].set(xlabel="column (px)", ylabel="height (nm)", xlim=(reference.shape[1] * 0.15, reference.shape[1] * 0.4),
                title=f"{pattern}: mid-row height at the left edge, layer {layers_done}")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    seeds = len(next(iter(entry["laws"].values())))
    fig.suptitle(f"test 4 weights, 100x100 printer, {seeds} seeds (band: ±1 std over seeds)")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse_seeds(text):
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--patterns", default="pad,ring,pad_keep_out,staircase,flat")
    parser.add_argument("--seeds", default="0-4", help="range like 0-4")
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--plot", help="PNG of the pad comparison")
    parser.add_argument("--json", help="write the summary rows as JSON")
    args = parser.parse_args(argv)
    patterns = [p for p in args.patterns.split(",") if p]
    start = time.perf_counter()
    results = compare(patterns, parse_seeds(args.seeds), args.layers, (args.size, args.size))
    rows = summarise(results)
    print(markdown_table(rows, args.layers))
    print()
    verdict, seeds = wins(results)
    for pattern, counts in verdict.items():
        print(f"{pattern}: seeds (of {seeds}) where the constrained law is lower at layer {args.layers}: "
              + ", ".join(f"{m} {n}" for m, n in counts.items()))
    print(f"({time.perf_counter() - start:.0f} s)")
    if args.plot:
        plot(results, args.plot, "pad" if "pad" in results else patterns[0])
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "seeds_constrained_lower": verdict}, indent=1))


if __name__ == "__main__":
    main()
