"""RMC analysis (Altın et al. Sec. III-VI) against brute force on tiny lifted interval matrices."""
import itertools
import json

import numpy as np
import pytest
import scipy.fft

from silc_ros.analysis.rmc import (
    IntervalKernel,
    design_rmc,
    half_spectrum_weights,
    iid_interval_mean_square_gain,
    log_weight_grid,
    no_silc_rmc,
    radius_matrix_norms,
    rmc_analysis,
    rmc_map,
    rmc_map_broadcast,
    spectral_norm_of_map,
)
from silc_ros.laws.no_silc import no_silc_filters
from silc_ros.laws.presets import no_silc_design
from silc_ros.laws.silc_mpc_dense import lifted_plant
from silc_ros.model.kernels import gaussian_kernel, kernel_transfer
from silc_ros.model.plant import EjetPrinter, PrinterConfig

# A 1x3 kernel on a 1x5 periodic grid: the lifted plant is 5x5 with 15 uncertain entries,
# so all 2^15 vertices of the interval matrix can be enumerated.
TINY_GRID = (1, 5)
TINY_KERNEL = np.array([[0.3, 1.0, 0.5]])
TINY_RADIUS = np.array([[0.05, 0.12, 0.08]])


def bccb_from_spectrum(half_spectrum, shape):
    """Lifted BCCB matrix of a filter given on the rfft2 half spectrum (row-major vectorisation)."""
    impulse = scipy.fft.irfft2(half_spectrum, s=shape)
    rows, cols = shape
    y, x = np.divmod(np.arange(rows * cols), cols)
    return impulse[(y[:, None] - y[None, :]) % rows, (x[:, None] - x[None, :]) % cols]


def tiny_interval(scale=1.0):
    return IntervalKernel(TINY_KERNEL - scale * TINY_RADIUS, TINY_KERNEL + scale * TINY_RADIUS)


def lifted_interval(interval):
    """Lifted lower/upper bound matrices and the mask of uncertain entries."""
    lower, upper = lifted_plant(interval.lower, TINY_GRID), lifted_plant(interval.upper, TINY_GRID)
    return lower, upper, upper > lower


def all_vertices(interval):
    lower, upper, mask = lifted_interval(interval)
    count = int(mask.sum())
    signs = np.array(list(itertools.product((0.0, 1.0), repeat=count)))
    vertices = np.broadcast_to(lower, (signs.shape[0],) + lower.shape).copy()
    vertices[:, mask] = lower[mask] + signs * (upper[mask] - lower[mask])
    return vertices


def interior_points(interval, count, rng):
    lower, upper, _ = lifted_interval(interval)
    return lower + rng.uniform(size=(count,) + lower.shape) * (upper - lower)


def tiny_law(interval, s=0.05, r=0.02):
    transfer = kernel_transfer(interval.centre, TINY_GRID)
    lf, le = no_silc_filters(transfer, 1.0, s, r)
    return bccb_from_spectrum(lf, TINY_GRID), bccb_from_spectrum(le, TINY_GRID), lf, le, transfer


def batched_norm(matrices, order):
    if order == 2:
        return np.linalg.svd(matrices, compute_uv=False)[..., 0]
    axis = -2 if order == 1 else -1
    return np.abs(matrices).sum(axis=axis).max(axis=-1)


def test_bccb_lifting_matches_the_dft():
    transfer = kernel_transfer(TINY_KERNEL, TINY_GRID)
    np.testing.assert_allclose(bccb_from_spectrum(transfer, TINY_GRID), lifted_plant(TINY_KERNEL, TINY_GRID),
                               atol=1e-12)


@pytest.mark.parametrize("order", [1, 2, np.inf])
def test_prop1_norm_maximum_over_interval_is_at_a_vertex(order):
    interval = tiny_interval()
    lf, le, *_ = tiny_law(interval)
    vertex_norms = batched_norm(lf - le @ all_vertices(interval), order)
    rng = np.random.default_rng(3)
    interior_norms = batched_norm(lf - le @ interior_points(interval, 4000, rng), order)
    assert interior_norms.max() <= vertex_norms.max() + 1e-12
    # the vertex maximum is genuinely larger than what random interior points reach
    assert vertex_norms.max() > interior_norms.max()


def test_prop3_radius_norms_equal_r_int_and_the_vertex_maximum():
    interval = tiny_interval()
    lifted_radius = lifted_plant(interval.radius, TINY_GRID)
    for order in (1, 2, np.inf):
        assert np.linalg.norm(lifted_radius, order) == pytest.approx(interval.r_int, rel=1e-12)
    assert interval.r_int == pytest.approx(TINY_RADIUS.sum())
    norms = radius_matrix_norms(interval.radius, TINY_GRID)
    assert norms["1"] == pytest.approx(interval.r_int) and norms["inf"] == pytest.approx(interval.r_int)
    assert norms["2"] == pytest.approx(interval.r_int)
    deltas = all_vertices(interval) - lifted_plant(interval.centre, TINY_GRID)
    for order in (1, 2, np.inf):
        assert batched_norm(deltas, order).max() == pytest.approx(interval.r_int, rel=1e-12)


