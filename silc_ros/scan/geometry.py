"""Where the print grid lies in an AFM image: the pose and the coordinate map between the two.

Both images use Gwyddion's display orientation (row 0 at the top, column 0 at the left) and
coordinates in nm *relative to their centres*: grid cell ``(i, j)`` of an ``M x N`` grid of pitch
``p`` sits at ``g = ((i - (M-1)/2) p, (j - (N-1)/2) p)`` and scan pixel ``(r, c)`` of an ``R x C``
image of pixel size ``(dy, dx)`` at ``s = ((r - (R-1)/2) dy, (c - (C-1)/2) dx)`` (``(y, x)`` order,
y down). The pose maps the grid into the scan::

    s = R(theta) g + t,   R(theta) = [[cos theta, -sin theta], [sin theta, cos theta]]     (G1)

so ``theta > 0`` turns the print counter-clockwise as the image is displayed, and ``t = (ty, tx)``
is where the grid's centre lies in the scan, from the scan's centre (nm). The scale is not a free
parameter: it is fixed by the scan's own pixel size and the grid pitch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["Pose", "GridGeometry", "grid_to_scan_pixels", "grid_nm_to_scan_pixels", "scan_pixels_to_grid_nm",
           "footprint_mask", "IDENTITY"]


@dataclass(frozen=True)
class Pose:
    """Rotation (deg, counter-clockwise as displayed) and shift (µm, (dy, dx), grid centre from scan centre)."""

    rotation_deg: float = 0.0
    shift_um: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        dy, dx = (float(v) for v in self.shift_um)
        if not all(math.isfinite(v) for v in (self.rotation_deg, dy, dx)):
            raise ValueError(f"pose must be finite, got {self}")
        object.__setattr__(self, "rotation_deg", float(self.rotation_deg))
        object.__setattr__(self, "shift_um", (dy, dx))

    def matrix(self) -> np.ndarray:
        """``R(theta)`` of (G1), acting on ``(y, x)`` column vectors."""
        th = math.radians(self.rotation_deg)
        return np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])


#: No rotation, no shift: the grid centred on the scan.
IDENTITY = Pose()


@dataclass(frozen=True)
class GridGeometry:
    """The print grid: ``rows x cols`` cells at ``pitch_nm`` (the printer's ``pitch_um`` times 1000)."""

    rows: int
    cols: int
    pitch_nm: float

    def __post_init__(self) -> None:
        if self.rows < 2 or self.cols < 2 or not (self.pitch_nm > 0 and math.isfinite(self.pitch_nm)):
            raise ValueError(f"grid needs >= 2 x 2 cells and a positive pitch, got {self}")

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.rows, self.cols

    def padded(self, cells: int) -> "GridGeometry":
        """The same grid with ``cells`` more cells on every side (same centre)."""
        return GridGeometry(self.rows + 2 * cells, self.cols + 2 * cells, self.pitch_nm)

    def strided(self, stride: int) -> "GridGeometry":
        """A coarser grid of the same centre and extent, ``stride`` cells per cell."""
        return GridGeometry(max(2, -(-self.rows // stride)), max(2, -(-self.cols // stride)), self.pitch_nm * stride)


def grid_nm_to_scan_pixels(gy: np.ndarray, gx: np.ndarray, pose: Pose, scan_shape: tuple[int, int],
                           pixel_nm: tuple[float, float]) -> list[np.ndarray]:
    """(G1) for points ``(gy, gx)`` (nm from the grid's centre): their fractional scan ``[row, col]``."""
    rot = pose.matrix()
    sy = rot[0, 0] * gy + rot[0, 1] * gx + pose.shift_um[0] * 1e3
    sx = rot[1, 0] * gy + rot[1, 1] * gx + pose.shift_um[1] * 1e3
    return [sy / pixel_nm[0] + (scan_shape[0] - 1) / 2.0, sx / pixel_nm[1] + (scan_shape[1] - 1) / 2.0]


def scan_pixels_to_grid_nm(scan_shape: tuple[int, int], pixel_nm: tuple[float, float],
                           pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of (G1), ``g = R^T (s - t)``: ``(gy, gx)`` (nm from the grid's centre) of every scan pixel."""
    rows, cols = scan_shape
    sy = (np.arange(rows) - (rows - 1) / 2.0)[:, None] * pixel_nm[0] - pose.shift_um[0] * 1e3
    sx = (np.arange(cols) - (cols - 1) / 2.0)[None, :] * pixel_nm[1] - pose.shift_um[1] * 1e3
    rot = pose.matrix()
    return rot[0, 0] * sy + rot[1, 0] * sx, rot[0, 1] * sy + rot[1, 1] * sx


def grid_to_scan_pixels(grid: GridGeometry, pose: Pose, scan_shape: tuple[int, int],
                        pixel_nm: tuple[float, float]) -> np.ndarray:
    """(G1) for every cell: array ``(2, rows, cols)`` of fractional scan ``(row, col)`` coordinates."""
    gy = (np.arange(grid.rows) - (grid.rows - 1) / 2.0) * grid.pitch_nm
    gx = (np.arange(grid.cols) - (grid.cols - 1) / 2.0) * grid.pitch_nm
    return np.stack(grid_nm_to_scan_pixels(gy[:, None], gx[None, :], pose, scan_shape, pixel_nm))


def footprint_mask(grid: GridGeometry, pose: Pose, scan_shape: tuple[int, int], pixel_nm: tuple[float, float],
                   margin_nm: float, footprint: np.ndarray | None = None) -> np.ndarray:
    """Scan pixels within ``margin_nm`` of the printed footprint (the whole grid if ``footprint`` is None).

    The inverse of (G1), ``g = R^T (s - t)``, puts every scan pixel on the grid; a pixel belongs to
    the footprint when it falls in a printed cell (each cell grown by ``margin_nm``).
    """
    gy, gx = scan_pixels_to_grid_nm(scan_shape, pixel_nm, pose)
    half_y = grid.rows * grid.pitch_nm / 2.0
    half_x = grid.cols * grid.pitch_nm / 2.0
    inside = (np.abs(gy) <= half_y + margin_nm) & (np.abs(gx) <= half_x + margin_nm)
    if footprint is None:
        return inside
    cells = np.asarray(footprint, dtype=bool)
    if cells.shape != grid.shape:
        raise ValueError(f"footprint {cells.shape} does not match the grid {grid.shape}")
    grow = int(math.ceil(margin_nm / grid.pitch_nm))
    if grow > 0:
        cells = ndimage.binary_dilation(np.pad(cells, grow), iterations=grow)
    i = np.floor((gy + half_y) / grid.pitch_nm).astype(int) + grow
    j = np.floor((gx + half_x) / grid.pitch_nm).astype(int) + grow
    valid = inside & (i >= 0) & (j >= 0) & (i < cells.shape[0]) & (j < cells.shape[1])
    out = np.zeros(scan_shape, dtype=bool)
    out[valid] = cells[i[valid], j[valid]]
    return out
