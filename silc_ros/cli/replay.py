"""``silc-cell replay BAG``: a bag replay as a regression test of one node.

Starts ``controller_node`` (or ``printer_node``) with the configuration recorded in the bag
(its ``custom_data`` and the printer's reported configuration; the job's reference from the
``job_reference`` topic), in a namespace of its own, replays its recorded inputs (scans to a
controller, maps to a printer, in lock step), compares every output layer with the recorded
one and prints a table: the largest absolute difference per layer and the first diverging
layer. Exit code 0 when every layer agrees within ``--tol``, 1 otherwise, 2 when the replay
cannot start (one line says why), 130 when interrupted.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..errors import ExitCode, InputError
from .options import (
    add_law_options,
    add_namespace_option,
    design_options,
    law_option_names,
    make_parser,
    parse_node_param,
)


def build_parser() -> argparse.ArgumentParser:
    p = make_parser(
        "silc-cell replay",
        description="Replay a recorded cell job into a fresh node and compare its outputs with the bag's.\n\n"
                    "controller: the recorded scans go in, the maps (µs) are compared; printer: the recorded\n"
                    "maps go in, the scans (nm) are compared. The node is started with the recorded\n"
                    "configuration in a namespace of its own (a running cell is not disturbed).",
        epilog="examples:\n"
               "  silc-cell replay bags/test4_seed0                       # controller, bit for bit\n"
               "  silc-cell replay bags/test4_seed0 --node printer --tol 1e-3\n"
               "  silc-cell replay out/cell1 --namespace cell1\n"
               "  silc-cell replay tests/data/old_bags/test2_seed0 --test 2   # a bag that does not record its law\n\n"
               "exit code: 0 every layer agrees within --tol, 1 a layer differs or was not replayed,\n"
               "2 the replay cannot start, 130 interrupted.")
    p.add_argument("bag", metavar="BAG", help="bag directory or silc-cell job directory (with its resume_<k> parts)")
    p.add_argument("--node", choices=("controller", "printer"), default="controller",
                   help="the node to replay (default controller)")
    p.add_argument("--tol", type=float, default=0.0, metavar="T",
                   help="largest absolute difference that agrees, in the outputs' unit: µs for the controller's "
                        "maps, nm for the printer's scans (default 0: bit for bit)")
    add_namespace_option(p, default=None, help="the cell's ROS namespace in the bag, e.g. cell1 (default: the only "
                                               "one); --ros-args -r __ns:=/cell1 means the same")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="wait for each answer of the node, s (default 30)")
    law = p.add_argument_group("law (controller only; replaces the recorded one, needed for bags that do not "
                               "record it; the same options as silc-cell's)")
    add_law_options(law)
    law.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE", type=parse_node_param,
                     help="further controller_node parameter, repeatable")
    return p


def law_override(args: argparse.Namespace) -> list[str]:
    """The controller parameters of the law options given (none: the recorded law)."""
    from ..ros.replay_config import law_params
    names = law_option_names()
    if all(getattr(args, name) is None for name in names) and not args.controller_param:
        return []
    design_options(args)          # the law options mean what they mean in silc-cell (InputError otherwise)
    return law_params({name: getattr(args, name) for name in names} | {"controller_param": args.controller_param})


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ..ros.replay import ReplayError, ReplayInterrupted, replay_bag
    if not (args.tol >= 0 and args.timeout > 0):
        print("silc-cell replay: --tol must be >= 0 and --timeout positive", file=sys.stderr)
        return ExitCode.BAD_INPUT
    try:
        law = law_override(args)
    except InputError as exc:
        print(f"silc-cell replay: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    if law and args.node != "controller":
        print("silc-cell replay: the law options apply to --node controller only", file=sys.stderr)
        return ExitCode.BAD_INPUT
    try:
        comparison = replay_bag(args.bag, args.node, tol=args.tol, namespace=args.namespace, law=law,
                                timeout_s=args.timeout, say=lambda text: print(text, flush=True))
    except ReplayInterrupted as exc:
        print(f"silc-cell replay: {exc}", file=sys.stderr)
        return ExitCode.INTERRUPTED
    except ReplayError as exc:
        print(f"silc-cell replay: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    print(comparison.table(), flush=True)
    return comparison.exit_code


if __name__ == "__main__":
    sys.exit(main())
