"""The e-jet printer model: convolution, LPV kernels, noise, calibration, bad input."""
import numpy as np
import pytest
import scipy.fft

from silc_ros.loop.simulator import preprint_pulse_width_us
from silc_ros.model.calibration import PulseCalibration
from silc_ros.model.kernels import gaussian_kernel, kernel_transfer, validate_kernel
from silc_ros.model.plant import EjetPrinter, PrinterConfig

QUIET = dict(noise_variance=0.0, repetitive_error=0.0, spreading_per_nm=0.0, scan_noise_nm=0.0,
             substrate_roughness_nm=0.0)


def test_noiseless_flat_printer_is_the_bccb_convolution_with_h0():
    config = PrinterConfig(rows=20, cols=24, kernel=gaussian_kernel(5, 0.9, 0.6, skew=0.3), **QUIET)
    printer = EjetPrinter(config)
    pulse = np.random.default_rng(3).uniform(0, 3000, config.shape)
    printer.print_layer(pulse)
    f = config.calibration.input_um(pulse)
    expected = scipy.fft.irfft2(kernel_transfer(config.kernel, config.shape) * scipy.fft.rfft2(f), s=config.shape)
    assert np.allclose(printer.topography_nm, expected, atol=1e-9)


def test_lpv_kernels_conserve_volume_and_equal_h0_on_flat_surface():
    printer = EjetPrinter(PrinterConfig(rows=16, cols=16, spreading_per_nm=0.01))
    flat = printer.lpv_kernels(np.full((16, 16), 42.0))
    assert np.allclose(flat, printer.kernel.ravel()[:, None, None])
    assert printer.model_uncertainty(flat) == pytest.approx(0.0, abs=1e-12)
    rough = printer.lpv_kernels(np.random.default_rng(0).normal(0, 20, (16, 16)))
    assert np.allclose(rough.sum(axis=0), printer.kernel.sum())
    assert printer.model_uncertainty(rough) > 0.01


def test_material_spreads_toward_lower_neighbours():
    printer = EjetPrinter(PrinterConfig(rows=9, cols=9, spreading_per_nm=0.01))
    topography = np.zeros((9, 9))
    topography[4, 5] = -30.0                     # a pit to the +x side of the droplet at (4, 4)
    kernels = printer.lpv_kernels(topography)
    offsets = [(a, b) for a in range(-2, 3) for b in range(-2, 3)]
    toward_pit, away = offsets.index((0, 1)), offsets.index((0, -1))
    assert kernels[toward_pit, 4, 4] > kernels[away, 4, 4]


def test_same_seed_same_result_bit_for_bit_and_different_seed_differs():
    def run(seed):
        printer = EjetPrinter(PrinterConfig(rows=32, cols=32, seed=seed, noise_mode="droplet"))
        scans = [printer.scan()]
        for pulse in (800.0, 900.0, 1000.0):
            printer.print_layer(np.full((32, 32), pulse))
            scans.append(printer.scan())
        return np.stack(scans)
    assert np.array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


def test_layer_can_be_reprinted_from_state_and_seed():
    config = PrinterConfig(rows=24, cols=24, seed=11)
    reference = EjetPrinter(config)
    for _ in range(3):
        reference.print_layer(np.full(config.shape, 900.0))
    resumed = EjetPrinter(config)
    resumed.print_layer(np.full(config.shape, 900.0))
    resumed.print_layer(np.full(config.shape, 900.0))
    saved = resumed.state()
    restarted = EjetPrinter(config)
    restarted.restore(saved["layer"], saved["topography_nm"])
    restarted.print_layer(np.full(config.shape, 900.0))
    assert np.array_equal(restarted.topography_nm, reference.topography_nm)
    assert np.array_equal(restarted.scan(), reference.scan())


def test_first_layer_is_about_130_pm_22_nm_over_seeds():
    """Seed A Sec. 4: pre-print input gives a first layer of about 130 ± 22 nm."""
    config = PrinterConfig(rows=32, cols=32)
    pulse = np.full(config.shape, preprint_pulse_width_us(config))
    means = []
    for seed in range(120):
        printer = EjetPrinter(config.with_(seed=seed))
        printer.print_layer(pulse)
        means.append(float(np.mean(printer.topography_nm)))
    assert np.mean(means) == pytest.approx(130.0, abs=6.0)
    assert np.std(means) == pytest.approx(22.0, rel=0.25)


