"""Argument types shared by the command-line front ends (argparse ``type=`` callables)."""
from __future__ import annotations

import argparse


def parse_grid(text: str) -> tuple[int, int]:
    """``"100x100"`` → ``(100, 100)`` (rows x cols)."""
    try:
        rows, cols = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"grid must look like 100x100, got {text!r}") from None
    if rows < 1 or cols < 1:
        raise argparse.ArgumentTypeError("grid sides must be positive")
    return rows, cols


def parse_int_list(text: str) -> list[int]:
    """``"1,2,5-7"`` → ``[1, 2, 5, 6, 7]``."""
    values: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            lo, hi = part.split("-")
            values.extend(range(int(lo), int(hi) + 1))
        elif part:
            values.append(int(part))
    if not values:
        raise argparse.ArgumentTypeError(f"empty list {text!r}")
    return values


def parse_float_list(text: str) -> list[float]:
    """``"1,2.5"`` or ``"[1, 2.5]"`` → ``[1.0, 2.5]``."""
    try:
        return [float(v) for v in text.replace("[", "").replace("]", "").split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None


def parse_node_param(text: str) -> str:
    """``"NAME:=VALUE"`` as given (``--printer-param``, ``--controller-param``); checked by the node."""
    name, sep, value = text.partition(":=")
    if not sep or not name.isidentifier() or not value:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME:=VALUE")
    return text


def parse_test(text: str) -> str:
    """A seed A Table 1 preset, ``1``..``6`` (or ``test1``..``test6``)."""
    from ..laws.presets import PRESETS, preset_key
    if preset_key(text) not in PRESETS:
        raise argparse.ArgumentTypeError(f"{text!r} is not a seed A test; choose 1..6")
    return text


def add_campaign_arguments(parser: argparse.ArgumentParser, builds_help: str) -> None:
    """``--builds K`` and the learner's options ``--b2b-*`` (``silc-sim``, ``silc-cell``; docs/build_to_build.md)."""
    from ..laws.build_to_build import BuildToBuildOptions
    from ..laws.build_to_build_lpv import LpvBuildToBuildOptions
    campaign = parser.add_argument_group("campaign (build-to-build learning, docs/build_to_build.md)")
    campaign.add_argument("--builds", type=int, metavar="K", help=builds_help)
    lpv, h0 = LpvBuildToBuildOptions(), BuildToBuildOptions()
    campaign.add_argument("--b2b-model", choices=("lpv", "h0"), default="lpv",
                          help="the learner: lpv (default) = a feed-forward learned with the nominal LPV kernels of "
                               "the recorded scans, the law acting on the deviation from it (eq. L1-L8); h0 = a "
                               "correction through the nominal h0 closed loop (eq. B1-B6)")
    campaign.add_argument("--b2b-input-weight", type=float, metavar="S",
                          help=f"input weight > 0 of the build-domain cost, dimensionless (µm): mu of (L4) "
                               f"(default {lpv.input_weight:g}) or s_b of (B4) (default {h0.input_weight:g}); "
                               "larger = smaller steps")
    campaign.add_argument("--b2b-roughness-weight", type=float, metavar="L",
                          help=f"lpv only: weight lambda >= 0 of n_film x (film roughness)^2 against the squared "
                               f"total error in (L4) (default {lpv.roughness_weight:g}); larger = smoother film, "
                               "more total error")
    campaign.add_argument("--b2b-iterations", type=int, metavar="N",
                          help=f"lpv only: solver iterations of (L5) after each build (default {lpv.iterations})")
    campaign.add_argument("--b2b-gain", type=float, metavar="G",
                          help="constant estimator gain (L3: in (0, 1]; B5: > 0, > 2 diverges); default 1/k, the "
                               "mean over all builds")
