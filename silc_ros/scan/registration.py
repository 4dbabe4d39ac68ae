"""Registration of a levelled AFM scan to the print grid against the expected topography.

What it matches, and why: the scan is compared with the **expected topography** of the print on the
grid (what the job asked the printer to build, e.g. the desired film ``g_d(l)`` or the model's
prediction), padded with a ring of bare substrate (0 nm). The print itself is the fiducial: the
film's and pads' edges against the substrate fix rotation and translation on every layer, with no
marks to print, keep clear of the film or find; what it needs is that the scan shows bare substrate
around the print (the ring), which the levelling needs anyway. Fiducial marks would add a printing
step and an edge-detector of their own and still say nothing about the print's own placement.

How:

* scale is fixed (the scan's pixel size from the file, the grid's pitch); only the rotation ``theta``
  and the translation ``t`` of eq. (G1) are found;
* both images are first smoothed by a Gaussian of ``SMOOTHING_CELLS`` (one cell of the grid being
  matched): point samples of a sharp edge (a film's boundary) at the cells do not change when the
  edge moves by less than a cell, so unsmoothed images would lose the sub-cell translation (measured:
  a 0.3-cell offset read as 0.01 cell), and the upsampled DFT of the correlation peak assumes a
  band-limited image;
* for a candidate ``theta`` the scan is resampled (:func:`~.resampling.resample`) at the padded grid
  around the nominal pose and ``skimage.registration.phase_cross_correlation`` (plain
  cross-correlation, ``normalization=None``, upsampled for sub-pixel peaks) gives the translation and
  the translation-invariant normalised RMS error ``E(theta)`` of the best overlap;
* ``theta`` minimises ``E``: a grid search over the allowed range (default +-2 deg) on a coarse grid
  (at most ``COARSE_CELLS`` cells a side), then ``scipy.optimize.minimize_scalar`` (bounded Brent)
  around the best, and again on the full-resolution grid (capped at ``FINE_CELLS``) in a bracket of
  the coarse result's uncertainty (two coarse cells over the grid's half width, at least
  ``FINE_BRACKET_DEG``); the translation at the best ``theta`` is refined at ``upsample`` x sub-cell
  precision. A log-polar (Fourier-Mellin) transform was not used: at +-2 deg its angular bins would
  need a transform several times larger than the image to resolve the 0.01 deg that a 1000-cell grid
  needs (0.01 deg moves its corner by 0.1 cell), while the 1-D search costs a few dozen
  correlations of the small coarse image.

The reported correlation is Pearson's ``r`` between the registered scan and the expected topography
over the padded grid (the print and its substrate ring, so a flat film, uniform inside the grid,
still has a meaningful ``r``: its edges).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, optimize
from skimage.registration import phase_cross_correlation

from .geometry import IDENTITY, GridGeometry, Pose
from .resampling import resample

__all__ = ["Registration", "register", "pad_expected", "pearson", "COARSE_CELLS", "FINE_CELLS", "COARSE_STEP_DEG",
           "SMOOTHING_CELLS", "FINE_BRACKET_DEG"]

#: Both images are smoothed by a Gaussian of this many cells (of the grid matched on) before they are compared.
SMOOTHING_CELLS = 1.0
#: Largest side (cells) of the coarse grid of the rotation search.
COARSE_CELLS = 128
#: Step (deg) of the coarse grid search of the rotation (ranges up to one step go to Brent directly).
COARSE_STEP_DEG = 0.5
#: Smallest half-width (deg) of the bracket of the fine rotation search around the coarse optimum.
FINE_BRACKET_DEG = 0.05
#: Largest side (cells) of the grid of the fine rotation search and the translation.
FINE_CELLS = 512


@dataclass(frozen=True)
class Registration:
    """The pose found by :func:`register`, Pearson's ``r`` with the expected topography, and the work done."""

    pose: Pose
    correlation: float
    error: float
    evaluations: int
    margin_cells: int


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson's correlation coefficient of two arrays (0 if either is constant)."""
    a = np.asarray(a, dtype=np.float64).ravel() - np.mean(a)
    b = np.asarray(b, dtype=np.float64).ravel() - np.mean(b)
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / den if den > 0 else 0.0


def pad_expected(expected_nm: np.ndarray, margin_cells: int) -> np.ndarray:
    """The expected topography with ``margin_cells`` of bare substrate (0 nm) on every side."""
    return np.pad(np.asarray(expected_nm, dtype=np.float64), margin_cells, mode="constant")


