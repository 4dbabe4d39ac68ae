"""Layer-to-layer closed loop of HO-SILC / SILC-MPC: derivation, worst case over a disc, simulation."""
import numpy as np
import pytest
import scipy.fft

from silc_ros.analysis.layer_stability import (
    analyse_design,
    closed_loop_matrices,
    eigenvalues,
    fitted_rate,
    full_spectrum_image,
    predict_errors,
    spectral_radius_map,
    stability_radius,
    steady_state,
    worst_case_spectral_radius_map,
)
from silc_ros.laws.presets import PRESETS, no_silc_design
from silc_ros.loop.simulator import preprint_pulse_width_us, simulate
from silc_ros.model.kernels import gaussian_kernel, kernel_transfer
from silc_ros.model.plant import EjetPrinter, PrinterConfig
from silc_ros.model.references import flat_film

SHAPE = (32, 32)


def lti_config(repetitive_error):
    return PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], noise_variance=0.0, repetitive_error=repetitive_error,
                         spreading_per_nm=0.0, scan_noise_nm=0.0)


def nominal(name):
    h0 = kernel_transfer(gaussian_kernel(), SHAPE)
    return PRESETS[name].build_law(h0), h0


@pytest.mark.parametrize("name", ["test1", "test3", "test4", "test6"])
def test_closed_loop_matrix_is_the_law_with_the_plant_substituted(name):
    """One step of x = (F_l, E_{l-1}) through A equals the law fed with ΔE_l = R - H F_l, E_l = E_{l-1} + ΔE_l."""
    law, h0 = nominal(name)
    h = 1.3 * h0
    rng = np.random.default_rng(1)
    f, e_prev, r = (rng.normal(size=h.shape) + 1j * rng.normal(size=h.shape) for _ in range(3))
    delta = r - h * f
    e = e_prev + delta
    expected = law.apply(f, e, delta, r)
    a = closed_loop_matrices(law, h)
    b = law.total_error_filter + law.layer_error_filter + law.reference_filter
    np.testing.assert_allclose(a[..., 0, 0] * f + a[..., 0, 1] * e_prev + b * r, expected, atol=1e-10)
    np.testing.assert_allclose(a[..., 1, 0] * f + a[..., 1, 1] * e_prev + r, e, atol=1e-12)
    reference = np.max(np.abs(np.linalg.eigvals(a)), axis=-1)
    np.testing.assert_allclose(spectral_radius_map(law, h), reference, rtol=1e-9)


def test_eigenvalue_formula_is_stable_for_nearly_equal_and_tiny_roots():
    first, second = eigenvalues(np.array([2.0, 1e-9 + 1.0]), np.array([1.0, 1e-9]))
    np.testing.assert_allclose(sorted(np.abs([first[0], second[0]])), [1.0, 1.0], rtol=1e-6)
    assert abs(second[1]) == pytest.approx(1e-9, rel=1e-6)


def test_no_silc_has_eigenvalues_t_o_and_one():
    h0 = kernel_transfer(gaussian_kernel(), SHAPE)
    law = no_silc_design(1.0, 0.01, 0.001).build_law(h0)
    first, second = eigenvalues(np.trace(closed_loop_matrices(law, h0), axis1=-2, axis2=-1),
                                np.linalg.det(closed_loop_matrices(law, h0)))
    t_o = law.input_filter - law.layer_error_filter * h0
    pairs = np.sort(np.stack([np.abs(first), np.abs(second)]), axis=0)
    np.testing.assert_allclose(pairs[1], 1.0, atol=1e-12)
    np.testing.assert_allclose(pairs[0], np.abs(t_o), atol=1e-12)


@pytest.mark.parametrize("name", ["test2", "test5"])
def test_worst_case_over_the_disc_is_on_its_boundary(name):
    law, h0 = nominal(name)
    radius = 0.5 * np.abs(h0).min() + 2.0
    boundary = worst_case_spectral_radius_map(law, h0, radius, points=512)
    rng = np.random.default_rng(5)
    for _ in range(200):
        delta = radius * np.sqrt(rng.uniform(size=h0.shape)) * np.exp(2j * np.pi * rng.uniform(size=h0.shape))
        assert np.all(spectral_radius_map(law, h0 + delta) <= boundary + 1e-9)
    assert np.all(boundary >= spectral_radius_map(law, h0) - 1e-12)


def test_stability_radius_is_the_weakest_plant_gain_for_laws_with_total_error_feedback():
    """With L_e ≠ 0 the total error is an integrator: it loses stability once ΔH can cancel H at some bin."""
    law, h0 = nominal("test1")
    radius = stability_radius(law, h0, tolerance=1e-4)
    assert radius == pytest.approx(np.abs(h0).min(), rel=2e-3)
    assert worst_case_spectral_radius_map(law, h0, 0.98 * radius).max() < 1
    assert worst_case_spectral_radius_map(law, h0, 1.05 * radius).max() > 1


