"""From an arrived AFM image to the scan the controller expects: what the printer's exchange job calls.

The steps are :mod:`silc_ros.scan`'s (levelling, registration, resampling, QA picture; its frames,
eq. G1: the pose of the print grid in the scan, grid centre from scan centre); this module joins
them to the exchange: the nominal pose and flip of ``scan.json``, the expected topography of the
layer, and the result as diagnostics.

* Layers >= 1: :func:`~silc_ros.scan.place_scan` (level on the bare substrate outside the print,
  register rotation and sub-cell shift against the expected topography, level again at the found
  pose, resample with anti-aliasing).
* Layer 0 (the bare substrate, nothing printed to register against): levelled on the substrate
  outside the grid at the nominal pose and resampled there; it fixes the frame of the later scans.

:class:`ScanPipeline` is the interface the job calls; reading the file is the node's part
(``msg_tools.afm``, which the core does not import).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from ..scan import (
    GridGeometry,
    Pose,
    Registration,
    ScanPlacement,
    footprint_mask,
    level,
    place_scan,
    render_scan_qa,
    resample,
)
from .exchange import ArrivedScan, ScanMeta

#: Rotation searched around the nominal pose (the virtual lab turns its scans by up to ±2°).
MAX_ROTATION_DEG = 3.0
#: The substrate scan is levelled on the bare substrate this far outside the grid (µm).
SUBSTRATE_MARGIN_UM = 2.0


def apply_flip(height: np.ndarray, flip: str) -> np.ndarray:
    """The height array as ``scan.json``'s ``flip`` says it must be read."""
    if flip in ("rows", "both"):
        height = height[::-1]
    if flip in ("cols", "both"):
        height = height[:, ::-1]
    return height


@dataclass(frozen=True, eq=False)
class PlacedScan:
    """A scan on the print grid and what its placement found (written to the bag as diagnostics).

    ``write_qa(path)``: writes the QA picture of the placement (``None``: none).
    """

    scan_nm: np.ndarray
    background_rms_nm: float
    rotation_deg: float
    shift_um: tuple[float, float]          # (dy, dx) of the grid's centre from the scan's centre
    correlation: float
    source_format: str = ""
    source_pixel_nm: float = float("nan")
    source_shape: tuple[int, int] = (0, 0)
    write_qa: Callable[[Path], Any] | None = None

    def values(self) -> dict[str, Any]:
        """The diagnostic values of the placement (units in the names)."""
        return {"background_rms_nm": self.background_rms_nm, "rotation_deg": self.rotation_deg,
                "shift_dy_um": self.shift_um[0], "shift_dx_um": self.shift_um[1], "correlation": self.correlation,
                "scan_format": self.source_format, "scan_pixel_nm": self.source_pixel_nm,
                "scan_rows": self.source_shape[0], "scan_cols": self.source_shape[1]}


class ScanPipeline(Protocol):
    """Arrived scan -> grid scan; ``ValueError`` (``ScanFileError``, ``AfmFileError``) if the file is unusable."""

    def __call__(self, arrived: ArrivedScan, expected_nm: np.ndarray | None,
                 geometry: GridGeometry) -> PlacedScan:
        ...


def place_substrate(raw: np.ndarray, pixel_nm: tuple[float, float], geometry: GridGeometry,
                    nominal: Pose) -> ScanPlacement:
    """The substrate scan: levelled outside the grid at the nominal pose and resampled there (no registration)."""
    substrate = ~footprint_mask(geometry, nominal, raw.shape, pixel_nm, SUBSTRATE_MARGIN_UM * 1e3)
    levelled = level(raw, substrate)
    grid_nm = resample(levelled.height_nm, pixel_nm, geometry, nominal)
    return ScanPlacement(grid_nm=grid_nm, levelled=levelled, substrate_mask=substrate,
                         registration=Registration(nominal, float("nan"), float("nan"), 0, 0), grid=geometry,
                         pixel_nm=pixel_nm)


def place_layer(height_nm: np.ndarray, pixel_nm: tuple[float, float], meta: ScanMeta, expected_nm: np.ndarray | None,
                geometry: GridGeometry, source_format: str = "", title: str = "") -> PlacedScan:
    """Flip, level, register (layers >= 1: ``expected_nm`` given) and resample one scan onto the grid."""
    raw = np.ascontiguousarray(apply_flip(np.asarray(height_nm, dtype=np.float64), meta.flip))
    pixel = (float(pixel_nm[0]), float(pixel_nm[1]))
    nominal = Pose(meta.rotation_deg, meta.shift_um)
    if expected_nm is None:
        placement = place_substrate(raw, pixel, geometry, nominal)
        shown = np.zeros(geometry.shape)
    else:
        placement = place_scan(raw, pixel, expected_nm, geometry.pitch_nm / 1e3, nominal=nominal,
                               max_rotation_deg=MAX_ROTATION_DEG)
        shown = expected_nm
    return PlacedScan(np.asarray(placement.grid_nm, dtype=np.float32), float(placement.background_rms_nm),
                      float(placement.rotation_deg), tuple(placement.shift_um), float(placement.correlation),
                      source_format, float(np.sqrt(pixel[0] * pixel[1])), raw.shape,
                      lambda path: render_scan_qa(placement, raw, shown, path, title))


__all__ = ["MAX_ROTATION_DEG", "PlacedScan", "ScanPipeline", "apply_flip", "place_layer", "place_substrate"]
