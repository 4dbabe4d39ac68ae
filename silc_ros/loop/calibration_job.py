"""A calibration job on the emulated printer, headless: print a plan's maps, scan after each layer.

The same loop as :func:`silc_ros.loop.simulator.simulate` without a controller: the printer scans the
substrate, then prints map 1, scans, prints map 2, ... What it returns is what a lab's calibration
job leaves (the maps and the scans), the input of ``silc-ident``.
"""
from __future__ import annotations

import numpy as np

from ..model.plant import EjetPrinter, PrinterConfig

__all__ = ["print_plan"]


def print_plan(config: PrinterConfig, pulse_width_us: np.ndarray) -> np.ndarray:
    """Print the ``(L, M, N)`` maps (µs) on a printer of ``config``; returns the ``L + 1`` scans (float32 nm),
    scan 0 before layer 1 (the substrate; in run-to-run mode every layer is printed on it afresh)."""
    maps = np.asarray(pulse_width_us)
    if maps.ndim != 3 or maps.shape[1:] != config.shape:
        raise ValueError(f"plan maps {maps.shape[1:]} do not match the printer grid {config.shape}")
    printer = EjetPrinter(config)
    scans = [printer.scan()]
    for layer_map in maps:
        printer.print_layer(layer_map)
        scans.append(printer.scan())
    return np.stack(scans)
