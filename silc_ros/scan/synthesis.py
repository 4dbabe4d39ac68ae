"""An AFM image of a known print: the topography on the grid seen through a known pose and artefacts.

The inverse of :func:`~.placement.place_scan`, for the virtual lab and the tests: every scan pixel is
put on the grid by the inverse of eq. (G1), ``g = R^T (s - t)``; inside the grid it shows the
topography (bilinear between the cell centres: no overshoot at a pad's edge), outside it bare
substrate (0 nm, or a smooth random field of ``substrate_rms_nm`` and ``substrate_correlation_um``);
a pixel across the grid's boundary shows both in proportion to its area on either side, so the edge
lies at its true sub-pixel place (snapped to the pixel grid, it would move the registration by up to
half a pixel). Then the instrument's artefacts are added, each with the name an AFM user knows:

* tilt: ``tilt_nm_per_um = (per µm down, per µm right)``, the plane of a sample not normal to the tip;
* bow: ``bow_nm`` at the image's corners, ``bow * (x^2 + y^2) / 2`` with ``x, y in [-1, 1]`` (the
  piezo tube's arc);
* row offsets: one Gaussian offset of ``row_offset_rms_nm`` per scan line (feedback drift);
* scars: ``scars`` short streaks along a line, ``scar_length_px`` long and ``scar_height_nm`` high
  (the tip skipping);
* noise: white, ``noise_rms_nm``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .geometry import IDENTITY, GridGeometry, Pose, scan_pixels_to_grid_nm

__all__ = ["ScanArtefacts", "synthesize_scan", "scan_pixel_grid"]


@dataclass(frozen=True)
class ScanArtefacts:
    """The instrument's artefacts of :func:`synthesize_scan` (all nm, µm as named; zeros = a perfect AFM)."""

    tilt_nm_per_um: tuple[float, float] = (0.0, 0.0)
    bow_nm: float = 0.0
    row_offset_rms_nm: float = 0.0
    scars: int = 0
    scar_length_px: int = 40
    scar_height_nm: float = 0.0
    noise_rms_nm: float = 0.0
    substrate_rms_nm: float = 0.0
    substrate_correlation_um: float = 3.0


def scan_pixel_grid(shape: tuple[int, int], pixel_nm: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """``(y, x)`` nm of every scan pixel's centre from the image's centre (broadcastable column/row)."""
    y = (np.arange(shape[0]) - (shape[0] - 1) / 2.0)[:, None] * pixel_nm[0]
    x = (np.arange(shape[1]) - (shape[1] - 1) / 2.0)[None, :] * pixel_nm[1]
    return y, x


def synthesize_scan(topography_nm: np.ndarray, pitch_um: float, shape: tuple[int, int],
                    pixel_nm: tuple[float, float], pose: Pose = IDENTITY, artefacts: ScanArtefacts | None = None,
                    rng: np.random.Generator | None = None) -> np.ndarray:
    """The raw AFM image (nm, Gwyddion's orientation) of ``topography_nm`` on a grid of ``pitch_um``."""
    rng = np.random.default_rng(0) if rng is None else rng
    artefacts = ScanArtefacts() if artefacts is None else artefacts
    topo = np.asarray(topography_nm, dtype=np.float64)
    grid = GridGeometry(topo.shape[0], topo.shape[1], float(pitch_um) * 1e3)
    y, x = scan_pixel_grid(shape, pixel_nm)                    # the tilt and bow below are in the scan's frame
    gy, gx = scan_pixels_to_grid_nm(shape, pixel_nm, pose)
    row = gy / grid.pitch_nm + (grid.rows - 1) / 2.0
    col = gx / grid.pitch_nm + (grid.cols - 1) / 2.0
    # the fraction of each pixel that lies on the grid (a linear ramp one pixel wide across the boundary): an
    # edge rendered at its true sub-pixel place, as an AFM pixel sees it, not snapped to the pixel grid
    inside_y = (grid.rows * grid.pitch_nm / 2.0 - np.abs(gy)) / pixel_nm[0]
    inside_x = (grid.cols * grid.pitch_nm / 2.0 - np.abs(gx)) / pixel_nm[1]
    weight = np.clip(0.5 + np.minimum(inside_y, inside_x), 0.0, 1.0)
    image = ndimage.map_coordinates(topo, [row, col], order=1, mode="nearest")
    a = artefacts
    substrate = np.zeros(shape)
    if a.substrate_rms_nm > 0:
        sigma = [a.substrate_correlation_um * 1e3 / p for p in pixel_nm]
        field = ndimage.gaussian_filter(rng.standard_normal(shape), sigma, mode="wrap")
        substrate = field * (a.substrate_rms_nm / max(float(field.std()), 1e-12))
    image = weight * image + (1.0 - weight) * substrate
    image = image + a.tilt_nm_per_um[0] * y / 1e3 + a.tilt_nm_per_um[1] * x / 1e3
    if a.bow_nm:
        image = image + a.bow_nm * ((y / np.abs(y).max()) ** 2 + (x / np.abs(x).max()) ** 2) / 2.0
    if a.row_offset_rms_nm > 0:
        image = image + rng.normal(0.0, a.row_offset_rms_nm, size=(shape[0], 1))
    for _ in range(int(a.scars)):
        r = int(rng.integers(1, shape[0] - 1))
        c = int(rng.integers(0, max(1, shape[1] - a.scar_length_px)))
        image[r, c:c + a.scar_length_px] += a.scar_height_nm * (1.0 if rng.random() < 0.5 else -1.0)
    if a.noise_rms_nm > 0:
        image = image + rng.normal(0.0, a.noise_rms_nm, size=shape)
    if not math.isfinite(float(image.sum())):
        raise ValueError("the synthesized scan is not finite")
    return image
