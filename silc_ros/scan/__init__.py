"""From a raw AFM image to the scan on the print grid: levelling, registration, resampling (pure numpy/scipy/
scikit-image, no ROS).

One concept per module: :mod:`.levelling` (Gwyddion's plane level, align rows (median), polynomial
level, remove scars, zero mean, fitted on bare substrate outside the print), :mod:`.geometry` (the
pose of the grid in the scan, eq. G1), :mod:`.registration` (rotation and sub-cell translation
against the expected topography), :mod:`.resampling` (anti-aliased sampling at the grid's cells),
:mod:`.placement` (all of it in one call, :func:`place_scan`), :mod:`.synthesis` (an AFM image of a
known print with known artefacts: the virtual lab's and the tests'), :mod:`.qa` (the QA picture).
See docs/afm.md.
"""
from .geometry import GridGeometry, Pose, footprint_mask, grid_to_scan_pixels
from .levelling import (
    DEFAULT_STEPS,
    STEPS,
    Levelled,
    align_rows,
    level,
    plane_level,
    polynomial_level,
    remove_scars,
    zero_mean,
)
from .placement import ScanPlacement, ScanPlacementError, place_scan
from .qa import grid_outline_px, render_scan_qa
from .registration import Registration, pearson, register
from .resampling import anti_alias, anti_alias_sigma, coverage, resample
from .synthesis import ScanArtefacts, synthesize_scan

__all__ = ["GridGeometry", "Pose", "footprint_mask", "grid_to_scan_pixels", "DEFAULT_STEPS", "STEPS", "Levelled",
           "align_rows", "level", "plane_level", "polynomial_level", "remove_scars", "zero_mean", "ScanPlacement",
           "ScanPlacementError", "place_scan", "Registration", "pearson", "register", "anti_alias",
           "anti_alias_sigma", "coverage", "resample", "ScanArtefacts", "synthesize_scan", "render_scan_qa",
           "grid_outline_px"]
