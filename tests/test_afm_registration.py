"""From an AFM image to the print grid (silc_ros.scan.place_scan): known poses recovered, topography too.

The topography is a real print: 4 layers of the simulated printer (LPV deposition, noise) with a
thicker pad in the middle; the AFM image is 512 x 512 px over 120 µm (234 nm per pixel, 4.3 px per
cell) with tilt, bow, row offsets, scars, 0.5 nm noise, a rotation within +-2 deg and an offset of a
few µm. The registration compares against the *expected* topography (the desired film and pad, not
the truth). Tolerances: rotation 0.02 deg, shift 0.05 µm (1/20 cell), topography 1 nm RMS against
the truth inside the film with a 2-cell margin, correlation > 0.99, substrate RMS <= 1.2 nm.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from silc_ros.model.plant import EjetPrinter, PrinterConfig  # noqa: E402
from silc_ros.scan import (  # noqa: E402
    GridGeometry,
    Pose,
    ScanArtefacts,
    ScanPlacementError,
    place_scan,
    register,
    render_scan_qa,
    resample,
    synthesize_scan,
)

SHAPE = (512, 512)
PIXEL = (120e3 / 512, 120e3 / 512)
ARTEFACTS = ScanArtefacts(tilt_nm_per_um=(2.0, -3.0), bow_nm=40.0, row_offset_rms_nm=5.0, scars=20,
                          scar_height_nm=60.0, noise_rms_nm=0.5)


@pytest.fixture(scope="module")
def printed():
    """(true topography, expected topography) of a 4-layer film with a pad, on the 100 x 100 grid."""
    printer = EjetPrinter(PrinterConfig())
    pulse = np.full((100, 100), 1000.0)
    pulse[35:65, 35:65] = 1400.0
    for _ in range(4):
        printer.print_layer(pulse)
    expected = np.full((100, 100), 4 * 150.0)
    expected[35:65, 35:65] = 4 * 150.0 * 1.4 ** 0.5      # f = (t / 1000 µs)^0.5: the pad's nominal height
    return printer.topography_nm.astype(np.float64), expected


@pytest.mark.parametrize("pose", [Pose(-1.7, (2.5, -3.3)), Pose(1.95, (-4.1, 0.6)), Pose(0.0, (0.37, 0.0))],
                         ids=["-1.7deg", "+1.95deg", "0deg"])
def test_place_scan_recovers_the_pose_and_the_topography(printed, pose):
    truth, expected = printed
    raw = synthesize_scan(truth, 1.0, SHAPE, PIXEL, pose, ARTEFACTS, np.random.default_rng(11))
    placed = place_scan(raw, PIXEL, expected, 1.0)
    assert placed.rotation_deg == pytest.approx(pose.rotation_deg, abs=0.02)
    assert placed.shift_um == pytest.approx(pose.shift_um, abs=0.05)
    error = (placed.grid_nm - truth)[2:-2, 2:-2]
    assert np.sqrt(np.mean(error ** 2)) <= 1.0
    assert placed.correlation > 0.99
    assert 0.4 <= placed.background_rms_nm <= 1.2           # the 0.5 nm noise, plus what the fits leave
    assert placed.levelled.scars.sum() >= 20 * 40 * 0.9
    d = placed.diagnostics()
    assert float(d["rotation_deg"]) == pytest.approx(placed.rotation_deg, abs=1e-4)
    assert set(d) >= {"background_rms_nm", "rotation_deg", "shift_dy_um", "shift_dx_um", "correlation"}


def test_a_flat_film_registers_on_its_edges_with_a_nominal_pose(printed):
    """A uniform film gives the correlation only its boundary; the lab's nominal pose starts the search."""
    printer = EjetPrinter(PrinterConfig())
    for _ in range(2):
        printer.print_layer(np.full((100, 100), 1000.0))
    truth = printer.topography_nm.astype(np.float64)
    pose = Pose(10.8, (6.0, -2.0))                          # mounted 10.8 deg off, the lab says 10 deg
    pixel = (150e3 / 480,) * 2                              # the turned square needs a wider scan
    raw = synthesize_scan(truth, 1.0, (480, 480), pixel, pose, ARTEFACTS, np.random.default_rng(5))
    placed = place_scan(raw, pixel, np.full((100, 100), 300.0), 1.0, nominal=Pose(10.0, (5.0, -1.0)))
    assert placed.rotation_deg == pytest.approx(10.8, abs=0.02)
    assert placed.shift_um == pytest.approx((6.0, -2.0), abs=0.05)
    assert np.sqrt(np.mean((placed.grid_nm - truth)[2:-2, 2:-2] ** 2)) <= 1.0


