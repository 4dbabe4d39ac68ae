"""The job report: the part's pictures checked by content (panel pixels map back to the data), no golden bytes.

* :class:`PartPictures` (pure): which layers are shown, the shared colour range, the error map
  ``g_d(L) − s_L``, bad input refused (hypothesis).
* ``render_report``: image size, the panels a flat and a patterned job get, and in the PNG itself the
  heightmap pixels follow a known synthetic topography (colormap inverted), one colour scale across
  the three layers, the error map's sign.
* Front ends: ``silc-sim --plot`` and the cell's report from a real recorded bag (``bags/``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from picture_helpers import panel_cells, read_png

from silc_ros.model.metrics import LayerMetrics
from silc_ros.report import PartPictures, write_report
from silc_ros.report.plots import ERROR_CMAP, HEIGHT_CMAP, render_report

REPO = Path(__file__).resolve().parents[1]
SHAPE = (30, 40)
LAYERS = 9


def _metrics(layers: int) -> list[LayerMetrics]:
    return [LayerMetrics(layer=n, layer_error=0.2 / n, total_error=0.1 / n, roughness_nm=10.0 / n,
                         model_uncertainty=0.01 / n, update_ms=0.3) for n in range(1, layers + 1)]


def _synthetic(layers: int = LAYERS, shape: tuple[int, int] = SHAPE) -> dict[int, np.ndarray]:
    """Layer n: n * 100 nm plus a ramp in x of n * 30 nm (row-independent), substrate 0."""
    ramp = np.linspace(0.0, 1.0, shape[1])[None, :] * np.ones(shape)
    return {n: n * 100.0 + n * 30.0 * ramp for n in range(layers + 1)}


# -- PartPictures (pure) ---------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(layers=st.sets(st.integers(0, 40), min_size=1, max_size=12).filter(lambda layers: max(layers) >= 1),
       rows=st.integers(1, 6), cols=st.integers(1, 6), flat=st.booleans(), seed=st.integers(0, 2**16))
def test_part_pictures_choices(layers, rows, cols, flat, seed):
    rng = np.random.default_rng(seed)
    scans = {n: rng.normal(n * 150.0, 5.0, (rows, cols)) for n in layers}
    desired = np.full((rows, cols), 150.0 * max(layers)) if flat else rng.uniform(0, 3000, (rows, cols))
    part = PartPictures(scans, desired, pitch_um=0.5)
    printed = sorted(n for n in layers if n >= 1)
    shown = part.shown_layers()
    assert shown == sorted({printed[0], printed[len(printed) // 2], printed[-1]})
    assert part.last_layer == printed[-1]
    np.testing.assert_array_equal(part.error_nm(), desired - scans[printed[-1]])
    low, high = part.height_range_nm()
    for layer in shown:
        assert low <= scans[layer].min() and scans[layer].max() <= high
    assert part.patterned == (not flat and np.ptp(desired) > 0)
    centred = part.error_nm() - part.error_center_nm()
    assert part.error_center_nm() == pytest.approx(float(np.mean(part.error_nm())))
    assert 0 < part.error_range_nm() <= max(np.max(np.abs(centred)), 1.0)
    assert part.extent_um() == (0.0, cols * 0.5, rows * 0.5, 0.0)
    assert 0 <= part.profile_row < rows


@pytest.mark.parametrize("scans,desired,pitch,message", [
    ({0: np.zeros((3, 3))}, None, 1.0, "no printed layer"),
    ({1: np.zeros((3, 3)), 2: np.zeros((3, 4))}, None, 1.0, "different shapes"),
    ({1: np.zeros((3, 3))}, np.zeros((4, 3)), 1.0, "does not match"),
    ({1: np.full((3, 3), np.nan)}, None, 1.0, "NaN or Inf"),
    ({1: np.zeros((3, 3))}, np.full((3, 3), np.inf), 1.0, "NaN or Inf"),
    ({-1: np.zeros((3, 3)), 1: np.zeros((3, 3))}, None, 1.0, "integers >= 0"),
    ({1: np.zeros(9)}, None, 1.0, "2-D"),
    ({1: np.zeros((3, 3))}, None, 0.0, "pitch_um"),
])
def test_part_pictures_refuse_bad_input(scans, desired, pitch, message):
    with pytest.raises(ValueError, match=message):
        PartPictures(scans, desired, pitch)


# -- the PNG, by content -----------------------------------------------------------------------------
def test_report_heightmaps_follow_the_data_on_one_colour_scale(tmp_path):
    scans = _synthetic()
    desired = np.where(np.arange(SHAPE[1])[None, :] < SHAPE[1] // 2, 0.0, LAYERS * 150.0) * np.ones(SHAPE)
    part = PartPictures(scans, desired, pitch_um=2.0)
    out = render_report({"run": _metrics(LAYERS)}, tmp_path / "r.png", "synthetic", part=part)
    rgb = read_png(out.path)
    assert rgb.shape[:2] == out.size_px == (1300, 1700)
    assert set(out.panels) == {"layer_1", "layer_5", "layer_9", "error", "profile", "reference", "surface",
                               "fig4_layer_error", "fig4_total_error", "fig4_roughness_nm",
                               "fig4_model_uncertainty"}
    low, high = part.height_range_nm()
    means = {}
    for layer in part.shown_layers():
        cells = panel_cells(rgb, out.panels[f"layer_{layer}"], SHAPE, HEIGHT_CMAP)
        truth = (scans[layer] - low) / (high - low)
        if layer == part.last_layer:          # the dashed line of the cross-section crosses this panel
            keep = np.abs(np.arange(SHAPE[0]) - part.profile_row) > 1
            cells, truth = cells[keep], truth[keep]
        # the panel's colours are the data on the shared scale (8-bit colormap: within 1.5 % of the range)
        assert np.nanmax(np.abs(cells - truth)) < 0.015, layer
        means[layer] = np.nanmean(cells)
    assert means[1] < means[5] < means[9]          # one scale: the growth reads off the colours
    # the last layer's ramp: colour columns increase left to right like the data
    last = panel_cells(rgb, out.panels["layer_9"], SHAPE, HEIGHT_CMAP).mean(axis=0)
    assert np.corrcoef(last, scans[9].mean(axis=0))[0, 1] > 0.999
    # error map e = g_d - s: negative on the left (nothing desired), positive on the right
    span, center = part.error_range_nm(), part.error_center_nm()
    error = panel_cells(rgb, out.panels["error"], SHAPE, ERROR_CMAP) * 2 * span - span + center
    expected = np.clip(part.error_nm(), center - span, center + span)
    assert np.nanmax(np.abs(error - expected)) < 0.02 * span
    reference = panel_cells(rgb, out.panels["reference"], SHAPE, HEIGHT_CMAP)
    np.testing.assert_allclose(reference, (desired - low) / (high - low), atol=0.015)


def test_report_pixels_change_with_the_topography(tmp_path):
    """The same job with the ramp mirrored: the last heightmap's colours mirror too."""
    scans = _synthetic()
    mirrored = {n: s[:, ::-1] for n, s in scans.items()}
    boxes = []
    columns = []
    for name, data in (("a", scans), ("b", mirrored)):
        out = render_report({"run": _metrics(LAYERS)}, tmp_path / f"{name}.png",
                            part=PartPictures(data, np.full(SHAPE, 1350.0)))
        boxes.append(out.panels["layer_9"])
        columns.append(panel_cells(read_png(out.path), out.panels["layer_9"], SHAPE, HEIGHT_CMAP).mean(axis=0))
    assert boxes[0] == boxes[1]
    assert np.all(np.diff(columns[0]) > -0.01) and columns[0][-1] - columns[0][0] > 0.15
    np.testing.assert_allclose(columns[1], columns[0][::-1], atol=0.01)


