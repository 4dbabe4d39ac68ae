"""Sampling an image (an AFM scan, or a grid itself) at the cells of a print grid, with anti-aliasing.

The cells' positions in the image come from the pose (:func:`~.geometry.grid_to_scan_pixels`, eq. G1);
the image is first low-pass filtered with a Gaussian of standard deviation (in image pixels, per axis)

    sigma = scale * max(0, (spacing / pixel - 1) / 2)                                   (R1)

where ``spacing`` is the grid pitch. ``scale = 1`` is scikit-image's ``transform.resize(anti_aliasing=True)``
rule; the default ``scale = 0.5`` (:data:`ANTI_ALIAS_SCALE`) keeps 83 % of the amplitude at the grid's
Nyquist frequency at 4.3 scan pixels per cell (``exp(-2 pi^2 sigma^2 f^2)``, 49 % with scale 1) and still
cuts white noise by 2.9x in RMS: on a printed film (docs/afm.md) it left 0.50 nm RMS against the true
topography where scale 1 left 0.61 nm (the cell-scale texture of the droplets is the signal). An image
that is not downsampled (``spacing <= pixel``) is not filtered. Then it is sampled at the
cell centres with ``scipy.ndimage.map_coordinates`` (cubic spline by default). Cells outside the
image take ``cval`` (0 nm: the levelled substrate).
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from .geometry import IDENTITY, GridGeometry, Pose, grid_to_scan_pixels

__all__ = ["anti_alias_sigma", "anti_alias", "resample", "coverage", "ANTI_ALIAS_SCALE"]

#: Default ``scale`` of (R1).
ANTI_ALIAS_SCALE = 0.5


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


def resample(image: np.ndarray, pixel_nm: tuple[float, float], grid: GridGeometry, pose: Pose = IDENTITY, *,
             order: int = 3, filtered: bool = False, cval: float = 0.0, scale: float = ANTI_ALIAS_SCALE
             ) -> np.ndarray:
    """``image`` at the cells of ``grid`` placed by ``pose`` (an ``grid.shape`` array).

    ``filtered=True`` says ``image`` was already passed through :func:`anti_alias` for this pitch
    (the registration reuses one filtered image for many poses).
    """
    source = image if filtered else anti_alias(image, pixel_nm, grid.pitch_nm, scale)
    coords = grid_to_scan_pixels(grid, pose, source.shape, pixel_nm)
    return ndimage.map_coordinates(source, coords, order=order, mode="constant", cval=cval,
                                   prefilter=order > 1)


def coverage(grid: GridGeometry, pose: Pose, scan_shape: tuple[int, int], pixel_nm: tuple[float, float]) -> float:
    """Fraction of the grid's cell centres that fall inside the scan image."""
    rows, cols = grid_to_scan_pixels(grid, pose, scan_shape, pixel_nm)
    inside = (rows >= 0) & (rows <= scan_shape[0] - 1) & (cols >= 0) & (cols <= scan_shape[1] - 1)
    return float(inside.mean())
