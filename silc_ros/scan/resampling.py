"""Sampling an image (an AFM scan, or a grid itself) at the cells of a print grid, with anti-aliasing.

The cells' positions in the image come from the pose (:func:`~.geometry.grid_to_scan_pixels`, eq. G1);
the image is first low-pass filtered with a Gaussian of standard deviation (in image pixels, per axis)

    sigma = scale * max(0, (spacing / pixel - 1) / 2)                                   (R1)

where ``spacing`` is the grid pitch; ``scale = 1`` is scikit-image's ``transform.resize(anti_aliasing=True)``
rule. The default is ``scale = 0`` (:data:`ANTI_ALIAS_SCALE`): no filter, the image is sampled at the cell
centres. A cell's value is the topography at its centre (what the printer model's scan is), and the
print's cell-scale texture and its edges are signal: at 4.3 scan pixels per cell, on a 25-layer pad
(3.7 µm) with 2 nm of cell texture and 0.3 nm of pixel noise (docs/afm.md), ``scale = 0.5`` read the
pad's edge cells 261 nm RMS off and its inner film 0.64 nm, ``scale = 0`` 15 nm and 0.35 nm. The
(filtered) image is sampled at the cell centres with ``scipy.ndimage.map_coordinates`` (cubic spline
by default). Cells outside the
image take ``cval`` (0 nm: the levelled substrate).

Before the filter, the image beyond the grid is replaced by the grid's own edge (R2): a scan pixel
whose grid coordinates ``(u, v)`` (the inverse of G1, in cells) lie outside the rectangle of the
outermost cell centres takes the image's value at the nearest point of that rectangle,

    I'(s) = I(G1(clip(u, 0, rows - 1), clip(v, 0, cols - 1)))                          (R2)

(bilinear). Without it, a film that reaches the grid's border stands beside the bare substrate as a
step of its whole height, and the filter and the spline (whose prefilter rings at a step) mix that
step into the border cells: a flat 2.5 µm film read 11.5 nm low on its border row and 23 nm low at its
corners at 4.3 scan pixels per cell; after (R2) 0 nm. A closed loop prints that bias back into the
part (docs/hardware.md). The cells themselves are sampled where they are: (R2) changes no pixel inside
the rectangle.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from .geometry import IDENTITY, GridGeometry, Pose, grid_nm_to_scan_pixels, grid_to_scan_pixels, scan_pixels_to_grid_nm

__all__ = ["anti_alias_sigma", "anti_alias", "extend_grid_edges", "resample", "coverage", "ANTI_ALIAS_SCALE"]

#: Default ``scale`` of (R1): no filter (see the module docstring).
ANTI_ALIAS_SCALE = 0.0


def anti_alias_sigma(pixel_nm: tuple[float, float], spacing_nm: float, scale: float = ANTI_ALIAS_SCALE
                     ) -> tuple[float, float]:
    """(R1): the Gaussian's ``(sigma_rows, sigma_cols)`` in image pixels for sampling at ``spacing_nm``."""
    return tuple(scale * max(0.0, (spacing_nm / p - 1.0) / 2.0) for p in pixel_nm)


def anti_alias(image: np.ndarray, pixel_nm: tuple[float, float], spacing_nm: float,
               scale: float = ANTI_ALIAS_SCALE) -> np.ndarray:
    """The image low-pass filtered for sampling at ``spacing_nm`` (itself if no filtering is needed)."""
    sigma = anti_alias_sigma(pixel_nm, spacing_nm, scale)
    if max(sigma) <= 0:
        return np.asarray(image, dtype=np.float64)
    return ndimage.gaussian_filter(np.asarray(image, dtype=np.float64), sigma, mode="nearest")


def extend_grid_edges(image: np.ndarray, pixel_nm: tuple[float, float], grid: GridGeometry,
                      pose: Pose = IDENTITY) -> np.ndarray:
    """(R2): ``image`` with every pixel beyond the outermost cell centres set to the grid's nearest edge value."""
    image = np.asarray(image, dtype=np.float64)
    gy, gx = scan_pixels_to_grid_nm(image.shape, pixel_nm, pose)
    u = gy / grid.pitch_nm + (grid.rows - 1) / 2.0        # in cells
    v = gx / grid.pitch_nm + (grid.cols - 1) / 2.0
    cu, cv = np.clip(u, 0.0, grid.rows - 1.0), np.clip(v, 0.0, grid.cols - 1.0)
    beyond = (cu != u) | (cv != v)
    if not beyond.any():
        return image
    at = grid_nm_to_scan_pixels((cu[beyond] - (grid.rows - 1) / 2.0) * grid.pitch_nm,
                                (cv[beyond] - (grid.cols - 1) / 2.0) * grid.pitch_nm, pose, image.shape, pixel_nm)
    out = image.copy()
    out[beyond] = ndimage.map_coordinates(image, at, order=1, mode="nearest")
    return out


def resample(image: np.ndarray, pixel_nm: tuple[float, float], grid: GridGeometry, pose: Pose = IDENTITY, *,
             order: int = 3, filtered: bool = False, cval: float = 0.0, scale: float = ANTI_ALIAS_SCALE
             ) -> np.ndarray:
    """``image`` at the cells of ``grid`` placed by ``pose`` (an ``grid.shape`` array).

    The image beyond the grid is replaced by the grid's edge (R2), then filtered (R1) and sampled.
    ``filtered=True`` says ``image`` was already passed through :func:`anti_alias` for this pitch
    (the registration reuses one filtered image for many poses, the print's edge included: it is
    what the registration aligns); it is sampled as it is.
    """
    source = image if filtered else anti_alias(extend_grid_edges(image, pixel_nm, grid, pose), pixel_nm,
                                                grid.pitch_nm, scale)
    coords = grid_to_scan_pixels(grid, pose, source.shape, pixel_nm)
    return ndimage.map_coordinates(source, coords, order=order, mode="constant", cval=cval,
                                   prefilter=order > 1)


def coverage(grid: GridGeometry, pose: Pose, scan_shape: tuple[int, int], pixel_nm: tuple[float, float]) -> float:
    """Fraction of the grid's cell centres that fall inside the scan image."""
    rows, cols = grid_to_scan_pixels(grid, pose, scan_shape, pixel_nm)
    inside = (rows >= 0) & (rows <= scan_shape[0] - 1) & (cols >= 0) & (cols <= scan_shape[1] - 1)
    return float(inside.mean())