def test_flat_job_and_few_layers(tmp_path):
    scans = {0: np.zeros((8, 8)), 1: np.full((8, 8), 140.0), 2: np.full((8, 8), 290.0)}
    scans[2][2, 3] = 320.0
    out = render_report({"run": _metrics(2)}, tmp_path / "flat.png", part=PartPictures(scans, np.full((8, 8), 300.0)))
    assert "reference" not in out.panels              # a flat film has no pattern to show
    assert {"layer_1", "layer_2", "error", "profile", "surface"} <= set(out.panels)
    plain = render_report({"run": _metrics(2)}, tmp_path / "metrics_only.png")
    assert set(plain.panels) == {"fig4_layer_error", "fig4_total_error", "fig4_roughness_nm",
                                 "fig4_model_uncertainty"}
    assert read_png(plain.path).shape[:2] == plain.size_px == (800, 1100)


# -- front ends ------------------------------------------------------------------------------------------
def test_cell_report_from_a_recorded_bag(tmp_path, capsys):
    from silc_ros.cli.cell import _part_pictures, _write_report, merged_record

    bag = REPO / "bags" / "test4_seed0"
    png = tmp_path / "report.png"
    _write_report(bag, png, "", "from the bag", tmp_path / "no_summary.json")
    assert "report (25 layers, from the bag)" in capsys.readouterr().out
    record = merged_record(bag, "")
    options = _part_pictures(record)
    part = PartPictures(options["scans_nm"], options["desired_nm"], options["pitch_um"])
    assert part.shown_layers() == [1, 13, 25] and not part.patterned
    np.testing.assert_array_equal(part.error_nm(), 25 * record.increment_nm - record.scans[25])
    rgb = read_png(png)
    assert rgb.shape[:2] == (1300, 1700)
    again = render_report({"cell": record.metrics()}, tmp_path / "again.png", part=part)
    low, high = part.height_range_nm()
    cells = panel_cells(read_png(again.path), again.panels["layer_25"], part.shape, HEIGHT_CMAP)
    keep = (np.abs(np.arange(part.shape[0]) - part.profile_row) > 1)[:, None] & np.isfinite(cells)
    assert keep.sum() > 0.9 * cells.size           # only the frame's outermost cells are cut off
    np.testing.assert_allclose(cells[keep], ((record.scans[25] - low) / (high - low))[keep], atol=0.015)


