"""The scan pipeline of a printer on real hardware: the AFM file readers (``msg_tools.afm``) joined to the core.

The core (:mod:`silc_ros.cell.exchange_job`) never imports ``msg_tools``; the node gives it the
pipeline built here: read the file's height channel (nm, the file's own pixel size, Gwyddion's
orientation for every format), then :func:`~silc_ros.cell.exchange_scan.place_layer` (level,
register, resample onto the print grid, QA picture).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cell.exchange import ArrivedScan, ScanFileError
from ..cell.exchange_scan import PlacedScan, ScanPipeline, place_layer
from ..scan import GridGeometry


@dataclass(frozen=True)
class AfmPipeline:
    """Read with ``msg_tools.afm.read_scan``, then place the scan on the grid (``default_pixel_nm``: plain grids)."""

    default_pixel_nm: float | None = None

    def __call__(self, arrived: ArrivedScan, expected_nm: np.ndarray | None, geometry: GridGeometry) -> PlacedScan:
        from msg_tools.afm import AfmReaderMissingError, read_scan
        meta = arrived.meta
        try:
            scan = read_scan(arrived.path, meta.channel or None, pixel_nm=meta.pixel_nm or self.default_pixel_nm)
        except AfmReaderMissingError as exc:
            raise ScanFileError(arrived.path, str(exc)) from None
        return place_layer(scan.height_nm, scan.pixel_nm, meta, expected_nm, geometry, scan.format,
                           title=f"{arrived.path.parent.name}: {arrived.path.name}")


def scan_pipeline(default_pixel_nm: float | None = None) -> ScanPipeline:
    """The pipeline the printer node gives its exchange job."""
    return AfmPipeline(default_pixel_nm)


__all__ = ["AfmPipeline", "scan_pipeline"]
