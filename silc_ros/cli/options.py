"""The options the front ends share, declared once: the parser, the law, the grid, seeds, tests, namespaces, printer.

Every front end (``silc-sim``, ``silc-rmc``, ``silc-cell``, ``silc-cell replay``, ``silc-cell ctl``)
builds its parser with :func:`make_parser` (no abbreviations of long options; a usage error is one
line and ``see --help``) and adds the sets it takes:

- :func:`add_law_options`: ``--test N``, ``--law NAME`` (old spellings ``--controller``,
  ``--algorithm`` still work), ``--q/--s/--r`` (space- or comma-separated), ``--terminal``,
  ``--n-mpc``; :func:`design_options` turns them into the core's
  :class:`~silc_ros.laws.design.DesignOptions` with one rule for all tools;
- :func:`add_grid_option`: ``--grid ROWSxCOLS``;
- :func:`add_seed_options`: ``--seed N`` (and ``--seeds LIST`` where several runs make sense),
  lists with ranges (``0-2,5``);
- :func:`add_namespace_option`: ``--namespace NS``; ``--ros-args -r __ns:=/NS`` means the same
  (:meth:`Parser.parse_args`);
- :func:`add_pattern_options`: ``--pattern``, ``--keep-out``, the constrained law's error weights;
- :func:`add_printer_options`: the options of the printer. **An option of the printer (or the job)
  that every tool with a printer takes goes there** (one place): it appears in ``silc-sim`` and
  ``silc-cell``, and ``silc-cell`` keeps it in the job file for ``--resume``
  (:func:`printer_option_names`); ``silc-cell`` hands it to the nodes in
  :func:`silc_ros.cli.cell.launch.cell_commands`, ``silc-sim`` to the
  :class:`~silc_ros.model.plant.PrinterConfig` it builds.
"""
from __future__ import annotations

import argparse
import contextlib
from typing import Any, Iterator, Sequence

from msg_tools.runtime import OneLineErrorParser, split_ros_args

from ..errors import InputError

#: The Table 1 tests of Afkhami et al. 2022 (1-3 HO-SILC, 4-6 SILC-MPC).
TESTS = range(1, 7)


class Parser(OneLineErrorParser):
    """A front end's parser: :class:`msg_tools.runtime.OneLineErrorParser` (no abbreviations, one-line usage
    errors), raw help text, and ``--ros-args -r __ns:=/NS`` as ``--namespace NS`` when it has one."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def parse_known_args(self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None):
        import sys
        own, ros = split_ros_args(sys.argv[1:] if args is None else list(args))
        if "--ros-args" not in (sys.argv[1:] if args is None else list(args)):
            return super().parse_known_args(own, namespace)
        if not any(action.dest == "namespace" for action in self._actions):
            self.error("--ros-args: this command takes no ROS arguments")
        ns = _ros_namespace(ros)
        if ns is None:
            self.error(f"--ros-args {' '.join(ros)}: only -r __ns:=/NS is taken here (the cell's namespace)")
        parsed, extra = super().parse_known_args(own, namespace)
        parsed.namespace = ns
        return parsed, extra


def _ros_namespace(ros: Sequence[str]) -> str | None:
    """``NS`` of ``-r __ns:=/NS`` (``--remap`` too), the only ROS argument a front end takes; ``None`` otherwise."""
    if len(ros) != 2 or ros[0] not in ("-r", "--remap") or not ros[1].startswith("__ns:="):
        return None
    return ros[1][len("__ns:="):].strip("/")


@contextlib.contextmanager
def user_input(what: str = "") -> Iterator[None]:
    """Around the core's checks of what a user gave: a ``ValueError`` it raises for a value it refuses is the
    user's :class:`InputError` (prefixed with ``what``, e.g. the option), the one error a front end catches."""
    try:
        yield
    except InputError:
        raise
    except ValueError as exc:
        raise InputError(f"{what}{exc}") from None