def test_register_alone_finds_an_offset_of_a_fraction_of_a_cell(printed):
    truth, expected = printed
    raw = synthesize_scan(truth, 1.0, SHAPE, PIXEL, Pose(0.0, (0.3, -0.45)), rng=np.random.default_rng(2))
    found = register(raw, PIXEL, expected, GridGeometry(100, 100, 1000.0), max_rotation_deg=0.0)
    assert found.pose.shift_um == pytest.approx((0.3, -0.45), abs=0.03)
    assert found.pose.rotation_deg == 0.0


def test_scan_without_bare_substrate_or_off_the_grid_is_refused(printed):
    truth, expected = printed
    inside = synthesize_scan(truth, 1.0, (200, 200), (95e3 / 200,) * 2, rng=np.random.default_rng(1))
    with pytest.raises(ScanPlacementError, match="bare substrate"):
        place_scan(inside, (95e3 / 200,) * 2, expected, 1.0)
    cut = synthesize_scan(truth, 1.0, (256, 256), (110e3 / 256,) * 2, Pose(0.0, (8.0, 0.0)),    # 3 rows cut off
                          rng=np.random.default_rng(1))
    with pytest.raises(ScanPlacementError, match="outside the scanned area"):
        place_scan(cut, (110e3 / 256,) * 2, expected, 1.0)


def test_qa_picture_is_written(printed, tmp_path):
    truth, expected = printed
    raw = synthesize_scan(truth, 1.0, (256, 256), (120e3 / 256,) * 2, Pose(1.0, (1.0, 1.0)), ARTEFACTS,
                          np.random.default_rng(3))
    placed = place_scan(raw, (120e3 / 256,) * 2, expected, 1.0)
    path = render_scan_qa(placed, raw, expected, tmp_path / "qa" / "layer_004.png", title="layer 4")
    head = path.read_bytes()[:24]                               # PNG signature, then the IHDR chunk
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and width > 3 * height > 0


@pytest.mark.parametrize("pose", [Pose(0.0, (0.0, 0.0)), Pose(1.7, (2.1, -1.3))], ids=["0deg", "1.7deg"])
def test_a_film_to_the_grids_border_is_read_without_the_step_beside_it(pose):
    """(R2): a flat 2.5 µm film that fills the grid, bare substrate around it; its border cells read 2.5 µm, not
    the step's blend. The spline on the unextended image (what resampling did before) reads them tens of nm low."""
    from scipy import ndimage

    from silc_ros.scan import grid_to_scan_pixels
    n, pixel = 40, 1.2 * 40 * 1000.0 / 256
    film = np.full((n, n), 2500.0)
    clean = ScanArtefacts(substrate_rms_nm=0.0, noise_rms_nm=0.0, bow_nm=0.0, row_offset_rms_nm=0.0, scars=0,
                          tilt_nm_per_um=(0.0, 0.0))
    image = synthesize_scan(film, 1.0, (256, 256), (pixel, pixel), pose, clean)
    grid = GridGeometry(n, n, 1000.0)
    np.testing.assert_allclose(resample(image, (pixel, pixel), grid, pose), film, rtol=0, atol=1e-6)
    before = ndimage.map_coordinates(image, grid_to_scan_pixels(grid, pose, image.shape, (pixel, pixel)), order=3)
    assert np.abs(before - film)[[0, -1], :].max() > 10.0          # the border rows, as they were read before