def test_silc_sim_plot_draws_the_part(tmp_path):
    from silc_ros.cli.sim import main

    png = tmp_path / "sim.png"
    assert main(["--test", "4", "--layers", "4", "--grid", "24x24", "--pattern", "pad", "--quiet",
                 "--plot", str(png)]) == 0
    assert read_png(png).shape[:2] == (1300, 1700)


def test_write_report_takes_one_run_or_several(tmp_path):
    scans = _synthetic(3, (6, 6))
    one = write_report(_metrics(3), tmp_path / "one.png", "t", scans_nm=scans, desired_nm=np.full((6, 6), 450.0))
    several = write_report({"a": _metrics(3), "b": _metrics(2)}, tmp_path / "two.png", scans_nm=scans)
    assert read_png(one).shape[:2] == read_png(several).shape[:2] == (1300, 1700)
    with pytest.raises(ValueError, match="does not match"):
        write_report(_metrics(3), tmp_path / "bad.png", scans_nm=scans, desired_nm=np.zeros((5, 6)))


def test_a_report_of_an_incomplete_job_says_so(tmp_path):
    """Layers 1-9 of 25: red "INCOMPLETE: layers 1-9 of 25" above the panels; a complete job has no red there."""
    from silc_ros.report import incomplete_note
    assert incomplete_note({"cell": _metrics(LAYERS)}, 25).startswith(f"INCOMPLETE: layers 1-{LAYERS} of 25 printed")
    assert incomplete_note({"cell": _metrics(LAYERS)}, LAYERS) == incomplete_note({"cell": _metrics(3)}, None) == ""
    reds = []
    for name, layers in (("aborted", 25), ("done", LAYERS)):
        png = write_report(_metrics(LAYERS), tmp_path / f"{name}.png", "job", scans_nm=_synthetic(),
                           desired_nm=np.full(SHAPE, 100.0 * LAYERS), layers=layers)
        top = read_png(png)[:40] * 255                          # the band above the title's panels
        reds.append(int(np.sum((top[..., 0] > 150) & (top[..., 1] < 60) & (top[..., 2] < 60))))
    assert reds[0] > 200 and reds[1] == 0, reds
