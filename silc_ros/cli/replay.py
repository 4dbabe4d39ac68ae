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

from ..laws.presets import ALGORITHMS
from .options import parse_float_list, parse_node_param, parse_test

EXIT_DIFFERS, EXIT_BAD_ARGS, EXIT_INTERRUPTED = 1, 2, 130


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="silc-cell replay", formatter_class=argparse.RawDescriptionHelpFormatter,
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
    p.add_argument("--namespace", help="the cell's namespace in the bag, e.g. cell1 (default: the only one)")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="wait for each answer of the node, s (default 30)")
    law = p.add_argument_group("law (controller only; replaces the recorded one, needed for bags that do not "
                               "record it)")
    law.add_argument("--test", type=parse_test, help="seed A Table 1 preset 1..6")
    law.add_argument("--algorithm", choices=ALGORITHMS, help="law (with --q/--s/--r, or a preset's variant)")
    law.add_argument("--q", type=parse_float_list, help="error weights q_Δe,q_1,...,q_N")
    law.add_argument("--s", type=parse_float_list, help="input weights s_1..s_N")
    law.add_argument("--r", type=parse_float_list, help="input-change weights r_1..r_N")
    law.add_argument("--terminal", type=float, help="terminal weight P_N")
    law.add_argument("--n-mpc", type=int, help="SILC-MPC horizon")
    law.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE", type=parse_node_param,
                     help="further controller_node parameter, repeatable")
    return p


def law_override(args: argparse.Namespace) -> list[str]:
    """The controller parameters of the law options given (none: the recorded law)."""
    from ..ros.replay_config import law_params
    names = ("test", "algorithm", "q", "s", "r", "terminal", "n_mpc")
    if all(getattr(args, name) is None for name in names) and not args.controller_param:
        return []
    return law_params({name: getattr(args, name) for name in names} | {"controller_param": args.controller_param})


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ..ros.replay import ReplayError, ReplayInterrupted, replay_bag
    if not (args.tol >= 0 and args.timeout > 0):
        print("silc-cell replay: --tol must be >= 0 and --timeout positive", file=sys.stderr)
        return EXIT_BAD_ARGS
    law = law_override(args)
    if law and args.node != "controller":
        print("silc-cell replay: the law options apply to --node controller only", file=sys.stderr)
        return EXIT_BAD_ARGS
    try:
        comparison = replay_bag(args.bag, args.node, tol=args.tol, namespace=args.namespace, law=law,
                                timeout_s=args.timeout, say=lambda text: print(text, flush=True))
    except ReplayInterrupted as exc:
        print(f"silc-cell replay: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ReplayError as exc:
        print(f"silc-cell replay: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGS
    print(comparison.table(), flush=True)
    return comparison.exit_code


if __name__ == "__main__":
    sys.exit(main())