class _Matcher:
    """The scan at one resolution: E(theta) and the translation, for poses around ``base``."""

    def __init__(self, scan_nm, pixel_nm, expected_padded, padded: GridGeometry, stride: int, upsample: int):
        self.grid = padded.strided(stride) if stride > 1 else padded
        sigma_px = [SMOOTHING_CELLS * self.grid.pitch_nm / p for p in pixel_nm]
        self.scan = ndimage.gaussian_filter(np.asarray(scan_nm, dtype=np.float64), sigma_px, mode="nearest")
        self.pixel_nm = pixel_nm
        smooth = ndimage.gaussian_filter(expected_padded, SMOOTHING_CELLS * stride, mode="constant")
        self.reference = (resample(smooth, (padded.pitch_nm, padded.pitch_nm), self.grid, order=1, filtered=True)
                          if stride > 1 else smooth)
        self.upsample = upsample
        self.evaluations = 0

    def match(self, rotation_deg: float, shift_um: tuple[float, float]) -> tuple[float, Pose]:
        """``(E, pose)`` at ``rotation_deg``: the error of the best overlap and the pose that gives it."""
        trial = Pose(rotation_deg, shift_um)
        moving = resample(self.scan, self.pixel_nm, self.grid, trial, order=1, filtered=True)
        shift, error, _ = phase_cross_correlation(self.reference, moving, upsample_factor=self.upsample,
                                                  normalization=None)
        self.evaluations += 1
        # moving(g - s) matches reference(g): the grid cell g lies at R (g - s) + t in the scan
        step = trial.matrix() @ (np.asarray(shift, dtype=np.float64) * self.grid.pitch_nm)
        found = Pose(rotation_deg, (shift_um[0] - step[0] / 1e3, shift_um[1] - step[1] / 1e3))
        return float(error), found

    def best_rotation(self, low: float, high: float, start: Pose, points: int) -> tuple[float, Pose]:
        """Grid search of ``points`` rotations in ``[low, high]`` (if ``points > 1``), then bounded Brent."""
        best = (math.inf, start)
        if points > 1:
            for theta in np.linspace(low, high, points):
                candidate = self.match(float(theta), start.shift_um)
                if candidate[0] < best[0]:
                    best = candidate
            step = (high - low) / (points - 1)
            low, high = best[1].rotation_deg - step, best[1].rotation_deg + step
        centre = best[1] if points > 1 else start
        result = optimize.minimize_scalar(lambda th: self.match(th, centre.shift_um)[0], bounds=(low, high),
                                          method="bounded", options={"xatol": 2e-3})
        final = self.match(float(result.x), centre.shift_um)
        return final if final[0] <= best[0] else best


def register(scan_nm: np.ndarray, pixel_nm: tuple[float, float], expected_nm: np.ndarray, grid: GridGeometry, *,
             nominal: Pose = IDENTITY, max_rotation_deg: float = 2.0, margin_cells: int | None = None,
             upsample: int = 20, final_upsample: int = 100) -> Registration:
    """Find the pose (G1) of the print grid in a levelled scan.

    Parameters
    ----------
    scan_nm : ndarray
        The levelled scan (nm, substrate at 0 nm, Gwyddion's orientation).
    pixel_nm : (float, float)
        The scan's ``(dy, dx)`` nm per pixel.
    expected_nm : ndarray, ``grid.shape``
        The expected topography on the grid (nm above the substrate).
    grid : GridGeometry
        The print grid.
    nominal : Pose
        Where the print should be (the AFM operator's nominal rotation and offset); the search is
        ``nominal.rotation_deg +- max_rotation_deg`` and any translation the padded grid holds.
    margin_cells : int, optional
        Width of the substrate ring (cells); default 15 % of the grid's larger side, at least 4.
    upsample, final_upsample : int
        Sub-cell precision of the translation during the rotation search and at the end (1/n cell).
    """
    expected = np.asarray(expected_nm, dtype=np.float64)
    if expected.shape != grid.shape:
        raise ValueError(f"expected topography {expected.shape} does not match the grid {grid.shape}")
    if max_rotation_deg < 0:
        raise ValueError("max_rotation_deg must be >= 0")
    margin = max(4, int(math.ceil(0.15 * max(grid.shape)))) if margin_cells is None else int(margin_cells)
    padded = grid.padded(margin)
    reference = pad_expected(expected, margin)
    side = max(padded.shape)
    coarse_stride = max(1, int(math.ceil(side / COARSE_CELLS)))
    fine_stride = max(1, int(math.ceil(side / FINE_CELLS)))
    low, high = nominal.rotation_deg - max_rotation_deg, nominal.rotation_deg + max_rotation_deg
    coarse = _Matcher(scan_nm, pixel_nm, reference, padded, coarse_stride, upsample)
    points = 1 + 2 * int(math.ceil(max_rotation_deg / COARSE_STEP_DEG)) if max_rotation_deg > COARSE_STEP_DEG else 1
    if max_rotation_deg > 0:
        _, pose = coarse.best_rotation(low, high, nominal, points)
    else:
        _, pose = coarse.match(nominal.rotation_deg, nominal.shift_um)
    fine = coarse if fine_stride == coarse_stride else _Matcher(scan_nm, pixel_nm, reference, padded, fine_stride,
                                                                upsample)
    if fine is not coarse and max_rotation_deg > 0:
        # the coarse optimum is good to about one coarse cell over the grid's half width: bracket that
        step = min(max_rotation_deg, max(FINE_BRACKET_DEG, math.degrees(2.0 * coarse.grid.pitch_nm / (
            grid.pitch_nm * max(grid.shape)))))
        _, pose = fine.best_rotation(max(low, pose.rotation_deg - step), min(high, pose.rotation_deg + step),
                                     pose, 1)
    fine.upsample = final_upsample
    error, pose = fine.match(pose.rotation_deg, pose.shift_um)
    error, pose = fine.match(pose.rotation_deg, pose.shift_um)   # re-centred: the residual shift is ~0
    evaluations = coarse.evaluations + (fine.evaluations if fine is not coarse else 0)
    registered = resample(fine.scan, pixel_nm, fine.grid, pose, order=1, filtered=True)
    return Registration(pose=pose, correlation=pearson(registered, fine.reference), error=error,
                        evaluations=evaluations, margin_cells=margin)