def test_prop4_a_bccb_vertex_reaches_the_1_norm_maximum():
    interval = tiny_interval()
    lf, le, *_ = tiny_law(interval)
    overall = batched_norm(lf - le @ all_vertices(interval), 1).max()
    bccb = [lifted_plant(interval.vertex(np.array([signs])), TINY_GRID)
            for signs in itertools.product((-1.0, 1.0), repeat=TINY_KERNEL.size)]
    assert batched_norm(lf - le @ np.array(bccb), 1).max() == pytest.approx(overall, rel=1e-12)


def test_dft_figures_equal_lifted_matrix_norms_and_solve_the_lyapunov_equation():
    interval = tiny_interval()
    lf_lift, le_lift, lf, le, transfer = tiny_law(interval)
    analysis = rmc_analysis(lf, le, transfer, interval.r_int)
    t_lift = lf_lift - le_lift @ lifted_plant(interval.centre, TINY_GRID)
    assert analysis.norm_closed_loop == pytest.approx(np.linalg.norm(t_lift, 2), rel=1e-12)
    assert analysis.norm_error_filter == pytest.approx(np.linalg.norm(le_lift, 2), rel=1e-12)
    p_lift = bccb_from_spectrum(analysis.lyapunov, TINY_GRID)
    np.testing.assert_allclose(t_lift.T @ p_lift @ t_lift - p_lift, -np.eye(t_lift.shape[0]), atol=1e-10)
    assert analysis.r_max == pytest.approx((1 - analysis.norm_closed_loop) / analysis.norm_error_filter)


def test_half_spectrum_maximum_equals_full_spectrum_maximum_for_a_complex_plant():
    kernel = gaussian_kernel(3, 0.8, 0.6, total_nm_per_um=1.0, skew=0.4)
    shape = (6, 7)
    half = kernel_transfer(kernel, shape)
    full = scipy.fft.fft2(np.roll(np.pad(kernel, ((0, 3), (0, 4))), (-1, -1), axis=(0, 1)))
    assert np.abs(half.imag).max() > 1e-3
    lf_half, le_half = no_silc_filters(half, 1.0, 0.01, 0.03)
    lf_full, le_full = no_silc_filters(full, 1.0, 0.01, 0.03)
    assert np.abs(lf_half - le_half * half).max() == pytest.approx(np.abs(lf_full - le_full * full).max())
    weights = half_spectrum_weights(shape)
    assert weights.sum() == shape[0] * shape[1]
    x = np.random.default_rng(0).normal(size=shape)
    assert spectral_norm_of_map(scipy.fft.rfft2(x), shape) == pytest.approx(np.linalg.norm(x))


def test_r_max_is_a_lower_bound_on_the_smallest_destabilising_interval(capsys):
    """Scale the interval until some vertex makes ‖L_f - L_e H‖₂ reach 1 (Prop. 1: vertices suffice)."""
    interval = tiny_interval()
    lf_lift, le_lift, lf, le, transfer = tiny_law(interval, s=0.02, r=0.05)
    analysis = rmc_analysis(lf, le, transfer, interval.r_int)

    def worst(scale):
        return batched_norm(lf_lift - le_lift @ all_vertices(tiny_interval(scale)), 2).max()

    low, high = 0.0, 1.0
    while worst(high) < 1:
        high *= 2
    for _ in range(24):                       # the critical scale to 1e-7 of its bracket: far below any margin
        mid = 0.5 * (low + high)
        low, high = (mid, high) if worst(mid) < 1 else (low, mid)
    critical_r_int = high * interval.r_int
    assert analysis.r_max <= critical_r_int
    assert analysis.r_max <= analysis.bccb_radius
    # Theorem 1's rate bound holds at the vertices of any interval inside the radius
    inside = tiny_interval(0.99 * analysis.r_max / interval.r_int)
    rate = batched_norm(lf_lift - le_lift @ all_vertices(inside), 2).max()
    assert rate <= analysis.norm_closed_loop + inside.r_int * analysis.norm_error_filter + 1e-12
    assert rate < 1
    with capsys.disabled():
        print(f"\n  r_max = {analysis.r_max:.4f}, BCCB radius = {analysis.bccb_radius:.4f}, smallest destabilising "
              f"r_int = {critical_r_int:.4f} (r_max / critical = {analysis.r_max / critical_r_int:.3f})")


