"""``silc-virtual-lab``: the printer PC and the AFM of a lab, simulated, on the other side of the exchange directory.

Watches ``DIR/outbox`` for layers with ``READY``, prints each map with the simulated printer (the
configuration and the seed that a simulated ``silc-cell`` job uses), and writes each scan as a real
instrument file at AFM resolution with a known tilt, bow, scan-line offsets, scars, rotation and
offset (``DIR/inbox/<job>/layer_NNNN/scan.<format>``, ``scan.json``, ``DONE``). What it printed is
kept in ``DIR/virtual_lab/`` (state, print log, the true topography of every layer). Killed and
started again on the same directory it continues: nothing printed twice, no scan lost.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import yaml

from ..cell.exchange import ExchangeError, ExchangeLayout
from ..cell.exchange_lab import AfmModel, VirtualLab
from .options import parse_grid, parse_node_param

EXIT_OK, EXIT_BAD_ARGS = 0, 2
#: Instrument file formats the virtual lab writes (msg_tools.afm writers): Gwyddion, WSxM, Nanoscope, a plain grid.
FORMATS = ("gwy", "top", "spm", "npy")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="silc-virtual-lab", formatter_class=argparse.RawDescriptionHelpFormatter, description=__doc__,
        epilog="examples:\n"
               "  silc-virtual-lab --exchange-dir /tmp/x --seed 0 &\n"
               "  silc-cell --backend exchange --exchange-dir /tmp/x --test 4 --layers 25 --seed 0 --bag out/real\n"
               "  silc-virtual-lab --exchange-dir /tmp/x --grid 48x48 --format npy --afm-pixels 256 --rotation-deg 1")
    p.add_argument("--exchange-dir", required=True, metavar="DIR", help="the directory shared with the cell")
    p.add_argument("--seed", type=int, default=0, help="printer random seed, as the cell's --seed (default 0)")
    p.add_argument("--grid", type=parse_grid, default=(100, 100), metavar="ROWSxCOLS", help="grid (default 100x100)")
    p.add_argument("--printer-param", action="append", default=[], metavar="NAME:=VALUE", type=parse_node_param,
                   help="printer parameter as printer_node takes it (repeatable), e.g. noise_mode:=droplet; use the "
                        "cell's --printer-param values")
    p.add_argument("--format", choices=FORMATS, default=FORMATS[0],
                   help=f"scan file format: Gwyddion .gwy, WSxM .top, Bruker Nanoscope .spm, plain .npy (default "
                        f"{FORMATS[0]})")
    p.add_argument("--afm-pixels", type=int, default=512, help="AFM image side, px (default 512)")
    p.add_argument("--field-scale", type=float, default=1.2,
                   help="AFM scan field / print extent (default 1.2: bare substrate all around)")
    p.add_argument("--rotation-deg", type=float, default=2.0, help="largest |rotation| of a scan, ° (default 2)")
    p.add_argument("--offset-um", type=float, default=3.0, help="largest |offset| of a scan per axis, µm (default 3)")
    p.add_argument("--tilt-nm-per-um", type=float, default=0.5, help="plane background, nm/µm (default 0.5)")
    p.add_argument("--bow-nm", type=float, default=20.0, help="quadratic bow at the corners, nm (default 20)")
    p.add_argument("--row-offset-nm", type=float, default=2.0, help="scan-line offsets, std nm (default 2)")
    p.add_argument("--scars", type=int, default=3, help="scan-line scars per image (default 3)")
    p.add_argument("--noise-nm", type=float, default=0.3, help="measurement noise, std nm (default 0.3)")
    p.add_argument("--poll-s", type=float, default=0.1, help="how often the outbox is looked at, s (default 0.1)")
    p.add_argument("--half-written", type=int, action="append", default=[], metavar="LAYER",
                   help="fault: write this layer's scan half, with DONE, and complete it --half-written-s later")
    p.add_argument("--half-written-s", type=float, default=3.0, help="(default 3 s)")
    p.add_argument("--once", action="store_true", help="handle what is ready now, then exit")
    return p


def printer_config(args: argparse.Namespace) -> Any:
    """The simulated printer from the node's own parameter table (the same defaults and checks as printer_node)."""
    from ..ros.params import ParameterError, coerce, printer_config_from_values
    from ..ros.printer_node import SPECS
    values = {spec.name: spec.default for spec in SPECS}
    values.update(rows=args.grid[0], cols=args.grid[1], seed=args.seed)
    specs = {spec.name: spec for spec in SPECS}
    for item in args.printer_param:
        name, _, text = item.partition(":=")
        if name not in specs:
            raise ValueError(f"unknown printer parameter {name!r} (printer_node --help)")
        try:
            values[name] = coerce(specs[name], yaml.safe_load(text))
        except (ParameterError, yaml.YAMLError) as exc:
            raise ValueError(f"printer parameter {name}: {exc}") from None
    return printer_config_from_values(values)


def instrument_writer(path: Path, height_nm: Any, pixel_nm: float) -> None:
    """Write the scan as the instrument does: straight into its file (not atomic; ``DONE`` follows)."""
    from msg_tools.afm import write_scan
    write_scan(path, height_nm, pixel_nm, atomic=False)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        config = printer_config(args)
        model = AfmModel(pixels=args.afm_pixels, field_scale=args.field_scale, rotation_deg=args.rotation_deg,
                         offset_um=args.offset_um, tilt_nm_per_um=args.tilt_nm_per_um, bow_nm=args.bow_nm,
                         row_offset_nm=args.row_offset_nm, scars=args.scars, noise_nm=args.noise_nm)
        if not args.poll_s > 0:
            raise ValueError("--poll-s must be positive")
    except ValueError as exc:
        print(f"silc-virtual-lab: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGS
    import os
    layout = ExchangeLayout(Path(args.exchange_dir))
    lab = VirtualLab(config, layout, instrument_writer, args.format, model, pid=os.getpid(),
                     half_written=set(args.half_written))
    stop: list[str] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _f: stop.append(signal.Signals(signum).name))
    print(f"silc-virtual-lab: watching {layout.root / 'outbox'} (grid {config.rows}x{config.cols}, seed {config.seed}, "
          f"{model.pixels}x{model.pixels} px {args.format} scans, rotation up to ±{model.rotation_deg:g}°)", flush=True)
    reported: set[str] = set()
    completing: dict[tuple[str, int], float] = {}
    while not stop:
        try:
            for line in lab.step(time.time_ns()):
                print(f"silc-virtual-lab: {line}", flush=True)
        except (ExchangeError, ValueError) as exc:
            if str(exc) not in reported:        # once per problem (a bad outbox layer stays bad until it changes)
                reported.add(str(exc))
                print(f"silc-virtual-lab: {exc}", file=sys.stderr, flush=True)
        now = time.monotonic()
        for key in lab.incomplete:
            completing.setdefault(key, now + args.half_written_s)
        for key, at in list(completing.items()):
            if now >= at:
                lab.complete(*key)
                del completing[key]
                print(f"silc-virtual-lab: completed the half-written scan of job {key[0]} layer {key[1]}", flush=True)
        if args.once and not completing:
            break
        time.sleep(args.poll_s)
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