def make_parser(prog: str, description: str = "", epilog: str | None = None) -> Parser:
    """The parser of front end ``prog``."""
    return Parser(prog=prog, description=description, epilog=epilog)


# -- argument types ----------------------------------------------------------------------------------------------
def parse_grid(text: str) -> tuple[int, int]:
    """``"100x100"`` → ``(100, 100)`` (rows x cols)."""
    try:
        rows, cols = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"grid must look like ROWSxCOLS, e.g. 100x100, got {text!r}") from None
    if rows < 1 or cols < 1:
        raise argparse.ArgumentTypeError("grid sides must be positive")
    return rows, cols


def parse_int_list(text: str) -> list[int]:
    """``"1,2,5-7"`` → ``[1, 2, 5, 6, 7]`` (nonnegative integers; ranges include both ends)."""
    values: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-"))
                if hi < lo:
                    raise ValueError
                values.extend(range(lo, hi + 1))
            elif part:
                values.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list like 0-2,5 (nonnegative integers, ranges "
                                         "LOW-HIGH)") from None
    if not values:
        raise argparse.ArgumentTypeError(f"empty list {text!r}")
    return values


def parse_float_list(text: str) -> list[float]:
    """``"1,2.5"`` or ``"[1, 2.5]"`` → ``[1.0, 2.5]``."""
    try:
        return [float(v) for v in text.replace("[", "").replace("]", "").split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or a comma-separated list of numbers") from None


def parse_node_param(text: str) -> str:
    """``"NAME:=VALUE"`` as given (``--printer-param``, ``--controller-param``); checked by the node."""
    name, sep, value = text.partition(":=")
    if not sep or not name.isidentifier() or not value:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME:=VALUE")
    return text


def parse_test(text: str) -> int:
    """A Table 1 test of Afkhami et al. 2022, ``1``..``6`` (or ``test1``..``test6``)."""
    number = text.strip().removeprefix("test")
    if not number.isdigit() or int(number) not in TESTS:
        raise argparse.ArgumentTypeError(f"{text!r} is not a Table 1 test of Afkhami et al. 2022; choose 1..6")
    return int(number)


def parse_tests(text: str) -> list[int]:
    """A list of Table 1 tests, ``1-3,5`` → ``[1, 2, 3, 5]``."""
    tests = parse_int_list(text)
    bad = [t for t in tests if t not in TESTS]
    if bad:
        raise argparse.ArgumentTypeError(f"{text!r}: tests {bad} are not in Table 1 of Afkhami et al. 2022; "
                                         "choose from 1..6")
    return tests


def parse_seed(text: str) -> int:
    try:
        seed = int(text)
    except ValueError:
        seed = -1
    if seed < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a seed (an integer >= 0)")
    return seed


class _Numbers(argparse.Action):
    """``--q 0.58 0.58 0.021`` and ``--q 0.58,0.58,0.021`` (and mixtures) alike: one flat list of floats."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, [v for chunk in values for v in chunk])


class _GridSide(argparse.Action):
    """The old ``--rows M`` / ``--cols N`` of ``silc-rmc``: one side of ``--grid``."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        if values < 1:
            parser.error(f"{option_string} must be positive")
        rows, cols = namespace.grid
        namespace.grid = (values, cols) if option_string == "--rows" else (rows, values)


# -- option sets -------------------------------------------------------------------------------------------------
def add_law_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup, *, test_help: str = "") -> None:
    """``--test``, ``--law`` (aliases ``--controller``, ``--algorithm``), ``--q/--s/--r``, ``--terminal``, ``--n-mpc``.

    One rule in every tool (:func:`design_options`): ``--test N`` alone is the test's law; ``--test N
    --law L`` its weights with law ``L`` (its own, or ``silc_mpc_constrained`` for tests 4-6);
    ``--law L --q .. --s .. --r ..`` explicit weights; nothing: test 4.
    """
    from ..laws.presets import ALGORITHMS
    parser.add_argument("--test", type=parse_test, metavar="N",
                        help=test_help or "Table 1 test N of Afkhami et al. 2022: 1-3 HO-SILC, 4-6 SILC-MPC; its law "
                                          "and weights (default 4: SILC-MPC N=2 P_N=1)")
    parser.add_argument("--law", dest="algorithm", choices=ALGORITHMS, metavar="LAW",
                        help=f"the update law, one of {', '.join(ALGORITHMS)}: with --q/--s/--r any of them; with "
                             "--test N the test's own or, for tests 4-6, silc_mpc_constrained")
    for alias in ("--controller", "--algorithm"):      # the old spellings (silc-sim, silc-cell)
        parser.add_argument(alias, dest="algorithm", choices=ALGORITHMS, help=argparse.SUPPRESS)
    parser.add_argument("--q", type=parse_float_list, nargs="+", action=_Numbers, metavar="Q",
                        help="error weights q_Δe q_1 .. q_N, dimensionless (no_silc: one value q); space- or "
                             "comma-separated, with --s and --r (the weights of the cost of Afkhami et al. 2022 eq. 8)")
    parser.add_argument("--s", type=parse_float_list, nargs="+", action=_Numbers, metavar="S",
                        help="input weights s_1 .. s_N, dimensionless")
    parser.add_argument("--r", type=parse_float_list, nargs="+", action=_Numbers, metavar="R",
                        help="input-change weights r_1 .. r_N, dimensionless")
    parser.add_argument("--terminal", type=float, metavar="P_N",
                        help="terminal weight P_N >= 0 of SILC-MPC, dimensionless (default: the test's; 0 with "
                             "explicit weights)")
    parser.add_argument("--n-mpc", type=int, metavar="N",
                        help="SILC-MPC horizon N, layers (a check: the weights must have this horizon)")


