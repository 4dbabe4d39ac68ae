"""From an arrived AFM file to the scan the controller expects: the frames, and the pipeline the printer calls.

Frames (one convention for the cell, the lab and the docs):

* the **print frame** (µm): grid pixel ``(r, c)`` is centred at ``(x, y) = origin_um + pitch_um · (c, r)``
  (row 0 = first printed row, column 0 = first droplet of a row);
* the **scan frame** (µm): pixel ``(i, j)`` of the height array (after ``scan.json``'s ``flip``)
  is centred at ``(u, v) = pixel_um · (j, i)``;
* the scan is placed by a rotation ``θ`` (counter-clockwise, degrees) and an offset:
  ``(x, y) = R(θ) (u, v) + offset_um``.

:class:`ScanPipeline` is what :class:`~silc_ros.cell.exchange_job.ExchangePrinterJob` calls for
an arrived scan: read the file (the reader is given by the node: ``msg_tools`` readers are not
part of the core), level, register and resample it onto the grid (:class:`PlacedScan`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from .exchange import ArrivedScan, ScanFileError, ScanMeta


@dataclass(frozen=True)
class GridGeometry:
    """The print grid in the print frame: ``rows x cols`` pixels of ``pitch_um``, pixel (0, 0) at ``origin_um``."""

    rows: int
    cols: int
    pitch_um: float
    origin_um: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.rows < 1 or self.cols < 1 or not self.pitch_um > 0:
            raise ValueError(f"grid {self.rows}x{self.cols} with pitch {self.pitch_um} µm is not a grid")
        object.__setattr__(self, "origin_um", tuple(float(v) for v in self.origin_um))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)


def rotation(theta_deg: float) -> np.ndarray:
    """``R(θ)``, counter-clockwise in the (x, y) plane."""
    t = math.radians(theta_deg)
    return np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])


def grid_in_scan_pixels(geometry: GridGeometry, pixel_um: float, rotation_deg: float,
                        offset_um: tuple[float, float]) -> np.ndarray:
    """Scan-pixel coordinates ``(i, j)`` of every grid pixel centre, shape ``(2, rows, cols)``."""
    r, c = np.mgrid[0:geometry.rows, 0:geometry.cols].astype(float)
    xy = np.stack([geometry.origin_um[0] + geometry.pitch_um * c, geometry.origin_um[1] + geometry.pitch_um * r])
    uv = np.einsum("ij,jmn->imn", rotation(-rotation_deg), xy - np.reshape(offset_um, (2, 1, 1)))
    return np.stack([uv[1] / pixel_um, uv[0] / pixel_um])


def scan_in_grid_pixels(scan_shape: tuple[int, int], pixel_um: float, rotation_deg: float,
                        offset_um: tuple[float, float], geometry: GridGeometry) -> np.ndarray:
    """Grid coordinates ``(r, c)`` of every scan pixel centre, shape ``(2, *scan_shape)`` (the inverse map)."""
    i, j = np.mgrid[0:scan_shape[0], 0:scan_shape[1]].astype(float)
    xy = np.einsum("ij,jmn->imn", rotation(rotation_deg), np.stack([j * pixel_um, i * pixel_um]))
    xy += np.reshape(offset_um, (2, 1, 1))
    return np.stack([(xy[1] - geometry.origin_um[1]) / geometry.pitch_um,
                     (xy[0] - geometry.origin_um[0]) / geometry.pitch_um])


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
    shift_um: tuple[float, float]
    correlation: float
    source_format: str = ""
    source_pixel_nm: float = float("nan")
    source_shape: tuple[int, int] = (0, 0)
    write_qa: Callable[[Path], None] | None = None

    def values(self) -> dict[str, Any]:
        """The diagnostic values of the placement (units in the names)."""
        return {"background_rms_nm": self.background_rms_nm, "rotation_deg": self.rotation_deg,
                "shift_x_um": self.shift_um[0], "shift_y_um": self.shift_um[1], "correlation": self.correlation,
                "scan_format": self.source_format, "scan_pixel_nm": self.source_pixel_nm,
                "scan_rows": self.source_shape[0], "scan_cols": self.source_shape[1]}


class ScanPipeline(Protocol):
    """Turns an arrived scan into the grid scan; ``ScanFileError`` (or ``ValueError``) if the file is unusable."""

    def __call__(self, arrived: ArrivedScan, expected_nm: np.ndarray | None,
                 geometry: GridGeometry) -> PlacedScan:
        ...


@dataclass(frozen=True)
class HeightGrid:
    """A raw height image as read from a file: heights (nm) and the pixel size (nm per pixel)."""

    height_nm: np.ndarray
    pixel_nm: float
    format: str
    channel: str = ""


#: Bare substrate used for levelling: scan pixels at least this many grid pixels outside the grid.
SUBSTRATE_MARGIN_PX = 2.0


def place_nominal(raw: HeightGrid, meta: ScanMeta, geometry: GridGeometry, path: Path) -> PlacedScan:
    """Plane-level on the bare substrate around the grid and resample at the nominal placement of ``scan.json``.

    No registration: the placement is the stated one (what the substrate scan of layer 0 gets, and
    the pipeline before a registration is given).
    """
    import scipy.ndimage as ndi
    height = apply_flip(raw.height_nm, meta.flip)
    pixel_um = raw.pixel_nm / 1000.0
    where = scan_in_grid_pixels(height.shape, pixel_um, meta.rotation_deg, meta.offset_um, geometry)
    m = SUBSTRATE_MARGIN_PX
    bare = (where[0] < -m) | (where[0] > geometry.rows - 1 + m) | (where[1] < -m) | (where[1] > geometry.cols - 1 + m)
    if bare.sum() < 3:
        bare = np.ones(height.shape, bool)
    i, j = np.nonzero(bare)
    design = np.column_stack([np.ones(i.size), i, j])
    coef, *_ = np.linalg.lstsq(design, height[bare], rcond=None)
    ii, jj = np.mgrid[0:height.shape[0], 0:height.shape[1]]
    levelled = height - (coef[0] + coef[1] * ii + coef[2] * jj)
    background = float(np.std(levelled[bare]))
    sigma = 0.5 * geometry.pitch_um / pixel_um
    smooth = ndi.gaussian_filter(levelled, sigma) if sigma > 0.5 else levelled
    coords = grid_in_scan_pixels(geometry, pixel_um, meta.rotation_deg, meta.offset_um)
    if coords[0].min() < -0.5 or coords[0].max() > height.shape[0] - 0.5 or coords[1].min() < -0.5 \
            or coords[1].max() > height.shape[1] - 0.5:
        raise ScanFileError(path, f"the scan ({height.shape[0]}x{height.shape[1]} px of {raw.pixel_nm:g} nm) does "
                                  "not cover the print grid at its nominal placement")
    scan = ndi.map_coordinates(smooth, coords, order=1, mode="nearest").astype(np.float32)
    return PlacedScan(scan, background, meta.rotation_deg, meta.offset_um, float("nan"), raw.format,
                      raw.pixel_nm, height.shape)


__all__ = ["GridGeometry", "HeightGrid", "PlacedScan", "ScanPipeline", "apply_flip",
           "grid_in_scan_pixels", "place_nominal",
           "rotation", "scan_in_grid_pixels"]