def test_sensitivity_is_the_converged_error_and_k_o_its_complement():
    interval = IntervalKernel.from_sigma(gaussian_kernel(), 1.0, 1)
    shape = (16, 16)
    analysis = no_silc_rmc(interval, 1.0, 0.003, 0.01, shape)
    law = no_silc_design(1.0, 0.003, 0.01).build_law(kernel_transfer(interval.centre, shape))
    h = kernel_transfer(interval.centre, shape)
    reference = np.ones_like(h)
    f = np.zeros_like(h)
    for _ in range(3000):
        f = law.input_filter * f + law.layer_error_filter * (reference - h * f)
    np.testing.assert_allclose(reference - h * f, analysis.sensitivity, atol=1e-8)
    np.testing.assert_allclose(analysis.precompensator, 1 - analysis.sensitivity, atol=1e-12)


def test_map_matches_per_design_analysis_in_the_simulators_normalisation():
    interval = IntervalKernel.from_sigma(gaussian_kernel(), 1.0, 2)
    shape = (40, 40)
    weights = log_weight_grid(21)
    fast = rmc_map(interval, shape, weights, weights)
    reference = rmc_map_broadcast(interval, shape, weights, weights)
    np.testing.assert_allclose(fast.norm_error_filter, reference.norm_error_filter, rtol=1e-12)
    np.testing.assert_allclose(fast.norm_closed_loop, reference.norm_closed_loop, rtol=1e-12, atol=1e-15)
    resolved = (1 - reference.norm_closed_loop) > 1e-6
    np.testing.assert_allclose(fast.r_max[resolved], reference.r_max[resolved], rtol=1e-8)
    for i, j in [(0, 0), (5, 12), (10, 10), (14, 6), (20, 20), (3, 17)]:
        analysis = design_rmc(no_silc_design(1.0, weights[j], weights[i]), interval, shape)
        assert fast.norm_error_filter[i, j] == pytest.approx(analysis.norm_error_filter, rel=1e-10)
        assert fast.r_max[i, j] == pytest.approx(analysis.r_max, rel=1e-6)
        assert fast.verdict(interval.r_int)[i, j] == analysis.rmc


def test_map_has_seed_b_s_demarcation_along_s():
    """Large s is RMC, small s is not, and the boundary moves to larger s for wider bounds."""
    shape = (100, 100)
    weights = log_weight_grid(41)
    boundaries = []
    for level in (1, 2, 3):
        interval = IntervalKernel.from_sigma(gaussian_kernel(), 1.0, level)
        satisfied = rmc_map(interval, shape, weights, weights).verdict(interval.r_int)
        assert satisfied[:, -1].all() and not satisfied[:, 0].any()
        boundaries.append(np.argmax(satisfied, axis=1))
    assert np.all(boundaries[0] <= boundaries[1]) and np.all(boundaries[1] <= boundaries[2])
    assert np.any(boundaries[0] < boundaries[2])


def test_interval_kernel_validation_and_file_round_trip(tmp_path):
    with pytest.raises(ValueError):
        IntervalKernel(np.ones((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError):
        IntervalKernel(np.ones((2, 3)), np.ones((2, 3)))
    interval = IntervalKernel.from_sigma(gaussian_kernel(), 2.0, 3)
    assert interval.r_int == pytest.approx(25 * 6.0)
    np.testing.assert_allclose(interval.centre, gaussian_kernel())
    path = tmp_path / "bounds.json"
    path.write_text(json.dumps({"lower": interval.lower.tolist(), "upper": interval.upper.tolist()}))
    loaded = IntervalKernel.from_file(path)
    np.testing.assert_allclose(loaded.radius, interval.radius)


def test_iid_interval_mean_square_gain_predicts_the_printers_input_dither():
    """Second-moment prediction G/(1-G) of the unsaturated loop against the printer's interval kernels."""
    shape = (12, 12)
    halfwidth = 12.0
    config = PrinterConfig(rows=shape[0], cols=shape[1], noise_mode="interval", interval_halfwidth=halfwidth,
                           repetitive_error=0.0, spreading_per_nm=0.0, substrate_roughness_nm=0.0)
    printer = EjetPrinter(config)
    transfer = kernel_transfer(config.kernel, shape)
    law = no_silc_design(1.0, 1e-4, 1e-4).build_law(transfer)
    t_o = law.input_filter - law.layer_error_filter * transfer
    gain = iid_interval_mean_square_gain(t_o, law.layer_error_filter, shape, halfwidth, config.kernel.size)
    assert 0.05 < gain < 0.8
    reference = np.full(shape, 150.0)
    f_star = scipy.fft.irfft2(scipy.fft.rfft2(reference) / transfer, s=shape)
    f = f_star.copy()
    deviations = []
    for iteration in range(1, 1601):
        increment, _ = printer.deposit(f, iteration)
        error = scipy.fft.rfft2(reference - increment)
        f = scipy.fft.irfft2(law.input_filter * scipy.fft.rfft2(f) + law.layer_error_filter * error, s=shape)
        if iteration > 100:
            deviations.append(np.sum((f - f_star) ** 2))
    measured = np.mean(deviations) / np.sum(f_star ** 2)
    assert measured == pytest.approx(gain / (1 - gain), rel=0.15)