def law_option_names() -> tuple[str, ...]:
    """The ``args`` names of :func:`add_law_options` (``test``, ``algorithm``, ``q``, ...)."""
    return _dests(add_law_options)


def design_options(args: argparse.Namespace, test: int | None = None, **weighting: Any):
    """The core's :class:`~silc_ros.laws.design.DesignOptions` of the law options (``test`` overrides ``--test``,
    for ``silc-sim --compare``; ``weighting``: margin/error/roughness weights). :class:`InputError` naming the
    options when they do not make one law."""
    from ..laws.design import DesignOptions
    explicit = any(getattr(args, name) is not None for name in ("q", "s", "r"))
    given_test = test if test is not None else args.test
    if explicit and given_test is not None:
        raise InputError(f"give either --test {given_test} or weights --q/--s/--r, not both")
    if explicit and not (args.q and args.s and args.r and args.algorithm):
        raise InputError("explicit weights need all of --law, --q, --s and --r")
    with user_input():
        return DesignOptions(preset=given_test, algorithm=args.algorithm, q=args.q, s=args.s, r=args.r,
                             terminal=args.terminal, n_mpc=args.n_mpc, **weighting)


def add_grid_option(parser: argparse.ArgumentParser | argparse._ArgumentGroup, *, sides: bool = False) -> None:
    """``--grid ROWSxCOLS`` (``sides``: also the old ``--rows``/``--cols`` of ``silc-rmc``, hidden)."""
    parser.add_argument("--grid", type=parse_grid, default=(100, 100), metavar="ROWSxCOLS",
                        help="grid of the part, pixels at 1 µm pitch: rows x columns (default 100x100)")
    if sides:
        for side in ("--rows", "--cols"):
            parser.add_argument(side, type=int, action=_GridSide, dest="grid", help=argparse.SUPPRESS)


def add_seed_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup, *, several: str | None = None
                     ) -> None:
    """``--seed N`` (the printer's random seed) and, with ``several`` (its help), ``--seeds LIST``
    (:func:`seed_list` gives the seeds to run)."""
    parser.add_argument("--seed", type=parse_seed, default=None if several else 0, metavar="N",
                        help="random seed of the emulated printer, an integer >= 0 (default 0)"
                             + ("; --seeds runs several" if several else ""))
    if several:
        parser.add_argument("--seeds", type=parse_int_list, metavar="LIST", help=several)


