"""``silc-rmc``: robust monotonic convergence analysis of SILC designs (Altın et al.) and layer-to-layer stability.

Four modes (one per run):

- default: the RMC figures of one NO-SILC design ``--q --s --r`` on the
  interval plant (Altın et al. Theorem 1, eq. 10-11, Sec. V-VI);
- ``--map``: the design-space map of Altın et al. Fig. 4a (``q`` fixed, ``r`` and
  ``s`` swept over [1e-10, 1e10]) with the boundaries for 1σ, 2σ, 3σ;
- ``--run-to-run``: Altın et al.'s experiment (Sec. VII-C, Fig. 4b) on the emulated
  printer, with i.i.d. interval kernels (``--plant iid``) or a persistent
  worst-case vertex plus i.i.d. variation (``--plant vertex``);
- ``--layer-stability``: spectral radius of the layer-to-layer loop of Afkhami et al. 2022's
  tests 1-6 (or ``--tests``), nominal and over a plant-error disc.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..analysis.rmc import (
    DEFAULT_TAP_SIGMA_NM_PER_UM,
    SIGMA_LEVELS,
    IntervalKernel,
    iid_interval_mean_square_gain,
    log_weight_grid,
    no_silc_rmc,
    plot_rmc_map,
    radius_matrix_norms,
    rmc_map,
)
from ..analysis.worst_vertex import worst_vertex
from ..errors import ExitCode, InputError
from ..laws.presets import preset, preset_key
from ..model.kernels import gaussian_kernel, kernel_transfer
from .model_option import add_model_argument, read_model
from .options import TESTS, add_grid_option, add_seed_options, make_parser, parse_tests, seed_list, user_input

EPILOG = """\
units: kernels and bounds in nm of height per µm of input f; r_int, r_max in nm/µm and, in
brackets, relative to the DC gain H_o(0,0). The filters are the ones the controller runs
(ControllerDesign.build_law), so the weights mean what they mean in silc-sim.

examples:
  silc-rmc --q 1 --s 1e-4 --r 1e-2                      # Altın et al.'s far-outside design, 1σ bounds
  silc-rmc --s 1e-2 --r 1e-3 --sigma-level 3 --json out/rmc.json
  silc-rmc --s 1e-3 --r 1e-2 --bounds-file bounds.json  # {"lower": [[...]], "upper": [[...]]}
  silc-rmc --map --points 201 --plot out/fig4a.png      # Altın et al. Fig. 4a, 201x201 designs
  silc-rmc --run-to-run --iterations 30 --seeds 0,1,2 --plot out/fig4b.png
  silc-rmc --run-to-run --plant vertex --sigma-level 3 --iterations 60 --plot out/fig4b_vertex.png
  silc-rmc --layer-stability --tests 1,2,3,4,5,6 --plot out/rho.png
  silc-rmc --model out/model.json --s 1e-2 --r 1e-3      # certify on identified bounds (silc-ident): exit 0/1
  silc-rmc --model out/model.json --map --plot out/map.png
