"""From data to a certified controller on the emulator: identification accuracy, the paper's experiment, speed.

Run: ``PYTHONPATH=. nice -n 10 .venv/bin/python benchmarks/ident_experiment.py PART [--seeds 0-19] [--out out/ident]``
with PART one of

- ``accuracy``: a 10-layer calibration job at 100 x 100 per seed (8 random + 2 uniform layers, the
  printer's defaults), identified from its maps and scans only; against the printer's truth: every
  layer's kernel (relative Frobenius, with and without the spreading term: the LPV bias), the
  repeatable kernel against its 95 % bound, the exponent, the pooled per-layer variance, the interval
  coverage;
- ``shrinkage``: the bound and the error of the repeatable kernel for 4, 8, 16, 32 random layers;
- ``boundary``: Altın et al.'s experiment from data only: identify (seed 0), the NO-SILC design map on
  the identified intervals, designs on both sides of the predicted boundary at r = 1e-6, 25
  iterations each on the printer (run to run, the printer's defaults); predicted vs observed boundary,
  a figure;
- ``compare``: SILC-MPC test 4 designed from the identified model vs from the true nominal model,
  25 layers, the same seeds: final total error and roughness;
- ``speed``: identification of 10 layers at 100 x 100 and 1024 x 1024, the certificate of one design at
  100 x 100 (medians).

The identification never reads the printer's configuration; the truth is read only to score it.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import median_seconds  # noqa: E402

from silc_ros.analysis.certificate import certify, model_interval  # noqa: E402
from silc_ros.analysis.rmc import design_rmc, log_weight_grid, rmc_map  # noqa: E402
from silc_ros.analysis.run_to_run import turning_iteration  # noqa: E402
from silc_ros.cli.options import parse_int_list  # noqa: E402
from silc_ros.ident import CalibrationLayer, identify, make_plan  # noqa: E402
from silc_ros.laws.presets import no_silc_design, preset  # noqa: E402
from silc_ros.loop.calibration_job import print_plan  # noqa: E402
from silc_ros.loop.simulator import simulate  # noqa: E402
from silc_ros.model.plant import EjetPrinter, PrinterConfig  # noqa: E402


def calibration_job(config: PrinterConfig, random_layers: int = 8, uniform=(500.0, 2000.0), plan_seed=None):
    """The job's layers (what the lab has) and the printer's per-layer kernels (the truth)."""
    plan = make_plan(config.shape, random_layers=random_layers, uniform_pulses_us=tuple(uniform),
                     seed=config.seed if plan_seed is None else plan_seed)
    scans = print_plan(config, plan.pulse_width_us)
    layers = [CalibrationLayer(plan.pulse_width_us[i], scans[i], scans[i + 1], f"seed {config.seed}", i + 1)
              for i in range(plan.layers)]
    truth = EjetPrinter(config)
    kernels = np.stack([truth.layer_kernel(i + 1) for i in range(plan.layers)])
    random = np.array([kind == "random" for kind in plan.kinds])
    return layers, kernels[random]


def score(model, kernels: np.ndarray, config: PrinterConfig) -> dict:
    repeatable = config.kernel * (1 + config.repetitive_error)
    per_layer = [float(np.linalg.norm(k - t) / np.linalg.norm(t))
                 for k, t in zip(model.layer_kernels_nm_per_um, kernels)]
    error = float(np.linalg.norm(model.kernel_nm_per_um - repeatable))
    inside = (kernels >= model.interval_lower_nm_per_um) & (kernels <= model.interval_upper_nm_per_um)
    return {"seed": config.seed, "layer_error_max": max(per_layer), "layer_error_mean": float(np.mean(per_layer)),
            "repeatable_error_rel": error / float(np.linalg.norm(repeatable)),
            "bound_rel": model.kernel_confidence_bound_nm_per_um / float(np.linalg.norm(repeatable)),
            "within_bound": bool(error <= model.kernel_confidence_bound_nm_per_um),
            "exponent_error_rel": model.exponent / config.calibration.exponent - 1,
            "variance_ratio": model.relative_variance / (config.noise_variance / (1 + config.repetitive_error) ** 2),
            "coverage": float(inside.mean()), "scan_noise_nm": model.scan_noise_nm,
            "spreading_per_nm": model.spreading["coefficient_mean_per_nm"],
            "spreading_bias_rel": float(np.mean(model.spreading["kernel_bias_relative"]))}


def part_accuracy(seeds, out: Path) -> dict:
    rows = []
    for seed in seeds:
        config = PrinterConfig(seed=seed)
        layers, kernels = calibration_job(config)
        row = score(identify(layers), kernels, config)
        plain = identify(layers, spreading=False)
        row["layer_error_max_without_spreading"] = max(
            float(np.linalg.norm(k - t) / np.linalg.norm(t)) for k, t in zip(plain.layer_kernels_nm_per_um, kernels))
        rows.append(row)
        print(json.dumps(row), flush=True)
    summary = {"seeds": len(rows), "layer_error_max": max(r["layer_error_max"] for r in rows),
               "layer_error_max_without_spreading": max(r["layer_error_max_without_spreading"] for r in rows),
               "within_bound_fraction": float(np.mean([r["within_bound"] for r in rows])),
               "exponent_error_max": max(abs(r["exponent_error_rel"]) for r in rows),
               "variance_ratio_range": [min(r["variance_ratio"] for r in rows), max(r["variance_ratio"] for r in rows)],
               "variance_within_25_fraction": float(np.mean([abs(r["variance_ratio"] - 1) <= 0.25 for r in rows])),
               "coverage_min": min(r["coverage"] for r in rows),
               "repeatable_error_rms": float(np.sqrt(np.mean([r["repeatable_error_rel"] ** 2 for r in rows]))),
               "bound_median": float(np.median([r["bound_rel"] for r in rows]))}
    print(json.dumps(summary), flush=True)
    return {"rows": rows, "summary": summary}


def part_shrinkage(seeds, out: Path) -> dict:
    table = []
    for count in (4, 8, 16, 32):
        bounds, errors = [], []
        for seed in seeds:
            config = PrinterConfig(seed=seed)
            layers, kernels = calibration_job(config, count, ())
            s = score(identify(layers), kernels, config)
            bounds.append(s["bound_rel"])
            errors.append(s["repeatable_error_rel"])
        row = {"random_layers": count, "bound_median": float(np.median(bounds)),
               "error_rms": float(np.sqrt(np.mean(np.square(errors)))),
               "within_bound_fraction": float(np.mean(np.array(errors) <= np.array(bounds)))}
        table.append(row)
        print(json.dumps(row), flush=True)
    counts = np.array([r["random_layers"] for r in table], float)
    slope = float(np.polyfit(np.log(counts), np.log([r["bound_median"] for r in table]), 1)[0])
    print(json.dumps({"bound_slope_vs_layers_loglog": slope}), flush=True)
    return {"table": table, "slope": slope}


def rough_errors(run, increment_nm: float = 150.0) -> np.ndarray:
    """``std(e_j) / Δg_d`` per iteration: the error without its mean (run to run, ``e_j = Δg_d - (s_j - s_0)``).

    The per-layer variation of the kernel's gain moves every design's error norm by about its 17 % from
    layer to layer (the noise floor); it acts on the mean of the input. What a design that diverges
    does is grow the error at the frequencies where it inverts a plant it does not know, until the
    pulses saturate: that shows in the error without its mean.
    """
    scans = np.asarray(run.scans_nm, dtype=float)
    errors = increment_nm - (scans - run.initial_scan_nm)
    return errors.std(axis=(1, 2)) / increment_nm


def classify(rough: np.ndarray) -> tuple[str, float]:
    """'diverges' if the error without its mean ends (median of the last 5 iterations) above 3 times its
    smallest value over the first 5; else 'converges' (it decays or stays at its noise floor)."""
    ratio = float(np.median(rough[-5:]) / np.min(rough[:5]))
    return ("diverges" if ratio > 3 else "converges"), ratio


def part_boundary(seeds, out: Path, r: float = 1e-6, iterations: int = 25) -> dict:
    config = PrinterConfig(seed=seeds[0])
    layers, _ = calibration_job(config)
    model = identify(layers)
    interval = model_interval(model)
    shape = config.shape
    weights = log_weight_grid(201)
    design_map = rmc_map(interval, shape, weights, weights)
    verdict = design_map.verdict(interval.r_int)
    row = verdict[int(np.argmin(np.abs(np.log10(weights) - np.log10(r))))]
    predicted = float(weights[np.argmax(row)])
    s_values = np.logspace(-8, -1, 15)
    believed = model.nominal_config(config.with_(run_to_run=True))
    results = []
    for s in s_values:
        design = no_silc_design(1.0, float(s), r)
        rmc = design_rmc(design, interval, shape)
        outcomes = []
        for seed in seeds:
            printer = config.with_(seed=seed, run_to_run=True)
            run = simulate(design, printer, iterations, design_config=believed.with_(seed=seed), keep_maps=True)
            errors = run.series("layer_error")
            rough = rough_errors(run)
            outcome, growth = classify(rough)
            outcomes.append({"seed": seed, "outcome": outcome, "rough_ratio": growth, "final": float(errors[-1]),
                             "smallest_at": turning_iteration(errors), "errors": errors.tolist(),
                             "rough": rough.tolist()})
        row_out = {"s": float(s), "r": r, "certified": rmc.rmc, "r_max": rmc.r_max, "r_int": rmc.r_int,
                   "diverges": sum(o["outcome"] == "diverges" for o in outcomes), "runs": outcomes}
        results.append(row_out)
        print(json.dumps({k: v for k, v in row_out.items() if k != "runs"}), flush=True)
    converging = [row["s"] for row in results if row["diverges"] == 0]
    diverging = [row["s"] for row in results if row["diverges"] > 0]
    observed = min(converging) if converging else None
    # the observed boundary: between the largest diverging s and the smallest s above it that converges
    largest_bad = max(diverging) if diverging else None
    observed = min((s for s in converging if largest_bad is None or s > largest_bad), default=None)
    summary = {"predicted_smallest_s": predicted, "observed_smallest_converging_s": observed,
               "largest_diverging_s": largest_bad,
               "decades_conservative": None if observed is None else float(np.log10(predicted / observed)),
               "all_certified_converge": all(row["diverges"] == 0 for row in results if row["certified"]),
               "r_int": interval.r_int}
    print(json.dumps(summary), flush=True)
    plot_boundary(design_map, interval.r_int, results, out / "ident_boundary.png", r)
    return {"rows": results, "summary": summary}


def plot_boundary(design_map, r_int: float, results, path: Path, r: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 5), constrained_layout=True)
    log_s, log_r = np.log10(design_map.s_values), np.log10(design_map.r_values)
    ax.contourf(log_s, log_r, design_map.verdict(r_int).astype(float), levels=[0.5, 1.5], colors=["tab:blue"],
                alpha=0.15)
    ax.contour(log_s, log_r, np.log10(design_map.r_max / r_int), levels=[0.0], colors=["tab:blue"], linewidths=2)
    for row in results:
        marker = "o" if row["diverges"] == 0 else "x"
        colour = "tab:green" if row["diverges"] == 0 else "tab:red"
        ax.plot(np.log10(row["s"]), np.log10(r), marker, color=colour, ms=8, mew=2)
    ax.plot([], [], "o", color="tab:green", label="observed: converges (25 iterations)")
    ax.plot([], [], "x", color="tab:red", label="observed: diverges")
    ax.plot([], [], color="tab:blue", label=f"RMC boundary, identified intervals (r_int = {r_int:.0f} nm/µm)")
    ax.set_xlim(-8, 2)
    ax.set_ylim(-8, 2)
    ax.set_xlabel("log10 s")
    ax.set_ylabel("log10 r")
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title("NO-SILC design map from the identified model (q = 1)", fontsize=9)
    for row in results[::2]:
        errors = np.array(row["runs"][0]["rough"])
        bx.semilogy(np.arange(1, errors.size + 1), errors, "-" if row["certified"] else "--",
                    label=f"s={row['s']:.2g} {'certified' if row['certified'] else 'not certified'}")
    bx.set_xlabel("iteration")
    bx.set_ylabel("std(e_j) / Δg_d, the error without its mean (first seed)")
    bx.legend(fontsize=7, ncol=2)
    bx.grid(True, alpha=0.3)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    print(f"wrote {path}", flush=True)


def part_compare(seeds, out: Path, random_layers: int = 8) -> dict:
    rows = []
    design = preset("test4")
    for seed in seeds:
        config = PrinterConfig(seed=seed)
        layers, _ = calibration_job(config, random_layers, plan_seed=1000 + seed)
        model = identify(layers)
        nominal = simulate(design, config, 25)
        identified = simulate(design, config, 25, design_config=model.nominal_config(config))
        # the true repeatable kernel (nominal plus repetitive error) as the design model: what the
        # identification estimates, without its estimation error
        repeatable = config.with_(kernel=config.kernel * (1 + config.repetitive_error), repetitive_error=0.0)
        true_repeatable = simulate(design, config, 25, design_config=repeatable)
        row = {"seed": seed}
        for name in ("total_error", "roughness_nm"):
            a, b, c = (run.series(name)[-1] for run in (nominal, identified, true_repeatable))
            row[name] = {"nominal": float(a), "identified": float(b), "ratio": float(b / a),
                         "true_repeatable": float(c), "ratio_to_true_repeatable": float(b / c)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return {"rows": rows, "random_layers": random_layers}


def part_speed(out: Path) -> dict:
    result = {}
    for rows, repeats in ((100, 7), (1024, 3)):
        config = PrinterConfig(rows=rows, cols=rows, seed=0)
        layers, _ = calibration_job(config, 8, (500.0, 2000.0))
        result[f"identify_10_layers_{rows}"] = median_seconds(lambda layers=layers: identify(layers), repeats)
        print(json.dumps({k: v for k, v in result.items()}), flush=True)
    config = PrinterConfig(seed=0)
    model = identify(calibration_job(config)[0])
    interval = model_interval(model)

    def certificate():
        analysis = design_rmc(no_silc_design(1.0, 1e-2, 1e-3), interval, config.shape)
        return certify(analysis, interval, config.shape, 1.0, 1e-3)
    result["certificate_100"] = median_seconds(certificate, 21)
    print(json.dumps(result), flush=True)
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", choices=("accuracy", "shrinkage", "boundary", "compare", "speed"))
    parser.add_argument("--seeds", type=parse_int_list, default=list(range(20)))
    parser.add_argument("--out", type=Path, default=Path("out/ident"))
    parser.add_argument("--random-layers", type=int, default=8, help="compare: random layers of the calibration job")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    begin = time.perf_counter()
    if args.part == "speed":
        payload = part_speed(args.out)
    elif args.part == "compare":
        payload = part_compare(args.seeds, args.out, args.random_layers)
    else:
        payload = globals()[f"part_{args.part}"](args.seeds, args.out)
    payload["seconds"] = time.perf_counter() - begin
    name = args.part if args.part != "compare" or args.random_layers == 8 else f"compare_{args.random_layers}"
    (args.out / f"{name}.json").write_text(json.dumps(payload, indent=1, default=float))
    print(f"wrote {args.out / (name + '.json')} in {payload['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