def seed_list(args: argparse.Namespace, default: Sequence[int] = (0,)) -> list[int]:
    """The seeds of ``--seeds``, else ``--seed``, else ``default``."""
    seeds = getattr(args, "seeds", None)
    if seeds:
        return list(seeds)
    return [args.seed] if args.seed is not None else list(default)


def add_namespace_option(parser: argparse.ArgumentParser | argparse._ArgumentGroup, *, default: str | None = "",
                         help: str = "ROS namespace of the cell, e.g. cell1 (default: the root namespace); "
                                     "--ros-args -r __ns:=/cell1 means the same") -> None:
    parser.add_argument("--namespace", default=default, metavar="NS", help=help)


def add_pattern_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup, *, reference_file: bool = False
                        ) -> None:
    """What to print and how to weigh its errors: ``--pattern``, ``--keep-out``, ``--margin-weight`` /
    ``--error-weights``, ``--roughness-weight``. A pattern file or keep-out mask of another size than the grid is
    resampled to it (nearest neighbour); error weights are one value per pixel of the grid."""
    from ..model.patterns import PATTERNS
    names = ", ".join(name.replace("_", "-") for name in PATTERNS)
    parser.add_argument("--pattern", default="flat", metavar="PATTERN",
                        help=f"desired topography: {names}, or a .npy / grayscale .png heightmap (full scale = the "
                             "layer increment, 150 nm, black = no film; another size than the grid is resampled to "
                             "it, nearest neighbour)"
                             + (", or a .npz reference (silc-cell's DIR/cell/reference.npz)" if reference_file else "")
                             + " (default flat)")
    parser.add_argument("--keep-out", metavar="MASK",
                        help=".npy / grayscale .png mask, nonzero = nothing may be printed there (another size than "
                             "the grid is resampled to it, as a pattern file); needs the silc_mpc law (tests 4-6) or "
                             "silc_mpc_constrained")
    weights = parser.add_mutually_exclusive_group()
    weights.add_argument("--margin-weight", type=float, metavar="M",
                         help="silc_mpc_constrained only: weight in [0, 1], dimensionless, of the predicted height "
                              "errors off the film (the pattern's zero-target margin and keep-out pixels) against "
                              "the film's (1) in the SILC-MPC cost (docs/constrained.md eq. W1). 1 = every pixel "
                              "alike (the default); smaller lets the optimiser over-print into the margin to keep "
                              "the film edge full: lower film roughness, more material outside the film. No effect "
                              "on a flat film")
    weights.add_argument("--error-weights", metavar="FILE",
                         help="silc_mpc_constrained only: explicit spatial error weight W(x, y) >= 0, dimensionless, "
                              "one value per pixel of the grid (.npy; or grayscale .png, white = 1), multiplying "
                              "every predicted error of the SILC-MPC cost (docs/constrained.md eq. W1)")
    parser.add_argument("--roughness-weight", type=float, metavar="L",
                        help="silc_mpc_constrained only: weight L >= 0, dimensionless, of the film variance of every "
                             "predicted error added to the SILC-MPC cost: L x n_film x (film roughness)^2 "
                             "(docs/constrained.md eq. R1). 0 = none (default); larger gives a flatter film and more "
                             "material outside it. Combines with --margin-weight / --error-weights")


