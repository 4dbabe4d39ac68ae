"""The scan pipeline of a printer on real hardware: the AFM file readers (``msg_tools``) joined to the core.

The core (:mod:`silc_ros.cell.exchange_job`) never imports ``msg_tools``; the node gives it the
pipeline built here.
"""
from __future__ import annotations

from ..cell.exchange_scan import NpyPipeline, ScanPipeline


def scan_pipeline(default_pixel_nm: float | None = None) -> ScanPipeline:
    """The pipeline the printer node gives its exchange job (``default_pixel_nm``: of plain grids)."""
    return NpyPipeline(default_pixel_nm)


__all__ = ["scan_pipeline"]
