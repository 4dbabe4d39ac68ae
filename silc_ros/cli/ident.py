"""``silc-ident``: identify the droplet model and its uncertainty from a printer's calibration data.

Two steps (docs/identification.md):

1. ``silc-ident --plan PLAN.npz``: write a calibration plan, layers of random pulse widths around
   the working point and layers at uniform pulse widths; print it (``silc-sim --calibration-job
   PLAN.npz --calibration-out JOB.npz`` on the emulator, or on a printer through your own job runner);
2. ``silc-ident INPUT ... --output MODEL.json``: least squares of every layer's increment on its
   inputs over the kernel's support, the calibration exponent, the per-layer variation, the interval
   bounds of the robust-convergence analysis (Altın et al.), the scan noise and the spreading bias.

Inputs: recorded bags of this project (directories: maps and scans of one job), calibration
records ``.npz`` (``pulse_width_us`` (L, M, N) µs and ``scans_nm`` (L+1, M, N) nm), or single layers
``--layer MAP.npy BEFORE.npy AFTER.npy``. The model file then feeds ``silc-rmc --model``,
``silc-sim --model``, ``silc-cell --model`` and the controller's ``model_file`` parameter.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..ident import CalibrationLayer, IdentificationError, identify, make_plan, save_model, save_plan
from .options import parse_float_list, parse_grid

EPILOG = """\
units: pulse widths in µs, heights in nm, kernels in nm of height per µm of input f = V^(1/3);
V = V_ref (t_p / t_ref)^α. Scans determine the kernel's gain and V_ref^(1/3) only as a product, so
--reference-pulse-us and --reference-volume-fl are conventions (the working point, 1 fL, or a
droplet volume you measured); α and the kernel in nm/µm of that f are identified.

examples:
  silc-ident --plan out/plan.npz --grid 100x100                 # 8 random + 2 uniform layers
  silc-sim --calibration-job out/plan.npz --calibration-out out/calib.npz --seed 3
  silc-ident out/calib.npz --output out/model.json
  silc-cell --calibration-job out/plan.npz --bag out/calib_bag   # the same job on the ROS cell, recorded
  silc-ident out/calib_bag --output out/model.json              # a recorded job: maps + scans
  silc-ident --layer map1.npy scan0.npy scan1.npy --layer map2.npy scan1.npy scan2.npy -o model.json
  silc-rmc --model out/model.json --s 1e-2 --r 1e-3             # certified or not, with the margin
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="silc-ident", description=__doc__, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("inputs", nargs="*", type=Path,
                        help="bag directories or calibration records (.npz with pulse_width_us and scans_nm)")
    parser.add_argument("--layer", nargs=3, action="append", type=Path, metavar=("MAP", "BEFORE", "AFTER"),
                        default=[], help="one layer from .npy files: pulse-width map (µs), scans before and after (nm)")
    parser.add_argument("-o", "--output", type=Path, help="the model file to write (.json)")
    parser.add_argument("--namespace", help="cell namespace of the bags (default: the only one)")
    parser.add_argument("--job-id", help="job of the bags (default: the first)")
    fit = parser.add_argument_group("identification")
    fit.add_argument("--kernel-size", type=int, default=5, help="side of the kernel's known support, px (default 5)")
    fit.add_argument("--reference-pulse-us", type=float, default=1000.0,
                     help="t_ref of the calibration, µs (default 1000, the working point)")
    fit.add_argument("--reference-volume-fl", type=float, default=1.0,
                     help="V_ref, the droplet volume at t_ref, fL (default 1; a convention unless measured)")
    fit.add_argument("--min-pulse-us", type=float, default=0.0, help="printer's shortest pulse, µs (default 0)")
    fit.add_argument("--max-pulse-us", type=float, default=4000.0, help="printer's longest pulse, µs (default 4000)")
    fit.add_argument("--coverage", type=float, default=0.99,
                     help="fraction of per-layer kernels the interval bounds cover (default 0.99)")
    fit.add_argument("--level", type=float, default=0.95, help="confidence level of bounds and intervals (0.95)")
    fit.add_argument("--no-spreading", action="store_true",
                     help="do not fit the spreading term (I12): the kernels then keep its bias (reported)")
    plan = parser.add_argument_group("--plan (what to print)")
    plan.add_argument("--plan", type=Path, metavar="PLAN.npz", help="write a calibration plan instead of identifying")
    plan.add_argument("--grid", type=parse_grid, default=(100, 100), help="grid ROWSxCOLS of the plan (100x100)")
    plan.add_argument("--random-layers", type=int, default=8, help="layers of random pulse widths (default 8)")
    plan.add_argument("--uniform-pulses-us", type=parse_float_list, default=[500.0, 2000.0],
                      help="pulse widths of the uniform layers, µs (default 500,2000; '' for none)")
    plan.add_argument("--working-pulse-us", type=float, default=1000.0, help="centre of the random pulses, µs (1000)")
    plan.add_argument("--spread", type=float, default=0.3, help="random pulses in t_w (1 ± spread) (default 0.3)")
    plan.add_argument("--seed", type=int, default=0, help="random seed of the plan's pulses (default 0)")
    return parser


