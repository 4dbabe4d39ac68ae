"""``silc-sim``: headless layer-by-layer simulation of the e-jet cell (no ROS).

Examples
--------
    silc-sim --test 4                          # SILC-MPC, seed A Table 1 test 4, 25 layers
    silc-sim --controller ho_silc --q 0.2 0.98 --s 0.03 --r 0.01 --layers 40
    silc-sim --compare 1,2,3,4,5,6 --seeds 0-9 --plot out/compare.png --json out/compare.json
    silc-sim --controller silc_mpc_constrained --q 0.58 0.58 0.58 --s 0.021 0.021 --r 0.007 0.007 \
             --terminal 1 --pattern pad --margin-weight 0.5     # weight margin errors half as much as film
    silc-sim --controller silc_mpc_constrained ... --pattern pad --roughness-weight 2   # film variance in the cost
    silc-sim --test 4 --builds 5 --seeds 0-4 --quiet     # a campaign: 5 builds, learning from build to build
    silc-sim --test 4 --builds 5 --pattern pad --b2b-roughness-weight 20   # smoother film, more total error
    silc-sim --test 4 --builds 3 --b2b-model h0 --b2b-input-weight 0.1 --json out/campaign.json
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..laws.build_to_build import BuildToBuildOptions
from ..laws.build_to_build_lpv import LpvBuildToBuildOptions
from ..laws.design import DesignOptions, build_design
from ..laws.presets import ALGORITHMS
from ..loop.campaign import CampaignResult, learner_options, run_campaign
from ..loop.controller import UpdateInfo
from ..loop.simulator import SimulationResult, simulate
from ..model.metrics import LayerMetrics
from ..model.patterns import PATTERNS, job_reference, read_error_weights
from ..model.plant import NOISE_MODES, PrinterConfig
from ..model.references import DEFAULT_INCREMENT_NM, Reference
from .model_option import add_calibration_job_arguments, add_model_argument, read_model, run_calibration_job
from .options import add_campaign_arguments, parse_grid, parse_int_list


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="silc-sim", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    law = parser.add_argument_group("update law (choose a preset or give weights)")
    law.add_argument("--test", type=int, choices=range(1, 7), metavar="N",
                     help="seed A Table 1 preset: 1-3 HO-SILC, 4-6 SILC-MPC (default 4)")
    law.add_argument("--controller", choices=ALGORITHMS, help="law for explicit weights --q --s --r")
    law.add_argument("--q", type=float, nargs="+", help="[q_Δe, q_1, ..., q_N] (no_silc: one value q)")
    law.add_argument("--s", type=float, nargs="+", help="input weights [s_1..s_N]")
    law.add_argument("--r", type=float, nargs="+", help="input-change weights [r_1..r_N]")
    law.add_argument("--terminal", type=float,
                     help="terminal cost P_N (silc_mpc and silc_mpc_constrained; default: the preset's, 0 with "
                          "explicit weights)")
    law.add_argument("--compare", type=parse_int_list, metavar="1,2,...",
                     help="run several presets on the same seeds, plot them together, print a table")
    job = parser.add_argument_group("job")
    job.add_argument("--layers", type=int, default=25, help="layers to print (default 25)")
    job.add_argument("--grid", type=parse_grid, default=(100, 100), help="pixels MxN at 1 µm pitch (default 100x100)")
    job.add_argument("--seed", type=int, default=0, help="random seed of the printer (default 0)")
    job.add_argument("--seeds", type=parse_int_list, help="several seeds, e.g. 0-9 (table shows means)")
    job.add_argument("--pattern", default="flat",
                     help=f"desired topography: one of {', '.join(PATTERNS)} ('-' or '_'), or a .npy / grayscale "
                          ".png heightmap (full scale = --increment per layer, black = no film), or a .npz "
                          "reference (silc-cell's DIR/cell/reference.npz); default flat")
    job.add_argument("--keep-out", type=Path, metavar="FILE",
                     help=".npy/.png mask (nonzero = nothing may be printed); needs silc_mpc or silc_mpc_constrained")
    job.add_argument("--increment", type=float, default=DEFAULT_INCREMENT_NM,
                     help="desired increment per layer at full scale, nm (default 150)")
    weight = job.add_mutually_exclusive_group()
    weight.add_argument("--margin-weight", type=float, metavar="M",
                        help="silc_mpc_constrained only: weight in [0, 1] of the predicted height errors OFF the "
                             "film (the pattern's zero-target margin and keep-out pixels) relative to the film (1) "
                             "in the cost (8). 1 = every pixel alike (today's cost, the default); smaller lets the "
                             "optimiser over-print into the margin to keep the film edge full: lower film roughness, "
                             "more material outside the film (higher total error). No effect on a flat film")
    weight.add_argument("--error-weights", type=Path, metavar="FILE",
                        help="silc_mpc_constrained only: explicit spatial error weight W(x, y) >= 0, dimensionless, "
                             "one value per pixel (.npy; or grayscale .png, white = 1); multiplies every predicted "
                             "error of the cost (8) pixel by pixel")
    job.add_argument("--roughness-weight", type=float, metavar="L", default=0.0,
                     help="silc_mpc_constrained only: weight L >= 0 (dimensionless) of the film variance of every "
                          "predicted error, added to the cost (8): L * n_film * (film roughness)^2 (eq. R1 of "
                          "docs/constrained.md). 0 = none (default); larger gives a flatter film and more "
                          "material outside it (higher total error). Combines with --margin-weight/--error-weights")
    add_campaign_arguments(parser, "print the same part K times on fresh substrates; from build 2 on every layer "
                                   "gets what the learner learned from the previous builds")
    plant = parser.add_argument_group("printer model")
    defaults = PrinterConfig()
    plant.add_argument("--noise-variance", type=float, default=defaults.noise_variance,
                       help="variance of the iteration-varying kernel noise, relative to each tap (default 0.2)")
    plant.add_argument("--noise-mode", choices=NOISE_MODES, default=defaults.noise_mode,
                       help="one noisy kernel per layer, per droplet, or uniform within interval bounds")
    plant.add_argument("--repetitive-error", type=float, default=defaults.repetitive_error,
                       help="repetitive model error Δh_rep = value·h0 (default 0.1)")
    plant.add_argument("--spreading", type=float, default=defaults.spreading_per_nm,
                       help="LPV spreading toward lower neighbours, 1/nm (default %(default)s)")
    plant.add_argument("--scan-noise", type=float, default=defaults.scan_noise_nm,
                       help="AFM measurement noise std, nm (default %(default)s)")
    out = parser.add_argument_group("output")
    out.add_argument("--json", type=Path, help="write {config, layers: [...]} (compare: one entry per run)")
    out.add_argument("--plot", type=Path,
                     help="PNG report: seed A Fig. 4 panels (a)-(d) of every run, and pictures of the (first) run's "
                          "part: heightmaps of the first, a middle and the last layer (nm), the total-error map, a "
                          "cross-section against the reference, the reference of a pattern, a 3-D view")
    out.add_argument("--quiet", action="store_true", help="no progress line per layer")
    add_model_argument(parser)
    add_calibration_job_arguments(parser)
    return parser


def design_options(args: argparse.Namespace, test: int | None = None) -> DesignOptions:
    """The law of the command line (``test`` overrides ``--test``, for ``--compare``)."""
    weight_map = None if args.error_weights is None else read_error_weights(args.error_weights)
    explicit = args.controller is not None
    if test is None and explicit and args.test is not None:
        raise ValueError("give either --test or --controller with weights, not both")
    if explicit and not (args.q and args.s and args.r):
        raise ValueError("--controller needs --q, --s and --r")
    return DesignOptions(preset=test if test is not None else (None if explicit else (args.test or 4)),
                         algorithm=args.controller, q=args.q, s=args.s, r=args.r, terminal=args.terminal,
                         margin_weight=args.margin_weight, error_weight_map=weight_map,
                         roughness_weight=args.roughness_weight)


def reference_from_args(args: argparse.Namespace, shape: tuple[int, int]) -> Reference:
    """The desired topography of ``--pattern`` / ``--keep-out`` on the grid (as ``silc-cell`` builds it)."""
    return job_reference(args.pattern, shape, args.increment, args.keep_out)


def progress_line(label: str, m: LayerMetrics, info: UpdateInfo | None = None) -> str:
    line = (f"[{label}] layer {m.layer:3d}  layer_error {m.layer_error:.4f}  total_error {m.total_error:.5f}  "
            f"roughness {m.roughness_nm:7.2f} nm  model_uncertainty {m.model_uncertainty:.4f}  "
            f"update {m.update_ms:.3f} ms")
    if info is not None and info.solver_iterations is not None:
        line += f"  solver {info.solver_iterations} it, KKT residual {info.solver_residual:.1e}"
    return line


def summary_row(label: str, runs: list[SimulationResult]) -> dict:
    """Mean over seeds of the figures the README reports."""
    def stat(name: str, select) -> float:
        return float(np.mean([select(run.series(name)) for run in runs]))
    return {
        "run": label,
        "final_layer_error": stat("layer_error", lambda s: s[-1]),
        "mean_layer_error_last10": stat("layer_error", lambda s: s[-10:].mean()),
        "final_total_error": stat("total_error", lambda s: s[-1]),
        "mean_total_error_last10": stat("total_error", lambda s: s[-10:].mean()),
        "total_error_layer5": stat("total_error", lambda s: s[min(4, len(s) - 1)]),
        "roughness_first_nm": stat("roughness_nm", lambda s: s[0]),
        "roughness_final_nm": stat("roughness_nm", lambda s: s[-1]),
        "model_uncertainty_first": stat("model_uncertainty", lambda s: s[0]),
        "model_uncertainty_final": stat("model_uncertainty", lambda s: s[-1]),
        "median_update_ms": stat("update_ms", np.median),
    }


def format_table(rows: list[dict]) -> str:
    columns = list(rows[0])
    header = " | ".join(f"{c:>12s}" if c != "run" else f"{c:<34s}" for c in columns)
    lines = [header, "-" * len(header)]
    for row in rows:
        cells = [f"{row['run']:<34s}"] + [f"{row[c]:12.5g}" for c in columns[1:]]
        lines.append(" | ".join(cells))
    return "\n".join(lines)


def campaign_rows(label: str, campaigns: list[CampaignResult]) -> list[dict]:
    """One row per build: seed means of the final and layer-mean figures."""
    rows = []
    for build in range(len(campaigns[0].builds)):
        runs = [c.builds[build] for c in campaigns]
        def mean(name, select, runs=runs):
            return float(np.mean([select(run.series(name)) for run in runs]))
        rows.append({"run": f"{label} build {build + 1}",
                     "final_total_error": mean("total_error", lambda s: s[-1]),
                     "mean_total_error": mean("total_error", np.mean),
                     "final_layer_error": mean("layer_error", lambda s: s[-1]),
                     "roughness_final_nm": mean("roughness_nm", lambda s: s[-1]),
                     "median_update_ms": mean("update_ms", np.median)})
    return rows


def run_builds(args: argparse.Namespace, designs, seeds, base: PrinterConfig, reference: Reference,
               options: LpvBuildToBuildOptions | BuildToBuildOptions) -> int:
    """``--builds K``: one campaign per law and seed; a table per build."""
    campaigns: dict[str, list[CampaignResult]] = {}
    for design in designs:
        label = design.label or design.algorithm
        for seed in seeds:
            name = label if len(seeds) == 1 else f"{label} seed {seed}"
            show = None if args.quiet else (
                lambda b, m, i, name=name: print(progress_line(f"{name} build {b + 1}", m, i), flush=True))
            campaigns.setdefault(label, []).append(run_campaign(design, base.with_(seed=seed), args.layers, args.builds,
                                                                reference, options, keep_maps=bool(args.plot),
                                                                progress=show))
    rows = [row for label, results in campaigns.items() for row in campaign_rows(label, results)]
    print()
    print(f"{len(seeds)} seed(s) {seeds[0]}..{seeds[-1]}, {args.builds} builds of {args.layers} layers, "
          f"grid {args.grid[0]}x{args.grid[1]}:")
    print(format_table(rows))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload = {"summary": rows, "campaigns": {label: [c.as_dict() for c in results]
                                                  for label, results in campaigns.items()}}
        args.json.write_text(json.dumps(payload, indent=1))
        print(f"wrote {args.json}")
    if args.plot:
        plot_campaign(args, next(iter(campaigns.items())), reference, base)
    return 0


def plot_campaign(args: argparse.Namespace, campaign: tuple[str, list[CampaignResult]], reference: Reference,
                  base: PrinterConfig) -> None:
    """``--builds K --plot FILE``: the campaign report (figures against the build index, first and last build)."""
    from ..report import write_campaign_report  # matplotlib only when drawing
    label, (result,) = campaign

    def scans(run: SimulationResult) -> dict[int, np.ndarray]:
        return {0: run.initial_scan_nm, **{n: scan for n, scan in enumerate(run.scans_nm, start=1)}}
    write_campaign_report([run.metrics for run in result.builds], args.plot,
                          f"{label} + build-to-build ({args.b2b_model}), seed {result.config['seed']}",
                          first_scans_nm=scans(result.builds[0]), last_scans_nm=scans(result.builds[-1]),
                          desired_nm=reference.total_nm(args.layers), pitch_um=base.pitch_um,
                          label=f"silc-sim: {args.builds} builds of {args.layers} layers"
                                + ("" if args.pattern == "flat" else f", pattern {args.pattern}"))
    print(f"wrote {args.plot}")


def build_to_build_options(args: argparse.Namespace) -> LpvBuildToBuildOptions | BuildToBuildOptions:
    """The learner of ``--b2b-model`` with the weights given (the model's defaults for the rest)."""
    return learner_options(args.b2b_model, input_weight=args.b2b_input_weight, gain=args.b2b_gain,
                           roughness_weight=args.b2b_roughness_weight, iterations=args.b2b_iterations)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.layers < 1:
            raise ValueError("--layers must be at least 1")
        options = [design_options(args, n) for n in args.compare] if args.compare else [design_options(args)]
        seeds = args.seeds or [args.seed]
        base = PrinterConfig(rows=args.grid[0], cols=args.grid[1], noise_variance=args.noise_variance,
                             noise_mode=args.noise_mode, repetitive_error=args.repetitive_error,
                             spreading_per_nm=args.spreading, scan_noise_nm=args.scan_noise)
        if args.calibration_job is not None:
            return run_calibration_job(args, base.with_(seed=args.seed))
        model = read_model(args.model)
        believed = None if model is None else model.nominal_config(base)
        reference = reference_from_args(args, args.grid)
        designs = [build_design(o, calibration=(believed or base).calibration, reference=reference) for o in options]
        if args.builds is not None:
            if args.builds < 1:
                raise ValueError("--builds must be at least 1")
            if args.plot and (len(designs) > 1 or len(seeds) > 1):
                raise ValueError("--plot with --builds draws one campaign (one law, one seed); use "
                                 "benchmarks/compare_builds.py for several")
            b2b = build_to_build_options(args)
    except (ValueError, OSError) as error:
        parser.error(str(error))
    if args.builds is not None:
        return run_builds(args, designs, seeds, base, reference, b2b)
    runs: dict[str, list[SimulationResult]] = {}
    for design in designs:
        label = design.label or design.algorithm
        for seed in seeds:
            name = label if len(seeds) == 1 else f"{label} seed {seed}"
            show = None if args.quiet else (lambda m, i, name=name: print(progress_line(name, m, i), flush=True))
            runs.setdefault(label, []).append(simulate(design, base.with_(seed=seed), args.layers,
                                                              reference=reference, progress=show,
                                                              keep_maps=bool(args.plot) and seed == seeds[0],
                                                              design_config=believed and believed.with_(seed=seed)))
    rows = [summary_row(label, results) for label, results in runs.items()]
    print()
    print(f"{len(seeds)} seed(s) {seeds[0]}..{seeds[-1]}, {args.layers} layers, grid {args.grid[0]}x{args.grid[1]}:")
    print(format_table(rows))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload = {"summary": rows, "runs": {label: [r.as_dict() for r in results] for label, results in runs.items()}}
        if len(runs) == 1 and len(seeds) == 1:
            payload = next(iter(runs.values()))[0].as_dict()
        args.json.write_text(json.dumps(payload, indent=1))
        print(f"wrote {args.json}")
    if args.plot:
        from ..report import write_report  # matplotlib only when drawing
        label, results = next(iter(runs.items()))     # the part's pictures show the first run
        first = results[0]
        scans = {0: first.initial_scan_nm, **{m.layer: s for m, s in zip(first.metrics, first.scans_nm)}}
        write_report({name: r[0].metrics for name, r in runs.items()}, args.plot,
                     f"seed {seeds[0]}, {args.grid[0]}x{args.grid[1]} grid", scans_nm=scans,
                     desired_nm=reference.total_nm(1 if base.run_to_run else args.layers), pitch_um=base.pitch_um,
                     part_label=f"part: {label}, seed {seeds[0]}" + (f" (pattern {args.pattern})"
                                                                     if args.pattern != "flat" else ""))
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