"""


def build_parser() -> argparse.ArgumentParser:
    parser = make_parser("silc-rmc", description=__doc__, epilog=EPILOG)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--map", action="store_true", help="sweep r and s on a log grid (Altın et al. Fig. 4a)")
    mode.add_argument("--run-to-run", action="store_true",
                      help="run Altın et al.'s run-to-run experiment on the emulated printer (Fig. 4b)")
    mode.add_argument("--layer-stability", action="store_true",
                      help="layer-to-layer spectral radius of HO-SILC / SILC-MPC presets")
    design = parser.add_argument_group("design (NO-SILC weights, Altın et al. Sec. VII-B)")
    design.add_argument("--q", type=float, default=1.0, help="error weight, dimensionless (default 1; the map keeps "
                                                             "it fixed)")
    design.add_argument("--s", type=float, default=1e-2, help="input weight, dimensionless (default 1e-2)")
    design.add_argument("--r", type=float, default=1e-3, help="input-change weight, dimensionless (default 1e-3)")
    bounds = parser.add_argument_group("interval plant (Altın et al. Sec. III-A, VII-A)")
    bounds.add_argument("--sigma", type=float, default=DEFAULT_TAP_SIGMA_NM_PER_UM,
                        help=f"per-tap standard deviation σ, nm/µm (default {DEFAULT_TAP_SIGMA_NM_PER_UM:g})")
    bounds.add_argument("--sigma-level", type=float, metavar="A",
                        help="bounds h0 ∓ aσ with a = A, in σ (default 1, and 3 for --plant vertex; the map draws "
                             "1, 2, 3)")
    bounds.add_argument("--bounds-file", type=Path, metavar="FILE",
                        help="explicit bounds, nm/µm: .json {\"lower\": [[..]], \"upper\": [[..]]} or .npz; "
                             "overrides σ")
    grid = parser.add_argument_group("grid and kernel")
    add_grid_option(grid, sides=True)
    grid.add_argument("--kernel-size", type=int, default=5, metavar="PX",
                      help="side of the default Gaussian kernel h0, pixels (default 5)")
    sweep = parser.add_argument_group("--map")
    sweep.add_argument("--points", type=int, default=201, metavar="N", help="grid points per weight (default 201)")
    sweep.add_argument("--weight-range", type=float, nargs=2, default=(1e-10, 1e10), metavar=("LOW", "HIGH"),
                       help="range of r and s, dimensionless (default 1e-10 1e10)")
    sweep.add_argument("--designs", default="run-to-run",
                       help="designs to overlay, 's,r;s,r;...', 'run-to-run' (the --run-to-run set), 'vertex' "
                            "(the --plant vertex set) or 'none'")
    r2r = parser.add_argument_group("--run-to-run")
    r2r.add_argument("--iterations", type=int, default=30, metavar="N", help="iterations per run (default 30)")
    add_seed_options(r2r, several="printer seeds, e.g. 0-2 or 0,1,2 (default 0,1,2)")
    r2r.add_argument("--plant", choices=("iid", "vertex"), default="iid",
                     help="iid: every droplet's taps i.i.d. in h0 ± aσ each iteration; vertex: the worst vertex of "
                          "h0 ± (a - b)σ for --target, the same every iteration, plus i.i.d. ± bσ (default iid)")
    r2r.add_argument("--iid-level", type=float, default=0.25, metavar="B",
                     help="b, the i.i.d. part of --plant vertex, in σ (default 0.25)")
    r2r.add_argument("--target", default="1e-4,1e-2", metavar="S,R",
                     help="NO-SILC design the vertex is the worst for (default Altın et al.'s far design 1e-4,1e-2)")
    layer = parser.add_argument_group("--layer-stability")
    layer.add_argument("--tests", type=parse_tests, default=list(TESTS), metavar="TESTS",
                       help="Table 1 tests of Afkhami et al. 2022, e.g. 1-3 or 1,4 (default 1-6)")
    layer.add_argument("--circle-points", type=int, default=64, metavar="N",
                       help="points on the plant-error circle |ΔH| = r_int per bin (default 64)")
    add_model_argument(parser)
    out = parser.add_argument_group("output")
    out.add_argument("--json", type=Path, metavar="FILE", help="write every figure to this JSON file")
    out.add_argument("--plot", type=Path, metavar="PNG", help="write the figure of the mode to this PNG")
    return parser


def _sigma_level(args) -> float:
    if args.sigma_level is not None:
        return args.sigma_level
    return 3.0 if args.run_to_run and args.plant == "vertex" else 1.0


def _interval(args, level: float | None = None) -> IntervalKernel:
    if getattr(args, "model", None) is not None:
        from ..analysis.certificate import model_interval
        return model_interval(read_model(args.model), str(args.model))
    if args.bounds_file is not None:
        return IntervalKernel.from_file(args.bounds_file)
    return IntervalKernel.from_sigma(gaussian_kernel(args.kernel_size), args.sigma,
                                     _sigma_level(args) if level is None else level)


def _shape(args) -> tuple[int, int]:
    return tuple(args.grid)


def _write_json(path: Path | None, payload: dict) -> None:
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, default=float))
    print(f"wrote {path}")


def run_single(args) -> int:
    shape = _shape(args)
    interval = _interval(args)
    analysis = no_silc_rmc(interval, args.q, args.s, args.r, shape)
    figures = analysis.summary()
    gain = iid_interval_mean_square_gain(analysis.closed_loop, analysis.error_filter, shape,
                                         float(interval.radius.max()), interval.radius.size)
    norms = radius_matrix_norms(interval.radius, shape)
    vertex = worst_vertex(analysis.closed_loop, analysis.error_filter, interval, shape)
    dc = analysis.dc_gain
    rows = [
        ("bounds", interval.label),
        ("r_int = ‖H_r‖₁ (Prop. 3)", f"{analysis.r_int:.6g} nm/µm  [{analysis.r_int / dc:.4g} of DC gain]"),
        ("‖H_r‖₁, ‖H_r‖₂, ‖H_r‖∞", f"{norms['1']:.6g}, {norms['2']:.6g}, {norms['inf']:.6g} nm/µm"),
        ("‖T_o‖∞, T_o = L_f - L_e H_o", f"{analysis.norm_closed_loop:.6g}"),
        ("‖L_e‖∞", f"{analysis.norm_error_filter:.6g} µm/nm  [{analysis.norm_error_filter * dc:.4g} × DC gain]"),
        ("r_max (eq. 11)", f"{analysis.r_max:.6g} nm/µm  [{analysis.r_max / dc:.4g} of DC gain]"),
        ("RMC verdict r_int ≤ r_max (Thm 1)", "satisfied" if analysis.rmc else "NOT satisfied"),
        ("rate bound ‖T_o‖∞ + r_int‖L_e‖∞", f"{analysis.rate_bound:.6g}"),
        ("φ = 1/(r_max - r_int) (Sec. V)", f"{analysis.phi:.6g} µm/nm"),
        ("‖S‖∞, S(0,0) (Sec. VI)", f"{analysis.norm_sensitivity:.6g}, {figures['S_dc']:.6g}"),
        ("‖K_o‖∞, K_o(0,0) (Sec. VI-C)", f"{analysis.norm_precompensator:.6g}, {figures['K_o_dc']:.6g}"),
        ("‖P‖∞ = 1/(1-‖T_o‖∞²) (eq. 10)", f"{analysis.lyapunov_norm:.6g}"),
        ("BCCB radius min (1-|T_o|)/|L_e|", f"{analysis.bccb_radius:.6g} nm/µm (exact, spatially invariant only)"),
        ("i.i.d. interval mean-square gain G", f"{gain:.4g} (< 1: bounded dither in the simulator)"),
        ("worst BCCB member ρ(T) (V1-V2)", f"{vertex.spectral_radius:.6g} at bin {vertex.bin} "
                                           f"({'diverges' if vertex.spectral_radius > 1 else 'converges'} "
                                           "on a persistent vertex kernel; exact; V1-V2: docs/analysis.md)"),
    ]
    width = max(len(name) for name, _ in rows)
    print(f"NO-SILC q={args.q:g} s={args.s:g} r={args.r:g} on a {shape[0]}x{shape[1]} grid")
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
    certificate = None
    if args.model is not None:
        from ..analysis.certificate import certify
        certificate = certify(analysis, interval, shape, args.q, args.r,
                              f"NO-SILC q={args.q:g} s={args.s:g} r={args.r:g}")
        print(certificate.line)
    _write_json(args.json, {"design": {"q": args.q, "s": args.s, "r": args.r}, "grid": list(shape),
                            "interval": interval.as_dict(), "radius_norms": norms,
                            "figures": figures, "iid_mean_square_gain": gain, "worst_vertex": vertex.as_dict(),
                            **({"certificate": certificate.as_dict()} if certificate else {})})
    return 0 if certificate is None or certificate.certified else 1


def _overlay(spec: str) -> dict[str, tuple[float, float]]:
    from ..analysis.run_to_run import DEFAULT_DESIGNS, VERTEX_DESIGNS

    if spec == "none":
        return {}
    if spec in ("run-to-run", "vertex"):
        return {label: (s, r) for label, s, r in (DEFAULT_DESIGNS if spec == "run-to-run" else VERTEX_DESIGNS)}
    designs = {}
    for item in filter(None, spec.split(";")):
        s, r = (float(v) for v in item.split(","))
        designs[f"s={s:g} r={r:g}"] = (s, r)
    return designs


def run_map(args) -> int:
    shape = _shape(args)
    weights = log_weight_grid(args.points, *args.weight_range)
    levels = (None,) if args.bounds_file is not None or args.model is not None else SIGMA_LEVELS
    maps, payload = {}, {"q": args.q, "grid": list(shape), "weights": weights.tolist(), "levels": {}}
    begin = time.perf_counter()
    for level in levels:
        interval = _interval(args, level)
        rmc = rmc_map(interval, shape, weights, weights, args.q)
        key = 1.0 if level is None else level
        maps[key] = (rmc, interval.r_int)
        satisfied = rmc.verdict(interval.r_int)
        boundary = [float(weights[np.argmax(row)]) if row.any() else None for row in satisfied]
        payload["levels"][f"{key:g}"] = {"label": interval.label, "r_int_nm_per_um": interval.r_int,
                                         "satisfied_fraction": float(satisfied.mean()),
                                         "smallest_s_satisfied_per_r": boundary}
    seconds = time.perf_counter() - begin
    print(f"RMC map: {args.points}x{args.points} NO-SILC designs (q={args.q:g}), {shape[0]}x{shape[1]} grid, "
          f"{len(levels)} bound level(s) in {seconds:.3f} s")
    print("  level   r_int (nm/µm)   satisfied   smallest s satisfied at r = 1e-5, 1e-2, 1, 1e2")
    for key, (rmc, r_int) in maps.items():
        satisfied = rmc.verdict(r_int)
        picks = []
        for r in (1e-5, 1e-2, 1.0, 1e2):
            row = satisfied[int(np.argmin(np.abs(np.log10(weights) - np.log10(r))))]
            picks.append(f"{weights[np.argmax(row)]:.2e}" if row.any() else "none")
        print(f"  {key:g}σ    {r_int:12.4g}   {satisfied.mean():9.1%}   {', '.join(picks)}")
    if args.plot:
        plot_rmc_map(maps, args.plot, _overlay(args.designs))
        print(f"wrote {args.plot}")
    _write_json(args.json, payload)
    return 0


def run_run_to_run(args) -> int:
    from ..analysis.run_to_run import format_table, plot_run_to_run, run_experiment

    if args.model is not None:
        raise InputError("--model designs and certifies on an identified printer (the criterion, --map, "
                         "--layer-stability); --run-to-run prints on the emulator's own interval plant, which "
                         "an identified model does not describe (docs/identification.md)")
    seeds = tuple(seed_list(args, [0, 1, 2]))
    if args.iterations < 2 or not seeds:
        raise InputError("need --iterations >= 2 and at least one seed")
    from ..model.plant import PrinterConfig

    try:
        target = tuple(float(v) for v in args.target.split(","))
    except ValueError:
        target = ()
    if len(target) != 2:
        raise InputError(f"--target must be S,R (two numbers), got {args.target!r}")
    level = _sigma_level(args)
    base = PrinterConfig(rows=args.grid[0], cols=args.grid[1], kernel=gaussian_kernel(args.kernel_size))
    begin = time.perf_counter()
    result = run_experiment(q=args.q, sigma=args.sigma, level=level, iterations=args.iterations,
                            seeds=seeds, base=base, plant=args.plant, iid_level=args.iid_level, target=target)
    plant = "i.i.d." if result.plant == "iid" else (
        f"worst vertex of ± {level - result.iid_level:g}σ for s,r = {target[0]:g},{target[1]:g} "
        f"+ i.i.d. ± {result.iid_level:g}σ")
    print(f"run-to-run: kernels within h0 ± {result.halfwidth:g} nm/µm ({level:g}σ; {plant}), "
          f"{args.iterations} iterations, seeds {list(seeds)}, {time.perf_counter() - begin:.1f} s")
    if result.vertex is not None:
        print(f"  vertex tap signs (rows = y offsets): {np.sign(result.vertex.offset).astype(int).tolist()}")
    print(format_table(result))
    if args.plot:
        plot_run_to_run(result, args.plot)
        print(f"wrote {args.plot}")
    _write_json(args.json, result.as_dict())
    return 0


def run_layer_stability(args) -> int:
    from ..analysis.layer_stability import analyse_design, plot_spectral_radius_maps, spectral_radius_map

    shape = _shape(args)
    kernel = gaussian_kernel(args.kernel_size)
    radii = tuple(IntervalKernel.from_sigma(kernel, args.sigma, a).r_int for a in SIGMA_LEVELS)
    if args.model is not None:                    # the identified kernel and the r_int of its intervals
        interval = _interval(args)
        kernel, radii = interval.centre, (interval.r_int,)
    names = [preset_key(t) for t in args.tests]
    reports, maps = [], {}
    print(f"layer-to-layer loop on ({shape[0]}x{shape[1]}), plant-error discs |ΔH| ≤ r_int(aσ) = "
          + ", ".join(f"{r:g}" for r in radii) + " nm/µm")
    worst = " | ".join(f"ρ worst r_int={r:.4g}" for r in radii) if args.model is not None else "ρ worst 1σ | 2σ | 3σ"
    print(f"| test | ρ nominal (bin) | ρ at DC | layers/decade (slowest) | {worst} "
          "| stability radius nm/µm | steady total error (layers) |")
    print("|" + "---|" * (6 + len(radii)))
    for name in names:
        design = preset(name)
        report = analyse_design(design, kernel, shape, radii, args.circle_points, name)
        reports.append(report)
        transfer = kernel_transfer(kernel, shape)
        maps[name] = spectral_radius_map(design.build_law(transfer), transfer)
        worst = " | ".join(f"{report.rho_worst_case[r]:.5f}" for r in radii)
        print(f"| {name} | {report.rho_nominal:.6f} {report.worst_bin} | {report.dc_rate:.4f} | "
              f"{report.layers_per_decade:.4g} | {worst} | {report.stability_radius:.4g} | "
              f"{report.total_error_offset:.4g} |")
    if args.plot:
        plot_spectral_radius_maps(maps, shape, args.plot, "layer-to-layer spectral radius ρ(A(u,v)), nominal plant")
        print(f"wrote {args.plot}")
    _write_json(args.json, {"grid": list(shape), "radii_nm_per_um": list(radii),
                            "designs": [r.as_dict() for r in reports]})
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    run = run_map if args.map else run_run_to_run if args.run_to_run else \
        run_layer_stability if args.layer_stability else run_single
    try:
        with user_input():
            return run(args)
    except InputError as error:
        print(f"silc-rmc: error: {error}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    except OSError as error:                 # a --bounds-file that cannot be read
        print(f"silc-rmc: error: cannot read {error.filename}: {error.strerror}", file=sys.stderr)
        return ExitCode.BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
