"""The e-jet printer model: convolution, LPV kernels, noise, calibration, bad input."""
import numpy as np
import pytest
import scipy.fft
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from silc_ros.loop.simulator import preprint_pulse_width_us
from silc_ros.model.calibration import PulseCalibration
from silc_ros.model.deposition import LpvDeposition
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
    """Afkhami et al. Sec. 4: pre-print input gives a first layer of about 130 ± 22 nm."""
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


# -- the compiled deposition is the array formulation (eq. 1 as written), bit for bit ----------------------

def _same_layer(printer: EjetPrinter, input_um: np.ndarray, layer: int, rows_per_block=None, threads=None) -> None:
    """``deposit`` (row blocks, compiled) and ``deposit_by_stack`` (K x M x N stack, np.roll) agree exactly."""
    if rows_per_block is not None or threads is not None:
        cfg = printer.config
        printer._deposition = LpvDeposition(printer.kernel, cfg.shape, cfg.spreading_per_nm,
                                            cfg.spreading_saturation_nm, rows_per_block=rows_per_block,
                                            threads=threads)
    fast, fast_uncertainty = printer.deposit(input_um, layer)
    slow, slow_uncertainty = printer.deposit_by_stack(input_um, layer)
    assert np.array_equal(fast, slow), f"max |Δ| = {np.max(np.abs(fast - slow))} nm"
    assert fast_uncertainty == slow_uncertainty


@st.composite
def printer_cases(draw):
    rows, cols = draw(st.integers(1, 4)), draw(st.integers(1, 4))
    kernel = draw(st.sampled_from(["gaussian", "random", "skew"]))
    shape = (2 * rows - 1, 2 * cols - 1)
    if kernel == "gaussian":
        taps = gaussian_kernel(2 * max(rows, cols) - 1)
    elif kernel == "skew":
        taps = gaussian_kernel(2 * max(rows, cols) - 1, 0.9, 0.6, skew=0.3)
    else:
        taps = np.random.default_rng(draw(st.integers(0, 99))).uniform(0.0, 10.0, shape)
    grid = (draw(st.integers(taps.shape[0], 40)), draw(st.integers(taps.shape[1], 40)))
    mode = draw(st.sampled_from(["layer", "droplet", "interval"]))
    options = dict(rows=grid[0], cols=grid[1], kernel=taps, noise_mode=mode, seed=draw(st.integers(0, 2 ** 31)),
                   spreading_per_nm=draw(st.sampled_from([0.0, 0.004, 0.03])),
                   spreading_saturation_nm=draw(st.sampled_from([0.0, 15.0, 250.0])),
                   interval_halfwidth=2.0 if mode == "interval" else 0.0)
    if draw(st.booleans()):
        options["kernel_offset"] = np.random.default_rng(1).uniform(-0.5, 0.5, taps.shape)
    return PrinterConfig(**options), draw(st.sampled_from([None, 1, 2, 3, 8])), draw(st.sampled_from([1, 2, 3]))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(printer_cases())
def test_compiled_deposition_is_the_stack_formulation_bit_for_bit(case):
    config, rows_per_block, threads = case
    printer = EjetPrinter(config)
    rng = np.random.default_rng(config.seed % 1000)
    for layer in (1, 2, 3):
        pulse = rng.uniform(0.0, 4000.0, config.shape)
        _same_layer(printer, config.calibration.input_um(pulse), layer, rows_per_block, threads)
        printer.print_layer(pulse)       # a rougher topography for the next layer


def test_printed_job_is_the_stack_formulation_bit_for_bit_across_row_blocks():
    """Default block size on a grid of several blocks, steep pads (tanh saturates, the clip binds)."""
    config = PrinterConfig(rows=300, cols=160, seed=5, spreading_per_nm=0.3)
    fast, slow = EjetPrinter(config), EjetPrinter(config)
    assert fast._deposition.block < config.rows // 2
    fast._deposition = LpvDeposition(fast.kernel, config.shape, config.spreading_per_nm,
                                     config.spreading_saturation_nm, threads=2)     # two bands of blocks
    slow.deposit = slow.deposit_by_stack
    pulse = np.full(config.shape, 200.0)
    pulse[40:260:3, 20:140] = 4000.0
    for _ in range(4):
        fast.print_layer(pulse)
        slow.print_layer(pulse)
        assert np.array_equal(fast.topography_nm, slow.topography_nm)
        assert np.array_equal(fast.scan(), slow.scan())


#: Statistics of three printed layers computed by the array formulation before the compiled path
#: existed (main at a404a78): sum and sum of squares of the topography (nm, nm²), one pixel, the
#: model uncertainty of a fourth layer's kernels after each layer, the sum of the last scan.
STORED = {
    "layer": (dict(rows=64, cols=48, seed=7), 2090253.9729320921, 1425872867.435761, 689.7550031624061,
              (0.05054577420724648, 0.046172891560568786, 0.07487203833780186), 2090244.8016967773),
    "droplet": (dict(rows=40, cols=40, seed=2, noise_mode="droplet"), 1018245.1110480872, 651751199.8982346,
                669.03452834826, (0.10907441421590645, 0.11903706862341976, 0.12408637616345711), 1018245.6651916504),
    "interval": (dict(rows=40, cols=40, seed=3, noise_mode="interval", interval_halfwidth=3.0), 1021063.3775150963,
                 653118140.400929, 655.1912274337482, (0.05459027529256013, 0.058785495584563086, 0.06061328312131495),
                 1021111.4982910156),
}


@pytest.mark.parametrize("mode", sorted(STORED))
def test_printed_layers_match_the_statistics_stored_from_the_array_formulation(mode):
    options, total, squares, pixel, uncertainties, scan_total = STORED[mode]
    printer = EjetPrinter(PrinterConfig(**options))
    rng = np.random.default_rng(11)
    seen = []
    for _ in range(3):
        printer.print_layer(rng.uniform(500, 3000, printer.config.shape))
        seen.append(printer.deposit(np.ones(printer.config.shape), 9)[1])
    g = printer.topography_nm
    # relative 1e-12: exact on the machine that stored them, ULPs of exp/tanh apart elsewhere
    assert [g.sum(), (g ** 2).sum(), g[5, 7]] == pytest.approx([total, squares, pixel], rel=1e-12)
    assert seen == pytest.approx(list(uncertainties), rel=1e-12)
    assert printer.scan().astype(float).sum() == pytest.approx(scan_total, rel=1e-12)