def add_printer_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """The options of the printer that every tool with a printer takes (``silc-sim``, ``silc-cell``): add an
    option here and it is in all of them, kept by ``silc-cell --resume``, and its value (unless ``None``) reaches
    the printer (:func:`printer_options`): ``silc-sim`` and ``silc-cell``'s check pass it to
    :class:`~silc_ros.model.plant.PrinterConfig` as the keyword of the option's ``dest``, ``silc-cell`` to
    ``printer_node`` as the parameter ``-p DEST:=VALUE``. So name an option after the printer's field and
    parameter (``--noise-mode`` → ``noise_mode``), with ``default=None``."""
    from ..model.plant import NOISE_MODES
    parser.add_argument("--noise-mode", choices=NOISE_MODES, metavar="MODE",
                        help=f"how the emulated printer's kernel varies, one of {', '.join(NOISE_MODES)}: one noisy "
                             "kernel per layer, per droplet, or uniform within interval bounds (default layer)")


def printer_option_names() -> tuple[str, ...]:
    """The ``args`` names of :func:`add_printer_options`."""
    return _dests(add_printer_options)


def printer_options(args: argparse.Namespace) -> dict[str, Any]:
    """The printer options given (``None`` = the printer's default): ``PrinterConfig`` keywords and
    ``printer_node`` parameters alike."""
    return {name: value for name in printer_option_names() if (value := getattr(args, name, None)) is not None}


def _dests(add) -> tuple[str, ...]:
    scratch = argparse.ArgumentParser(add_help=False)
    add(scratch)
    return tuple(dict.fromkeys(action.dest for action in scratch._actions))


def add_campaign_arguments(parser: argparse.ArgumentParser, builds_help: str) -> None:
    """``--builds K`` and the learner's options ``--b2b-*`` (``silc-sim``, ``silc-cell``; docs/build_to_build.md)."""
    from ..laws.build_to_build import BuildToBuildOptions
    from ..laws.build_to_build_lpv import LpvBuildToBuildOptions
    campaign = parser.add_argument_group("campaign (build-to-build learning, docs/build_to_build.md)")
    campaign.add_argument("--builds", type=int, metavar="K", help=builds_help)
    lpv, h0 = LpvBuildToBuildOptions(), BuildToBuildOptions()
    campaign.add_argument("--b2b-model", choices=("lpv", "h0"), default="lpv",
                          help="the learner: lpv (default) = a feed-forward learned with the nominal LPV kernels of "
                               "the recorded scans, the law acting on the deviation from it (docs/build_to_build.md "
                               "eq. L1-L9); h0 = a correction through the nominal h0 closed loop (eq. B1-B6)")
    campaign.add_argument("--b2b-input-weight", type=float, metavar="S",
                          help=f"input weight > 0 of the build-domain cost, dimensionless (µm): mu of the lpv cost "
                               f"(docs/build_to_build.md eq. L4; default {lpv.input_weight:g}) or s_b of the h0 cost "
                               f"(eq. B4; default {h0.input_weight:g}); larger = smaller steps")
    campaign.add_argument("--b2b-roughness-weight", type=float, metavar="L",
                          help=f"lpv only: weight lambda >= 0, dimensionless, of n_film x (film roughness)^2 against "
                               f"the squared total error in the lpv cost (docs/build_to_build.md eq. L4; default "
                               f"{lpv.roughness_weight:g}); larger = smoother film, more total error")
    campaign.add_argument("--b2b-iterations", type=int, metavar="N",
                          help=f"lpv only: solver iterations after each build (docs/build_to_build.md eq. L5; "
                               f"default {lpv.iterations})")
    campaign.add_argument("--b2b-gain", type=float, metavar="G",
                          help="constant estimator gain, dimensionless: lpv in (0, 1] (docs/build_to_build.md eq. L3), "
                               "h0 > 0, above 2 it diverges (eq. B5); default 1/k, the mean over all builds")


__all__ = ["Parser", "add_campaign_arguments", "add_grid_option", "add_law_options", "add_namespace_option",
           "add_printer_options", "add_seed_options", "design_options", "law_option_names", "make_parser",
           "parse_float_list", "parse_grid", "parse_int_list", "parse_node_param", "parse_test", "parse_tests",
           "printer_option_names", "printer_options", "seed_list",
           "user_input"]
