"""The campaign report, checked by content: the figures against the build index come from each build's
metrics, and the first and last build's heightmaps and total-error maps are the data on shared scales
(colormaps inverted, no golden bytes).
"""
from __future__ import annotations

import numpy as np
import pytest
from picture_helpers import panel_cells, read_png

from silc_ros.model.metrics import LayerMetrics
from silc_ros.report import CampaignPictures, PartPictures, write_campaign_report
from silc_ros.report.plots import ERROR_CMAP, HEIGHT_CMAP, render_campaign_report

SHAPE, LAYERS, BUILDS = (24, 30), 5, 4


def build_metrics(build: int) -> list[LayerMetrics]:
    """Build b: errors falling with the build index (and with the layer)."""
    return [LayerMetrics(layer=n, layer_error=0.3 / (n + build), total_error=0.2 / (n * (build + 1)),
                         roughness_nm=40.0 / (build + 1) + n, model_uncertainty=0.01, update_ms=0.5)
            for n in range(1, LAYERS + 1)]


def part(tilt_nm: float) -> dict[int, np.ndarray]:
    """Scans of a square pad, its top tilted by ``tilt_nm`` across x (the first build's error)."""
    pad = np.zeros(SHAPE)
    pad[6:18, 8:22] = 1.0
    ramp = np.linspace(-0.5, 0.5, SHAPE[1])[None, :] * np.ones(SHAPE)
    return {n: n * 150.0 * pad + n / LAYERS * tilt_nm * ramp * pad for n in range(LAYERS + 1)}


def desired() -> np.ndarray:
    return part(0.0)[LAYERS]


def test_campaign_pictures_values_follow_the_builds():
    builds = [build_metrics(b) for b in range(BUILDS)]
    pictures = CampaignPictures(builds, PartPictures(part(200.0), desired()), PartPictures(part(20.0), desired()))
    np.testing.assert_array_equal(pictures.indices, np.arange(1, BUILDS + 1))     # build 1..K, as the logs count
    final_total, final_roughness, mean_layer, mean_total = pictures.panel_values()
    np.testing.assert_allclose(final_total, [0.2 / (LAYERS * (b + 1)) for b in range(BUILDS)])
    np.testing.assert_allclose(final_roughness, [40.0 / (b + 1) + LAYERS for b in range(BUILDS)])
    np.testing.assert_allclose(mean_layer, [np.mean([0.3 / (n + b) for n in range(1, LAYERS + 1)])
                                            for b in range(BUILDS)])
    np.testing.assert_allclose(mean_total, [np.mean([0.2 / (n * (b + 1)) for n in range(1, LAYERS + 1)])
                                            for b in range(BUILDS)])
    low, high = pictures.height_range_nm()
    assert low == min(part(200.0)[LAYERS].min(), part(20.0)[LAYERS].min())
    assert high == max(part(200.0)[LAYERS].max(), part(20.0)[LAYERS].max())
    film = desired() > 0
    assert pictures.error_range_nm() == np.percentile(np.abs(desired() - part(200.0)[LAYERS])[film], 99)


def test_the_error_scale_is_the_films_not_the_run_off_at_a_pad_edge():
    spilled = part(200.0)
    spilled[LAYERS] = spilled[LAYERS].copy()
    spilled[LAYERS][5, :] = 3000.0                   # material far off the film (g_d = 0 there)
    pictures = CampaignPictures([build_metrics(0)], PartPictures(spilled, desired()),
                                PartPictures(part(20.0), desired()))
    film = desired() > 0
    assert pictures.error_range_nm() == np.percentile(np.abs(desired() - part(200.0)[LAYERS])[film], 99) < 150


@pytest.mark.parametrize("builds, first, last, message", [
    ([], part(0.0), part(0.0), "at least one build"),
    ([build_metrics(0), []], part(0.0), part(0.0), "at least one build"),
    ([build_metrics(0)], part(0.0), {n: s[:, :-1] for n, s in part(0.0).items()}, "the first build's scans are"),
])
def test_campaign_pictures_refuse_bad_input(builds, first, last, message):
    with pytest.raises(ValueError, match=message):
        CampaignPictures(builds, PartPictures(first), PartPictures(last))