def prediction_for(name, config, layers):
    h0 = kernel_transfer(config.kernel, config.shape)
    law = PRESETS[name].build_law(h0)
    first = config.calibration.input_um(np.float32(config.calibration.saturate_us(preprint_pulse_width_us(config))))
    substrate = EjetPrinter(config).scan().astype(float)
    plant = (1 + config.repetitive_error) * h0
    return law, plant, predict_errors(law, plant, scipy.fft.rfft2(np.full(config.shape, float(first))),
                                      -scipy.fft.rfft2(substrate),
                                      scipy.fft.rfft2(flat_film(config.shape).increment_nm),
                                      config.shape, layers)


@pytest.mark.parametrize("name", ["test1", "test4", "test6"])
def test_predicted_stable_design_converges_at_the_predicted_rate(name):
    config = lti_config(0.1)
    law, plant, predicted = prediction_for(name, config, 20)
    result = simulate(PRESETS[name], config, layers=20)
    simulated_layer, simulated_total = result.series("layer_error"), result.series("total_error")
    resolved = predicted.layer_error > 1e-4  # float32 scans floor the simulated errors near 1e-6
    np.testing.assert_allclose(simulated_layer[resolved], predicted.layer_error[resolved], rtol=1e-3)
    np.testing.assert_allclose(simulated_total, predicted.total_error, rtol=1e-3)
    window = np.flatnonzero(resolved)
    window = window[window >= 3]
    rate_sim = fitted_rate(simulated_layer[window])
    rate_dc = spectral_radius_map(law, plant).ravel()[0]
    assert spectral_radius_map(law, plant).max() < 1
    assert rate_sim == pytest.approx(fitted_rate(predicted.layer_error[window]), rel=0.02)
    # a flat film on a smooth substrate excites low frequencies: the observed rate is the DC mode's
    assert rate_sim == pytest.approx(rate_dc, abs=0.05)


def test_total_error_settles_at_the_predicted_offset():
    config = lti_config(0.0)
    law, plant, predicted = prediction_for("test4", config, 60)
    reference = np.zeros_like(plant)
    reference.ravel()[0] = 1.0
    _, e_star = steady_state(law, plant, reference)
    # ‖e_l‖/‖g_d(l)‖ → |E*(0)|/l: total error in units of one layer's increment
    assert predicted.total_error[-1] * 60 == pytest.approx(abs(e_star.ravel()[0]), rel=0.02)


def test_predicted_unstable_plant_error_diverges_in_simulation():
    law, h0 = nominal("test1")
    gain = lambda rep: spectral_radius_map(law, (1 + rep) * h0).max()  # noqa: E731
    stable, unstable = 1.4, 2.2
    assert gain(stable) < 1 < gain(unstable)
    converging = simulate(PRESETS["test1"], lti_config(stable), layers=20).series("layer_error")
    diverging_config = lti_config(unstable)
    diverging = simulate(PRESETS["test1"], diverging_config, layers=20).series("layer_error")
    _, _, predicted = prediction_for("test1", diverging_config, 20)
    _, _, predicted_stable = prediction_for("test1", lti_config(stable), 20)
    assert converging[-1] < 1e-2 * converging[0]
    assert fitted_rate(converging[5:]) == pytest.approx(fitted_rate(predicted_stable.layer_error[5:]), rel=0.01)
    assert diverging[-1] > 3 * diverging[0]
    # before the pulse widths saturate, the growth is the predicted one
    assert diverging[1:7] == pytest.approx(predicted.layer_error[1:7], rel=1e-3)
    assert fitted_rate(predicted.layer_error[8:]) == pytest.approx(gain(unstable), rel=0.02)


def test_analyse_design_reports_for_all_presets():
    kernel = gaussian_kernel()
    for name, design in PRESETS.items():
        report = analyse_design(design, kernel, SHAPE, radii=(1.0, 25.0), points=32, name=name)
        assert report.rho_nominal < 1
        assert report.rho_worst_case[1.0] < 1 < report.rho_worst_case[25.0]
        assert 0 < report.dc_rate < report.rho_nominal
        assert report.as_dict()["name"] == name


def test_full_spectrum_image_is_hermitian_consistent():
    shape = (6, 7)
    x = np.random.default_rng(2).normal(size=shape)
    full = np.abs(scipy.fft.fft2(x))
    image = full_spectrum_image(np.abs(scipy.fft.rfft2(x)), shape)
    np.testing.assert_allclose(image, np.fft.fftshift(full), atol=1e-12)
