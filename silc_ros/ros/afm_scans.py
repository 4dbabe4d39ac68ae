"""The scan pipeline of a printer on real hardware: the AFM file readers (``msg_tools.afm``) joined to the core.

The core (:mod:`silc_ros.cell.exchange_job`) never imports ``msg_tools``; the node gives it the
pipeline built here: read the file's height channel (nm, the file's own pixel size, one
orientation for every format), then level, place and resample it onto the print grid.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cell.exchange import ArrivedScan, ScanFileError, ScanMeta
from ..cell.exchange_scan import GridGeometry, HeightGrid, PlacedScan, ScanPipeline, place_nominal


def read_height(path: Path, meta: ScanMeta, default_pixel_nm: float | None = None) -> HeightGrid:
    """The height channel of an AFM file (``AfmFileError``/``ScanFileError`` name the file and the reason)."""
    from msg_tools.afm import AfmReaderMissingError, read_scan
    try:
        scan = read_scan(path, meta.channel or None, pixel_nm=meta.pixel_nm or default_pixel_nm)
    except AfmReaderMissingError as exc:
        raise ScanFileError(path, str(exc)) from None
    dy, dx = scan.pixel_nm
    if abs(dy - dx) > 1e-6 * max(dy, dx):
        raise ScanFileError(path, f"pixels of {dy:g} x {dx:g} nm: the placement needs square pixels")
    return HeightGrid(np.asarray(scan.height_nm), float(dx), scan.format, scan.channel)


@dataclass(frozen=True)
class AfmPipeline:
    """Read with ``msg_tools.afm``, level on the bare substrate, place at the nominal placement, resample."""

    default_pixel_nm: float | None = None

    def __call__(self, arrived: ArrivedScan, expected_nm: np.ndarray | None, geometry: GridGeometry) -> PlacedScan:
        raw = read_height(arrived.path, arrived.meta, self.default_pixel_nm)
        return place_nominal(raw, arrived.meta, geometry, arrived.path)


def scan_pipeline(default_pixel_nm: float | None = None) -> ScanPipeline:
    """The pipeline the printer node gives its exchange job (``default_pixel_nm``: of plain grids)."""
    return AfmPipeline(default_pixel_nm)


__all__ = ["AfmPipeline", "read_height", "scan_pipeline"]