def test_campaign_report_draws_the_first_and_last_build_on_shared_scales(tmp_path):
    builds = [build_metrics(b) for b in range(BUILDS)]
    first, last = part(200.0), part(20.0)
    pictures = CampaignPictures(builds, PartPictures(first, desired()), PartPictures(last, desired()), "synthetic")
    out = render_campaign_report(pictures, tmp_path / "campaign.png", "a campaign")
    rgb = read_png(out.path)
    assert rgb.shape[:2] == out.size_px
    assert set(out.panels) == {"build_total_error", "build_roughness_nm", "build_mean_layer_error",
                               "build_mean_total_error", "layers_total_error", "layers_roughness_nm",
                               "first_height", "last_height", "first_error", "last_error"}
    low, high = pictures.height_range_nm()
    for name, scans in (("first", first), ("last", last)):
        cells = panel_cells(rgb, out.panels[f"{name}_height"], SHAPE, HEIGHT_CMAP)
        assert np.nanmax(np.abs(cells - (scans[LAYERS] - low) / (high - low))) < 0.015, name
    span = pictures.error_range_nm()
    spread = {}
    for name, scans in (("first", first), ("last", last)):
        error = panel_cells(rgb, out.panels[f"{name}_error"], SHAPE, ERROR_CMAP) * 2 * span - span
        expected = np.clip(desired() - scans[LAYERS], -span, span)
        assert np.nanmax(np.abs(error - expected)) < 0.02 * span, name
        spread[name] = np.nanstd(error)
    assert spread["last"] < 0.2 * spread["first"]     # one scale: the smaller error of the last build reads off


def test_write_campaign_report_takes_plain_arrays(tmp_path):
    png = write_campaign_report([build_metrics(b) for b in range(2)], tmp_path / "r.png", "two builds",
                                first_scans_nm=part(100.0), last_scans_nm=part(10.0), desired_nm=desired(),
                                pitch_um=2.0, label="pad")
    assert png.exists() and read_png(png).shape[:2] == (1300, 1700)


def test_a_report_of_an_incomplete_campaign_says_so(tmp_path):
    """Build 2 of 3 stopped after layer 3 of 5: red "INCOMPLETE: ..." above the panels; a finished campaign has none."""
    cut = [build_metrics(0), build_metrics(1)[:3]]
    pictures = CampaignPictures(cut, PartPictures(part(100.0)), PartPictures(part(10.0)), planned_builds=3,
                                planned_layers=LAYERS)
    assert pictures.incomplete_note().startswith(f"INCOMPLETE: build 2 of 3 stopped after layer 3 of {LAYERS}")
    whole = [build_metrics(0), build_metrics(1)]
    assert CampaignPictures(whole, PartPictures(part(100.0)), PartPictures(part(10.0)), planned_builds=3,
                            planned_layers=LAYERS).incomplete_note().startswith("INCOMPLETE: builds 1-2 of 3 printed")
    reds = []
    for name, (builds, planned) in {"aborted": (cut, 3), "done": (whole, 2)}.items():
        png = write_campaign_report(builds, tmp_path / f"{name}.png", "campaign", first_scans_nm=part(100.0),
                                    last_scans_nm=part(10.0), desired_nm=desired(), planned_builds=planned,
                                    planned_layers=LAYERS)
        top = read_png(png)[:40] * 255                          # the band above the title
        reds.append(int(np.sum((top[..., 0] > 150) & (top[..., 1] < 60) & (top[..., 2] < 60))))
    assert reds[0] > 200 and reds[1] == 0, reds


def test_silc_sim_builds_plot_draws_the_campaign(tmp_path, capsys):
    from silc_ros.cli.sim import main
    png = tmp_path / "campaign.png"
    assert main(["--builds", "2", "--layers", "3", "--grid", "16x16", "--pattern", "pad", "--quiet",
                 "--plot", str(png)]) == 0
    assert f"wrote {png}" in capsys.readouterr().out
    assert read_png(png).shape[:2] == (1300, 1700)
    assert main(["--builds", "2", "--seeds", "0-1", "--plot", str(tmp_path / "two.png")]) == 2
    assert "draws one campaign" in capsys.readouterr().err
