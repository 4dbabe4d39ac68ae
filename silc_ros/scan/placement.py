"""From a raw AFM image to the scan on the print grid: level, register, resample (one call).

:func:`place_scan` runs the levelling steps (:mod:`.levelling`) twice and the registration
(:mod:`.registration`) twice:

1. level on the substrate outside the footprint at the *nominal* pose, grown by
   ``search_margin_um`` (the pose is not known yet; the margin covers its uncertainty);
2. register that image to the expected topography (rotation within ``+- max_rotation_deg``);
3. level the raw image again on the substrate outside the footprint at the *found* pose, grown
   by only ``margin_um`` (more substrate, none of the film's edge);
4. register again around the found pose: the translation on the final levelling (and the rotation
   within +-``refine_rotation_deg``, default 0: the first registration's rotation is kept; the second
   levelling changes the background, not the print's direction);
5. resample to the grid with anti-aliasing (:func:`~.resampling.resample`).

The result carries what was done (background RMS, rotation, shift, correlation) as numbers and as
the diagnostics a node publishes (:meth:`ScanPlacement.diagnostics`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .geometry import IDENTITY, GridGeometry, Pose, footprint_mask
from .levelling import DEFAULT_STEPS, Levelled, level
from .registration import Registration, register
from .resampling import ANTI_ALIAS_SCALE, coverage, resample

__all__ = ["ScanPlacement", "ScanPlacementError", "place_scan", "MIN_SUBSTRATE_FRACTION"]

#: The levelling needs at least this fraction of the image as bare substrate.
MIN_SUBSTRATE_FRACTION = 0.03


class ScanPlacementError(ValueError):
    """The scan cannot be put on the grid (too little bare substrate, the grid not inside the image)."""


@dataclass(frozen=True)
class ScanPlacement:
    """A scan on the print grid and how it got there.

    Attributes
    ----------
    grid_nm : ndarray, grid shape
        The registered, levelled scan on the print grid (nm above the substrate's mean), row 0 = the
        grid's row 0 (first printed row).
    levelled : Levelled
        The levelled image at the scan's own resolution (final pass).
    substrate_mask : ndarray of bool, scan shape
        The pixels the final levelling was fitted on.
    registration : Registration
        The pose and correlation of the final registration.
    grid : GridGeometry
        The print grid.
    pixel_nm : (float, float)
        The scan's pixel size.
    """

    grid_nm: np.ndarray
    levelled: Levelled
    substrate_mask: np.ndarray
    registration: Registration
    grid: GridGeometry
    pixel_nm: tuple[float, float]

    @property
    def pose(self) -> Pose:
        """The print grid's pose in the scan (eq. G1)."""
        return self.registration.pose

    @property
    def rotation_deg(self) -> float:
        """Rotation of the print in the scan (deg, counter-clockwise as displayed)."""
        return self.pose.rotation_deg

    @property
    def shift_um(self) -> tuple[float, float]:
        """``(dy, dx)`` µm of the grid's centre from the scan's centre."""
        return self.pose.shift_um

    @property
    def background_rms_nm(self) -> float:
        """RMS of the levelled bare substrate (nm)."""
        return self.levelled.background_rms_nm

    @property
    def correlation(self) -> float:
        """Pearson's r of the registered scan with the expected topography (grid and substrate ring)."""
        return self.registration.correlation

    @property
    def scale_px_per_cell(self) -> tuple[float, float]:
        """Scan pixels per grid cell ``(rows, cols)``: the fixed scale of the registration."""
        return self.grid.pitch_nm / self.pixel_nm[0], self.grid.pitch_nm / self.pixel_nm[1]

    def diagnostics(self) -> dict[str, str]:
        """Key/value strings for a ``diagnostic_msgs/KeyValue`` list (units in the keys)."""
        return {"background_rms_nm": f"{self.background_rms_nm:.4g}", "rotation_deg": f"{self.rotation_deg:.4f}",
                "shift_dy_um": f"{self.shift_um[0]:.4f}", "shift_dx_um": f"{self.shift_um[1]:.4f}",
                "correlation": f"{self.correlation:.5f}",
                "scan_pixel_nm": f"{self.pixel_nm[0]:.6g} x {self.pixel_nm[1]:.6g}",
                "scale_px_per_cell": f"{self.scale_px_per_cell[0]:.4g} x {self.scale_px_per_cell[1]:.4g}",
                "scars_px": str(int(self.levelled.scars.sum())), "levelling": ", ".join(self.levelled.steps)}


def _substrate(grid, pose, shape, pixel_nm, margin_nm, footprint) -> np.ndarray:
    """Bare substrate: outside the footprint grown by ``margin_nm`` (shrunk while too little is left)."""
    for factor in (1.0, 0.5, 0.25, 0.0):
        mask = ~footprint_mask(grid, pose, shape, pixel_nm, margin_nm * factor, footprint)
        if mask.mean() >= MIN_SUBSTRATE_FRACTION:
            return mask
    raise ScanPlacementError(f"only {100 * mask.mean():.1f} % of the scan is bare substrate around the print "
                             f"(at least {100 * MIN_SUBSTRATE_FRACTION:.0f} % needed to level): scan a larger area")


def place_scan(height_nm: np.ndarray, pixel_nm: tuple[float, float], expected_nm: np.ndarray, pitch_um: float, *,
               footprint: np.ndarray | None = None, nominal: Pose = IDENTITY, max_rotation_deg: float = 2.0,
               refine_rotation_deg: float = 0.0, search_margin_um: float = 5.0, margin_um: float = 2.0,
               steps: Sequence[str] = DEFAULT_STEPS, polynomial_degree: int = 2,
               anti_alias_scale: float = ANTI_ALIAS_SCALE) -> ScanPlacement:
    """Level, register and resample a raw AFM image onto the print grid.

    Parameters
    ----------
    height_nm : ndarray
        The raw image (nm), Gwyddion's orientation (``msg_tools.afm.read_scan(...).height_nm``; apply
        any flip the lab states before).
    pixel_nm : (float, float)
        The image's ``(dy, dx)`` nm per pixel (from the file).
    expected_nm : ndarray
        The expected topography on the grid (nm above the substrate); its shape is the grid's.
    pitch_um : float
        The grid pitch (µm per cell).
    footprint : ndarray of bool, optional
        The printed cells (default: every cell of the grid).
    nominal : Pose
        The nominal rotation and offset of the print in the scan (the lab's ``scan.json``).
    max_rotation_deg, refine_rotation_deg : float
        Rotation search range of the first registration around ``nominal`` and of the second around
        the first's result (0: translation only).
    search_margin_um, margin_um : float
        Margin around the footprint kept out of the first and of the final levelling fit.
    steps, polynomial_degree
        The levelling steps (:data:`~.levelling.DEFAULT_STEPS`) and the polynomial's total degree.
    anti_alias_scale : float
        ``scale`` of the anti-aliasing filter (R1) of the final resampling (0: none).

    Raises
    ------
    ScanPlacementError
        Too little bare substrate to level on, or the grid does not lie inside the image.
    """
    raw = np.asarray(height_nm, dtype=np.float64)
    expected = np.asarray(expected_nm, dtype=np.float64)
    if raw.ndim != 2 or expected.ndim != 2:
        raise ScanPlacementError(f"scan {raw.shape} and expected topography {expected.shape} must be 2-D")
    pixel = (float(pixel_nm[0]), float(pixel_nm[1]))
    grid = GridGeometry(expected.shape[0], expected.shape[1], float(pitch_um) * 1e3)
    rough_steps = list(dict.fromkeys(s for s in steps if s != "remove scars"))   # scars do not move the pose
    first = level(raw, _substrate(grid, nominal, raw.shape, pixel, search_margin_um * 1e3, footprint), rough_steps,
                  polynomial_degree=polynomial_degree)
    rough = register(first.height_nm, pixel, expected, grid, nominal=nominal, max_rotation_deg=max_rotation_deg)
    mask = _substrate(grid, rough.pose, raw.shape, pixel, margin_um * 1e3, footprint)
    final = level(raw, mask, steps, polynomial_degree=polynomial_degree)
    fine = register(final.height_nm, pixel, expected, grid, nominal=rough.pose, max_rotation_deg=refine_rotation_deg)
    covered = coverage(grid, fine.pose, raw.shape, pixel)
    if covered < 1.0:
        raise ScanPlacementError(f"the print grid lies {100 * (1 - covered):.1f} % outside the scanned area "
                                 f"(rotation {fine.pose.rotation_deg:.3f} deg, shift {fine.pose.shift_um} um)")
    grid_nm = resample(final.height_nm, pixel, grid, fine.pose, scale=anti_alias_scale)
    return ScanPlacement(grid_nm=grid_nm, levelled=final, substrate_mask=mask, registration=fine, grid=grid,
                         pixel_nm=pixel)