def _bag_layers(bag: Path, namespace: str | None, job_id: str | None) -> list[CalibrationLayer]:
    from ..ros.bag_record import read_cell_bag
    record = read_cell_bag(bag, namespace, job_id)
    if not record.maps:
        raise IdentificationError(f"bag {bag} has no pulse-width maps (job {record.job_id or '-'})")
    layers = []
    for layer in sorted(record.maps):
        before = 0 if record.run_to_run else layer - 1
        if layer in record.scans and before in record.scans:
            layers.append(CalibrationLayer(record.maps[layer], record.scans[before], record.scans[layer],
                                           f"{bag}", layer))
    if not layers:
        raise IdentificationError(f"bag {bag} has maps but no scans around them")
    return layers


def _record_layers(path: Path) -> list[CalibrationLayer]:
    try:
        with np.load(path, allow_pickle=False) as data:
            maps, scans = data["pulse_width_us"], data["scans_nm"]
    except (KeyError, ValueError) as exc:
        raise IdentificationError(f"{path} is not a calibration record (pulse_width_us, scans_nm): {exc}") from None
    if maps.ndim != 3 or scans.ndim != 3 or scans.shape[0] != maps.shape[0] + 1:
        raise IdentificationError(f"{path}: {maps.shape[0] if maps.ndim == 3 else '?'} maps need one more scan, "
                                  f"got scans of shape {scans.shape}")
    if maps.shape[0] == 0:
        raise IdentificationError(f"{path} has no pulse-width maps")
    return [CalibrationLayer(maps[i], scans[i], scans[i + 1], str(path), i + 1) for i in range(maps.shape[0])]


def _npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except ValueError as exc:
        raise IdentificationError(f"{path} is not a .npy array: {exc}") from None


def read_inputs(args) -> list[CalibrationLayer]:
    layers: list[CalibrationLayer] = []
    for path in args.inputs:
        if path.is_dir():
            layers += _bag_layers(path, args.namespace, args.job_id)
        elif path.suffix == ".npz":
            layers += _record_layers(path)
        else:
            raise IdentificationError(f"{path} is neither a bag directory nor a .npz calibration record")
    for number, (map_path, before, after) in enumerate(args.layer, start=1):
        layers.append(CalibrationLayer(_npy(map_path), _npy(before), _npy(after), str(map_path), number))
    return layers


def run_plan(args) -> int:
    plan = make_plan(args.grid, random_layers=args.random_layers, uniform_pulses_us=tuple(args.uniform_pulses_us),
                     working_pulse_us=args.working_pulse_us, spread=args.spread, seed=args.seed,
                     max_pulse_us=args.max_pulse_us)
    path = save_plan(plan, args.plan)
    print(f"wrote {path}: {plan.layers} layers on {plan.shape[0]}x{plan.shape[1]} "
          f"({plan.kinds.count('random')} random in {args.working_pulse_us:g} µs ± {args.spread:.0%}, uniform at "
          f"{', '.join(f'{p:g}' for p in args.uniform_pulses_us) or 'none'} µs)")
    return 0


def run_identify(args) -> int:
    if args.output is None:
        raise IdentificationError("give --output MODEL.json (or --plan PLAN.npz to write a plan)")
    if not args.inputs and not args.layer:
        raise IdentificationError("no input: give bag directories, .npz calibration records or --layer files")
    layers = read_inputs(args)
    size = args.kernel_size
    sources = sorted({layer.source for layer in layers})
    model = identify(layers, kernel_shape=(size, size), reference_pulse_us=args.reference_pulse_us,
                     reference_volume_fl=args.reference_volume_fl, min_pulse_us=args.min_pulse_us,
                     max_pulse_us=args.max_pulse_us, coverage=args.coverage, level=args.level,
                     spreading=not args.no_spreading,
                     provenance={"inputs": sources, "command": "silc-ident " + " ".join(sys.argv[1:])})
    path = save_model(model, args.output)
    print(model.summary())
    print(f"wrote {path} ({len(layers)} layers from {len(sources)} input(s))")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.plan is not None:
            if args.plan.exists() and args.plan.is_dir():
                raise IdentificationError(f"--plan {args.plan} is a directory")
            return run_plan(args)
        return run_identify(args)
    except (IdentificationError, ValueError, OSError, KeyError) as error:
        print(f"silc-ident: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
