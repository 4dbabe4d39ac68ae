"""``silc-sim``: headless layer-by-layer simulation of the e-jet cell (no ROS).

Examples
--------
    silc-sim --test 4                          # SILC-MPC, Table 1 test 4 of Afkhami et al. 2022, 25 layers
    silc-sim --law ho_silc --q 0.2 0.98 --s 0.03 --r 0.01 --layers 40   # or --q 0.2,0.98 ...
    silc-sim --compare 1-6 --seeds 0-9 --plot out/compare.png --json out/compare.json
    silc-sim --test 4 --law silc_mpc_constrained --pattern pad --margin-weight 0.5   # margin errors weigh half
    silc-sim --test 4 --law silc_mpc_constrained --pattern pad --roughness-weight 2  # film variance in the cost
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

from ..errors import ExitCode, InputError
from ..laws.build_to_build import BuildToBuildOptions
from ..laws.build_to_build_lpv import LpvBuildToBuildOptions
from ..laws.design import DesignOptions, build_design
from ..loop.campaign import CampaignResult, learner_options, run_campaign
from ..loop.controller import UpdateInfo
from ..loop.simulator import SimulationResult, simulate
from ..model.metrics import LayerMetrics
from ..model.patterns import job_reference, read_error_weights
from ..model.plant import PrinterConfig
from ..model.references import DEFAULT_INCREMENT_NM, Reference
from .model_option import add_calibration_job_arguments, add_model_argument, read_model, run_calibration_job
from .options import (
    add_campaign_arguments,
    add_grid_option,
    add_law_options,
    add_pattern_options,
    add_printer_options,
    add_seed_options,
    make_parser,
    parse_tests,
    printer_options,
    seed_list,
    user_input,
)
from .options import design_options as law_design_options


def build_parser() -> argparse.ArgumentParser:
    parser = make_parser("silc-sim", description=__doc__)
    law = parser.add_argument_group("update law (one rule in every tool: --test N, or --law with --q --s --r)")
    add_law_options(law)
    law.add_argument("--compare", type=parse_tests, metavar="TESTS",
                     help="run several Table 1 tests (e.g. 1-6 or 2,4) on the same seeds, plot them together, "
                          "print a table")
    job = parser.add_argument_group("job")
    job.add_argument("--layers", type=int, default=25, metavar="L", help="layers to print (default 25)")
    add_grid_option(job)
    add_seed_options(job, several="several seeds, e.g. 0-9 or 0,3,5 (the table shows their means)")
    add_pattern_options(job, reference_file=True)
    job.add_argument("--increment", type=float, default=DEFAULT_INCREMENT_NM, metavar="NM",
                     help="desired increment per layer at full scale, nm (default 150)")
    add_campaign_arguments(parser, "print the same part K times on fresh substrates; from build 2 on every layer "
                                   "gets what the learner learned from the previous builds")
    plant = parser.add_argument_group("printer model")
    defaults = PrinterConfig()
    add_printer_options(plant)
    plant.add_argument("--noise-variance", type=float, default=defaults.noise_variance, metavar="V",
                       help="variance of the iteration-varying kernel noise, relative to each tap, dimensionless "
                            "(default %(default)s)")
    plant.add_argument("--repetitive-error", type=float, default=defaults.repetitive_error, metavar="A",
                       help="repetitive model error Δh_rep = A·h0, dimensionless (default %(default)s)")
    plant.add_argument("--spreading", type=float, default=defaults.spreading_per_nm, metavar="K",
                       help="LPV spreading toward lower neighbours, 1/nm (default %(default)s)")
    plant.add_argument("--scan-noise", type=float, default=defaults.scan_noise_nm, metavar="NM",
                       help="AFM measurement noise std, nm (default %(default)s)")
    out = parser.add_argument_group("output")
    out.add_argument("--json", type=Path, metavar="FILE",
                     help="write {config, layers: [...]} (compare: one entry per run)")
    out.add_argument("--plot", type=Path, metavar="PNG",
                     help="PNG report: the panels (a)-(d) of Fig. 4 of Afkhami et al. 2022 of every run, and "
                          "pictures of the (first) run's part: heightmaps of the first, a middle and the last "
                          "layer (nm), the total-error map, a cross-section against the reference, the reference "
                          "of a pattern, a 3-D view")
    out.add_argument("--quiet", action="store_true", help="no progress line per layer")
    add_model_argument(parser)
    add_calibration_job_arguments(parser)
    return parser


def design_options(args: argparse.Namespace, test: int | None = None) -> DesignOptions:
    """The law of the command line (``test`` overrides ``--test``, for ``--compare``); :class:`InputError`."""
    weight_map = None if args.error_weights is None else read_error_weights(args.error_weights)
    return law_design_options(args, test, margin_weight=args.margin_weight, error_weight_map=weight_map,
                              roughness_weight=args.roughness_weight or 0.0)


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
    """The rows as a text table: ``run`` left-aligned, the figures right-aligned under their names."""
    columns = list(rows[0])
    cells = [[str(row["run"])] + [f"{row[c]:.5g}" for c in columns[1:]] for row in rows]
    widths = [max(len(name), *(len(line[i]) for line in cells)) for i, name in enumerate(columns)]
    def line(values):
        return " | ".join(v.ljust(w) if i == 0 else v.rjust(w) for i, (v, w) in enumerate(zip(values, widths)))
    header = line(columns)
    return "\n".join([header, "-" * len(header), *(line(values) for values in cells)])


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
               options: LpvBuildToBuildOptions | BuildToBuildOptions, believed: PrinterConfig | None = None) -> int:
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
                                                                progress=show,
                                                                design_config=believed and believed.with_(seed=seed)))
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
                          planned_builds=args.builds, planned_layers=args.layers,
                          label=f"silc-sim: {args.builds} builds of {args.layers} layers"
                                + ("" if args.pattern == "flat" else f", pattern {args.pattern}"))
    print(f"wrote {args.plot}")


def build_to_build_options(args: argparse.Namespace) -> LpvBuildToBuildOptions | BuildToBuildOptions:
    """The learner of ``--b2b-model`` with the weights given (the model's defaults for the rest)."""
    return learner_options(args.b2b_model, input_weight=args.b2b_input_weight, gain=args.b2b_gain,
                           roughness_weight=args.b2b_roughness_weight, iterations=args.b2b_iterations)


def _printer(args: argparse.Namespace) -> PrinterConfig:
    """The emulated printer of the command line (grid, printer options)."""
    return PrinterConfig(rows=args.grid[0], cols=args.grid[1], noise_variance=args.noise_variance,
                         repetitive_error=args.repetitive_error, spreading_per_nm=args.spreading,
                         scan_noise_nm=args.scan_noise, **printer_options(args))


def _prepare(args: argparse.Namespace):
    """``(designs, seeds, printer, reference, learner, believed printer)`` of the command line, every option
    checked (the believed printer is the ``--model``'s, else ``None``)."""
    if args.layers < 1:
        raise InputError("--layers must be at least 1")
    options = [design_options(args, n) for n in args.compare] if args.compare else [design_options(args)]
    seeds = seed_list(args)
    base = _printer(args)
    model = read_model(args.model)            # --model: the laws are designed on the identified printer
    believed = None if model is None else model.nominal_config(base)
    reference = reference_from_args(args, args.grid)
    designs = [build_design(o, calibration=(believed or base).calibration, reference=reference) for o in options]
    b2b = None
    if args.builds is not None:
        if args.builds < 1:
            raise InputError("--builds must be at least 1")
        if args.plot and (len(designs) > 1 or len(seeds) > 1):
            raise InputError("--plot with --builds draws one campaign (one law, one seed); use "
                             "benchmarks/compare_builds.py for several")
        b2b = build_to_build_options(args)
    return designs, seeds, base, reference, b2b, believed


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with user_input():
            if args.calibration_job is not None:
                return run_calibration_job(args, _printer(args).with_(seed=args.seed))
            designs, seeds, base, reference, b2b, believed = _prepare(args)
    except InputError as error:
        print(f"silc-sim: error: {error}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    except OSError as error:                  # a pattern, mask or weights file that cannot be read
        print(f"silc-sim: error: cannot read {error.filename}: {error.strerror}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    if args.builds is not None:
        return run_builds(args, designs, seeds, base, reference, b2b, believed)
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
