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
