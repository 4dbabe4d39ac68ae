"""Patterned references: built-ins, heightmap files, keep-out regions, layer schedules."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.image  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from silc_ros.model.metrics import compute_layer_metrics  # noqa: E402
from silc_ros.model.patterns import (  # noqa: E402
    PATTERNS,
    PatternReference,
    ScheduledReference,
    erode_periodic,
    heightmap_reference,
    load_heightmap,
    pattern_errors,
    pattern_reference,
    ring,
    square_pad,
    staircase,
    stopping_staircase,
    with_keep_out,
)
from silc_ros.model.references import Reference, flat_film  # noqa: E402


def test_square_pad_has_a_zero_margin_and_is_the_film():
    ref = square_pad((20, 30), margin_px=4, increment_nm=100.0)
    assert isinstance(ref, Reference) and ref.shape == (20, 30)
    assert ref.film_mask.sum() == 12 * 22
    assert np.all(ref.increment_nm[ref.film_mask] == 100.0) and np.all(ref.increment_nm[~ref.film_mask] == 0.0)
    assert ref.film_mask[4, 4] and not ref.film_mask[3, 4] and not ref.film_mask[4, 26]
    assert square_pad((20, 20)).film_mask.sum() == 10 * 10          # default margin: a quarter of the side
    with pytest.raises(ValueError):
        square_pad((10, 10), margin_px=5)


def test_ring_is_an_annulus():
    ref = ring((41, 41), inner_radius_px=5, outer_radius_px=10)
    assert ref.film_mask[20, 27] and not ref.film_mask[20, 20] and not ref.film_mask[20, 35]
    area = ref.film_mask.sum()
    assert abs(area - np.pi * (10 ** 2 - 5 ** 2)) < 0.1 * area
    with pytest.raises(ValueError):
        ring((10, 10), 5, 4)


def test_staircase_has_constant_increments_rising_by_band():
    ref = staircase((4, 12), steps=3, increment_nm=150.0)
    np.testing.assert_allclose(ref.increment_nm[0], np.repeat([50.0, 100.0, 150.0], 4))
    np.testing.assert_allclose(ref.total_nm(10), 10 * ref.increment_nm)
    with pytest.raises(ValueError):
        staircase((4, 3), steps=4)


def test_stopping_staircase_stops_growing_after_its_layers():
    ref = stopping_staircase((2, 8), steps=4, layers_per_step=2, increment_nm=10.0)
    assert isinstance(ref, ScheduledReference)
    np.testing.assert_allclose(ref.total_nm(1)[0], np.full(8, 10.0))
    np.testing.assert_allclose(ref.total_nm(5)[0], np.repeat([20.0, 40.0, 50.0, 50.0], 2))
    np.testing.assert_allclose(ref.total_nm(100)[0], np.repeat([20.0, 40.0, 60.0, 80.0], 2))
    np.testing.assert_allclose(ref.increment_at(3)[0], np.repeat([0.0, 10.0, 10.0, 10.0], 2))
    np.testing.assert_allclose(ref.increment_nm, 10.0)               # the layer-1 increment
    assert ref.layer_dependent and not flat_film((2, 8)).layer_dependent
    # metrics use increment_at(l) and total_nm(l): a film printed exactly as scheduled has no error
    for layer in (3, 8, 9):     # 9: every band has stopped
        metrics = compute_layer_metrics(ref, layer, ref.total_nm(layer - 1), ref.total_nm(layer))
        assert metrics.total_error == 0.0 and metrics.layer_error == 0.0
    # ... and one that kept growing shows the over-print
    metrics = compute_layer_metrics(ref, 9, ref.total_nm(8), ref.total_nm(8) + 10.0)
    assert metrics.total_error > 0.1 and np.isfinite(metrics.layer_error) and metrics.layer_error > 0.5


def test_controller_tracks_a_stopping_staircase():
    from silc_ros.laws.presets import preset
    from silc_ros.loop.simulator import simulate
    from silc_ros.model.plant import PrinterConfig

    ref = stopping_staircase((24, 32), steps=2, layers_per_step=4)     # band 0 stops after 4 layers, band 1 after 8
    config = PrinterConfig(rows=24, cols=32, seed=1)
    run = simulate(preset("test4"), config, 12, reference=ref, keep_maps=True)
    interior = np.zeros(ref.shape, bool)
    interior[:, 4:12] = True                                           # band 0, 4 px from either neighbour
    first_pulse = run.pulse_widths_us[0][interior].mean()
    # once nothing more is wanted the band gets (almost) no droplets, and it stops growing
    assert all(run.pulse_widths_us[layer][interior].mean() < 0.1 * first_pulse for layer in range(6, 12))
    growth = run.scans_nm[-1][interior].mean() - run.scans_nm[3][interior].mean()
    assert growth < 0.25 * 8 * ref.increment_nm.max()
    assert abs(run.scans_nm[-1][interior].mean() - ref.total_nm(12)[interior].mean()) < 0.2 * ref.total_nm(12).max()
    assert all(np.isfinite(m.layer_error) for m in run.metrics)
    # a schedule that never stops is the constant reference, bit for bit
    never = ScheduledReference(ref.increment_nm, ref.film_mask, name="never stops", stop_layer=None)
    constant = simulate(preset("test4"), config, 3, reference=flat_film(ref.shape), keep_maps=True)
    scheduled = simulate(preset("test4"), config, 3, reference=never, keep_maps=True)
    assert not never.layer_dependent
    for a, b in zip(constant.pulse_widths_us, scheduled.pulse_widths_us):
        np.testing.assert_array_equal(a, b)


def test_keep_out_zeroes_increment_and_film_and_gives_an_input_bound():
    keep_out = np.zeros((10, 10), bool)
    keep_out[:, :2] = True
    ref = with_keep_out(flat_film((10, 10)), keep_out)
    assert isinstance(ref, PatternReference)
    assert np.all(ref.increment_nm[keep_out] == 0) and not ref.film_mask[keep_out].any()
    assert ref.film_mask[~keep_out].all()
    bound = ref.input_upper_bound_um(2.0)
    assert np.all(bound[keep_out] == 0.0) and np.all(bound[~keep_out] == 2.0)
    more = np.zeros((10, 10), bool)
    more[0] = True
    assert with_keep_out(ref, more).keep_out.sum() == keep_out.sum() + 8   # masks accumulate
    with pytest.raises(ValueError):
        PatternReference(np.ones((3, 3)), np.ones((3, 3), bool), keep_out_mask=np.eye(3, dtype=bool))


def test_heightmap_from_npy_and_png_files(tmp_path):
    height = np.zeros((8, 10))
    height[2:6, 3:8] = 2.0
    height[3, 4] = 1.0
    np.save(tmp_path / "h.npy", height)
    ref = load_heightmap(tmp_path / "h.npy", increment_nm=120.0)
    assert ref.increment_nm.max() == 120.0 and ref.increment_nm[3, 4] == 60.0
    np.testing.assert_array_equal(ref.film_mask, height > 0)

    gray = height / 2.0                                              # white = 1 = full scale
    matplotlib.image.imsave(tmp_path / "h.png", gray, cmap="gray", vmin=0.0, vmax=1.0)
    from_png = load_heightmap(tmp_path / "h.png", increment_nm=120.0)
    np.testing.assert_allclose(from_png.increment_nm, ref.increment_nm, atol=120.0 / 255)
    half = load_heightmap(tmp_path / "h.png", increment_nm=120.0, shape=(16, 20))   # nearest-neighbour resample
    assert half.shape == (16, 20) and half.increment_nm[4, 6] == pytest.approx(120.0, abs=0.5)

    mask = np.zeros((8, 10))
    mask[:, 0] = 1.0
    np.save(tmp_path / "k.npy", mask)
    with_mask = load_heightmap(tmp_path / "h.npy", increment_nm=120.0, keep_out_path=tmp_path / "k.npy")
    assert with_mask.keep_out[:, 0].all() and not with_mask.keep_out[:, 1:].any()
    with pytest.raises(ValueError):
        load_heightmap(tmp_path / "h.txt")


def test_heightmap_validation_and_raw_nm():
    raw = heightmap_reference(np.array([[0.0, 30.0], [10.0, 0.0]]))
    np.testing.assert_array_equal(raw.increment_nm, [[0.0, 30.0], [10.0, 0.0]])
    with pytest.raises(ValueError):
        heightmap_reference(np.array([[0.0, -1.0]]))
    with pytest.raises(ValueError):
        heightmap_reference(np.zeros((3, 3)), increment_nm=100.0)


def test_pattern_by_name_and_errors():
    for name in PATTERNS:
        ref = pattern_reference(name, (12, 16))
        assert ref.shape == (12, 16) and ref.film_mask.any()
    with pytest.raises(ValueError):
        pattern_reference("triangle", (4, 4))
    ref = square_pad((10, 10), margin_px=2)
    scan = ref.total_nm(3).copy()
    assert pattern_errors(ref, 3, scan) == {"total_error": 0.0, "roughness_nm": 0.0, "interior_roughness_nm": 0.0,
                                            "outside_rms_nm": 0.0}
    scan[0, 0] = 30.0
    scan[2, 2] += 12.0                                                    # a pad corner pixel, not interior
    errors = pattern_errors(ref, 3, scan, interior_px=1)
    assert errors["outside_rms_nm"] == pytest.approx(30.0 / np.sqrt(100 - 36))
    assert errors["roughness_nm"] == pytest.approx(np.std(np.r_[-12.0, np.zeros(35)]))
    assert errors["interior_roughness_nm"] == 0.0
    assert erode_periodic(ref.film_mask, 1).sum() == 16 and erode_periodic(np.ones((3, 3), bool), 5).all()