def test_repetitive_error_scales_the_plant_by_one_point_one():
    config = PrinterConfig(rows=16, cols=16, **{**QUIET, "repetitive_error": 0.1})
    printer = EjetPrinter(config)
    printer.print_layer(np.full(config.shape, 1000.0))
    assert np.mean(printer.topography_nm) == pytest.approx(1.1 * config.kernel.sum())


def test_kernel_offset_is_a_persistent_tap_error():
    kernel = gaussian_kernel(5, 0.9, 0.6, skew=0.3)
    offset = np.random.default_rng(5).uniform(-2.0, 2.0, kernel.shape)
    config = PrinterConfig(rows=20, cols=24, kernel=kernel, kernel_offset=offset, **QUIET)
    printer = EjetPrinter(config)
    pulse = np.random.default_rng(3).uniform(0, 3000, config.shape)
    f = config.calibration.input_um(pulse)
    expected = scipy.fft.irfft2(kernel_transfer(kernel + offset, config.shape) * scipy.fft.rfft2(f), s=config.shape)
    for layer in (1, 2):   # the same every layer
        increment, _ = printer.deposit(f, layer)
        assert np.allclose(increment, expected, atol=1e-9)
    assert config.as_dict()["kernel_offset_nm_per_um"] == offset.tolist()
    with pytest.raises(ValueError, match="kernel_offset"):
        PrinterConfig(kernel=kernel, kernel_offset=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="kernel_offset"):
        PrinterConfig(kernel=kernel, kernel_offset=np.full(kernel.shape, np.nan))


def test_interval_noise_stays_within_bounds():
    config = PrinterConfig(rows=12, cols=12, noise_mode="interval", interval_halfwidth=2.0, **QUIET)
    printer = EjetPrinter(config)
    noise = printer._kernel_noise(3)
    assert noise.shape == (25, 12, 12) and np.abs(noise).max() <= 2.0 and np.abs(noise).max() > 1.5


def test_run_to_run_prints_on_a_fresh_substrate_each_iteration():
    config = PrinterConfig(rows=16, cols=16, run_to_run=True)
    printer = EjetPrinter(config)
    for _ in range(3):
        printer.print_layer(np.full(config.shape, 1000.0))
    assert printer.layer == 3
    assert np.mean(printer.topography_nm) < 250  # one layer's worth, not three


@pytest.mark.parametrize("bad, message", [
    (np.full((10, 11), 500.0), "shape"),
    (np.full((10, 10), np.nan), "NaN"),
    (np.full((10, 10), -1.0), "limits"),
    (np.full((10, 10), 1e6), "limits"),
    (np.array([["a"] * 10] * 10), "real numbers"),
])
def test_bad_maps_are_refused_and_nothing_is_printed(bad, message):
    printer = EjetPrinter(PrinterConfig(rows=10, cols=10))
    before = printer.topography_nm.copy()
    with pytest.raises(ValueError, match=message):
        printer.print_layer(bad)
    assert printer.layer == 0 and np.array_equal(printer.topography_nm, before)


def test_calibration_is_monotone_and_invertible():
    cal = PulseCalibration()
    pulse = np.linspace(0, 4000, 101)
    f = cal.input_um(pulse)
    assert f[0] == 0 and np.all(np.diff(f) > 0)
    assert np.allclose(cal.pulse_width_us(f), pulse)
    assert cal.input_um(1000.0) == pytest.approx(1.0)
    assert cal.input_limits_um == (0.0, pytest.approx(2.0))


@pytest.mark.parametrize("kwargs", [dict(min_pulse_us=500, max_pulse_us=100), dict(max_pulse_us=np.inf),
                                    dict(exponent=0)])
def test_calibration_rejects_bad_limits(kwargs):
    with pytest.raises(ValueError):
        PulseCalibration(**kwargs)


@pytest.mark.parametrize("kernel", [np.ones((2, 3)), -np.ones((3, 3)), np.full((3, 3), np.nan), np.ones(3)])
def test_bad_kernels_are_refused(kernel):
    with pytest.raises(ValueError):
        validate_kernel(kernel)


@pytest.mark.parametrize("kwargs", [dict(rows=5000, cols=5000), dict(noise_mode="bogus"), dict(noise_variance=-1),
                                    dict(rows=3, cols=3)])
def test_bad_printer_configs_are_refused(kwargs):
    with pytest.raises(ValueError):
        PrinterConfig(**kwargs)
