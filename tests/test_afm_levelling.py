"""Levelling on bare substrate (silc_ros.scan.levelling): each Gwyddion step removes what it is for.

Synthetic images of known background: a film (1500 nm) in the middle, bare substrate around it, and
one artefact at a time (tilt, bow, row offsets, scars) or all of them with 0.5 nm noise. Tolerances:
a step alone removes its own artefact to 1e-6 nm (noise-free) or to the noise; the default sequence
leaves <= 0.7 nm RMS (0.5 nm of it the noise) and <= 0.4 nm bias against the truth under the film.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from silc_ros.scan import (  # noqa: E402
    DEFAULT_STEPS,
    GridGeometry,
    Pose,
    ScanArtefacts,
    align_rows,
    footprint_mask,
    level,
    plane_level,
    polynomial_level,
    remove_scars,
    synthesize_scan,
    zero_mean,
)

SHAPE = (256, 256)
PIXEL = (120e3 / 256, 120e3 / 256)            # 120 µm scan of a 100 µm grid at 1 µm pitch
GRID = GridGeometry(100, 100, 1000.0)
POSE = Pose(0.7, (1.5, -2.0))


def _film() -> np.ndarray:
    film = np.full(GRID.shape, 1500.0)
    film[30:60, 40:70] += 400.0
    return film


def _scan(**artefacts) -> np.ndarray:
    return synthesize_scan(_film(), 1.0, SHAPE, PIXEL, POSE, ScanArtefacts(**artefacts), np.random.default_rng(7))


SUBSTRATE = ~footprint_mask(GRID, POSE, SHAPE, PIXEL, 2000.0)
UNDER_FILM = footprint_mask(GRID, POSE, SHAPE, PIXEL, -3000.0)


def test_plane_level_on_the_substrate_removes_a_tilt_and_keeps_the_film():
    truth = _scan()
    tilted = _scan(tilt_nm_per_um=(2.5, -4.0))
    levelled, plane = plane_level(tilted, SUBSTRATE)
    np.testing.assert_allclose(levelled, truth, atol=1e-6)
    assert np.ptp(plane) > 500                       # it did remove a 500+ nm tilt
    biased, _ = plane_level(tilted)                 # fitted on the film too: the film is not a background
    assert np.abs(biased - truth)[UNDER_FILM].mean() > 100


def test_polynomial_level_removes_the_bow():
    truth = _scan()
    levelled, _ = polynomial_level(_scan(bow_nm=60.0), SUBSTRATE, degree=2)
    np.testing.assert_allclose(levelled, truth, atol=1e-6)


def test_align_rows_removes_line_offsets():
    truth = _scan()
    levelled, offsets = align_rows(_scan(row_offset_rms_nm=8.0), SUBSTRATE)
    np.testing.assert_allclose(levelled - levelled[SUBSTRATE].mean(), truth, atol=1e-6)
    assert offsets[:, 0].std() > 5


def test_remove_scars_finds_the_streaks_and_not_the_print():
    truth = _scan(noise_rms_nm=0.5)
    scarred = _scan(noise_rms_nm=0.5, scars=12, scar_height_nm=40.0, scar_length_px=30)
    inserted = np.abs(scarred - truth) > 20
    fixed, found = remove_scars(scarred)
    assert found[inserted].mean() >= 0.95 and found[~inserted].sum() <= 10   # the film's edges are no scars
    assert np.abs(fixed - truth)[inserted].max() < 5


def test_zero_mean_puts_the_substrate_at_zero():
    raised = _scan() + 123.0
    levelled, _ = zero_mean(raised, SUBSTRATE)
    assert abs(levelled[SUBSTRATE].mean()) < 1e-9


def test_default_sequence_levels_a_scan_with_every_artefact():
    truth = _scan()
    raw = _scan(tilt_nm_per_um=(2.0, -3.0), bow_nm=40.0, row_offset_rms_nm=5.0, scars=15, scar_height_nm=60.0,
                noise_rms_nm=0.5)
    result = level(raw, SUBSTRATE)
    assert result.steps == DEFAULT_STEPS
    error = (result.height_nm - truth)[UNDER_FILM & ~result.scars]
    assert np.sqrt(np.mean(error ** 2)) <= 0.7          # of which 0.5 nm is the noise itself
    assert abs(error.mean()) <= 0.4                     # 0.3 nm measured: the scars' trace in the fits
    assert 0.4 <= result.background_rms_nm <= 0.6       # what is left on the substrate is the 0.5 nm noise
    assert result.scars.sum() >= 15 * 30


def test_level_refuses_unknown_steps_and_empty_masks():
    with pytest.raises(ValueError, match="unknown levelling steps"):
        level(_scan(), SUBSTRATE, ["flatten"])
    with pytest.raises(ValueError, match="too few"):
        level(_scan(), np.zeros(SHAPE, dtype=bool))
