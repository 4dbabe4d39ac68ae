"""The update laws equal the minimisers of the costs they claim to minimise."""
import numpy as np
import pytest
import scipy.fft

from lifted_cost import minimise_mpc_cost
from silc_ros.laws.ho_silc import ho_silc_filters
from silc_ros.laws.no_silc import no_silc_filters
from silc_ros.laws.silc_mpc import MpcWeights, horizon_matrices, silc_mpc_law, silc_mpc_plan
from silc_ros.laws.silc_mpc_dense import DenseSilcMpc, check_dense_size, lifted_plant
from silc_ros.model.kernels import gaussian_kernel, kernel_transfer

SHAPE = (6, 8)


def spectra(*maps):
    return [scipy.fft.rfft2(m) for m in maps]


def inverse(spectrum):
    return scipy.fft.irfft2(spectrum, s=SHAPE, axes=(-2, -1))


@pytest.fixture(params=["symmetric", "skewed"])
def kernel(request):
    # the skewed kernel is not point-symmetric, so H0 is complex
    return gaussian_kernel(3, 0.8, 0.6, total_nm_per_um=1.0, skew=0.0 if request.param == "symmetric" else 0.4)


@pytest.fixture
def data():
    rng = np.random.default_rng(7)
    return [rng.normal(size=SHAPE) for _ in range(4)]  # f_l, e_l, Δe_l, r


def test_skewed_kernel_has_complex_transfer():
    h = kernel_transfer(gaussian_kernel(3, 0.8, 0.6, skew=0.4), SHAPE)
    assert np.abs(h.imag).max() > 1e-3 * np.abs(h).max()


def test_lifted_plant_is_the_fft_convolution(kernel, data):
    f = data[0]
    lifted = lifted_plant(kernel, SHAPE) @ f.ravel()
    assert np.allclose(lifted.reshape(SHAPE), inverse(kernel_transfer(kernel, SHAPE) * scipy.fft.rfft2(f)))


@pytest.mark.parametrize("horizon", [1, 2, 3, 5])
@pytest.mark.parametrize("terminal", [0.0, 1.0])
def test_fast_solver_equals_dense_and_cost_minimiser(kernel, data, horizon, terminal):
    rng = np.random.default_rng(horizon * 10 + int(terminal))
    weights = MpcWeights(q=rng.uniform(0.1, 1.0, horizon + 1), s=rng.uniform(0.01, 0.2, horizon),
                         r=rng.uniform(0.01, 0.2, horizon), terminal=terminal)
    f, e, d, ref = data
    transfer = kernel_transfer(kernel, SHAPE)
    fast_plan = inverse(silc_mpc_plan(transfer, weights, *spectra(f, e, d, ref)))
    dense_plan = DenseSilcMpc(kernel, SHAPE, weights).plan(f, e, d, ref)
    brute = minimise_mpc_cost(lifted_plant(kernel, SHAPE), weights.q, weights.s, weights.r, terminal,
                              f, e, d, ref).reshape(dense_plan.shape)
    scale = np.abs(brute).max()
    assert np.abs(fast_plan - dense_plan).max() <= 1e-9 * scale
    assert np.abs(fast_plan - brute).max() <= 1e-9 * scale
    law = silc_mpc_law(transfer, weights)
    first = law.next_input(_Grid(), *spectra(f, e, d, ref))
    assert np.abs(first - brute[0]).max() <= 1e-9 * scale


class _Grid:
    """The two transforms SpectralLaw.next_input needs, on the test grid."""

    def inverse(self, spectrum):
        return inverse(spectrum)


def test_printed_off_diagonal_sign_is_not_the_minimiser(kernel, data):
    """Afkhami et al. eq. (10) prints -H0ᵀ(...)H0 off the diagonal; the cost gives +. Show the printed one is worse."""
    weights = MpcWeights(q=[0.5, 0.5, 0.5], s=[0.02, 0.02], r=[0.01, 0.01], terminal=1.0)
    transfer = kernel_transfer(kernel, SHAPE)
    power = np.abs(transfer) ** 2
    correct = horizon_matrices(power, weights)
    printed = correct.copy()
    tail = weights.q[2] + weights.terminal
    printed[..., 0, 1] = printed[..., 1, 0] = -tail * power - weights.r[1]
    assert np.abs(correct - printed).max() > 0.1 * np.abs(correct).max()
    f, e, d, ref = data
    brute = minimise_mpc_cost(lifted_plant(kernel, SHAPE), weights.q, weights.s, weights.r, weights.terminal,
                              f, e, d, ref)
    correct_plan = inverse(silc_mpc_plan(transfer, weights, *spectra(f, e, d, ref))).reshape(brute.shape)
    assert np.allclose(correct_plan, brute, atol=1e-9 * np.abs(brute).max())
    # the printed Hessian, with the same linear term, gives a different (non-minimising) answer
    linear = np.einsum("...ij,...j->...i", correct.astype(complex),
                       np.moveaxis(silc_mpc_plan(transfer, weights, *spectra(f, e, d, ref)), 0, -1))
    printed_plan = np.moveaxis(np.linalg.solve(printed.astype(complex), linear[..., None])[..., 0], -1, 0)
    printed_maps = inverse(printed_plan).reshape(brute.shape)
    assert np.abs(printed_maps - brute).max() > 1e-3 * np.abs(brute).max()


def test_ho_silc_eq7_minimises_cost4(kernel, data):
    q_layer, q_total, s, r = 0.3, 0.9, 0.05, 0.02
    f, e, d, ref = data
    brute = minimise_mpc_cost(lifted_plant(kernel, SHAPE), [q_layer, q_total], [s], [r], 0.0, f, e, d, ref)[0]
    lf, le, lde = ho_silc_filters(kernel_transfer(kernel, SHAPE), q_layer, q_total, s, r)
    F, E, D = spectra(f, e, d)
    assert np.allclose(inverse(lf * F + le * E + lde * D).ravel(), brute, atol=1e-10)


def test_no_silc_minimises_seed_b_cost(kernel, data):
    """NO-SILC (Altın et al. Sec. VII-B) is HO-SILC without the total-error term, on the error of the last run."""
    q, s, r = 1.0, 0.1, 0.05
    f, _, error, _ = data
    brute = minimise_mpc_cost(lifted_plant(kernel, SHAPE), [q, 0.0], [s], [r], 0.0, f, 0 * f, error, 0 * f)[0]
    lf, le = no_silc_filters(kernel_transfer(kernel, SHAPE), q, s, r)
    F, E = spectra(f, error)
    assert np.allclose(inverse(lf * F + le * E).ravel(), brute, atol=1e-10)


def test_silc_mpc_reduces_to_ho_silc(kernel):
    transfer = kernel_transfer(kernel, SHAPE)
    mpc = silc_mpc_law(transfer, MpcWeights(q=[0.3, 0.9], s=[0.05], r=[0.02]))
    lf, le, lde = ho_silc_filters(transfer, 0.3, 0.9, 0.05, 0.02)
    assert np.allclose(mpc.input_filter, lf) and np.allclose(mpc.total_error_filter, le)
    assert np.allclose(mpc.layer_error_filter, lde) and np.allclose(mpc.reference_filter, 0)


def test_terminal_cost_with_unit_horizon_adds_to_total_error_weight(kernel, data):
    """N=1 with P_N: when the last layer matched the nominal plant (d = r) it is HO-SILC with q_1 + P_N."""
    transfer = kernel_transfer(kernel, SHAPE)
    f, e, _, ref = data
    layer_error = ref - inverse(transfer * scipy.fft.rfft2(f))     # Δe_l = r - H0 f_l
    mpc = silc_mpc_law(transfer, MpcWeights(q=[0.3, 0.9], s=[0.05], r=[0.02], terminal=0.7))
    lf, le, lde = ho_silc_filters(transfer, 0.3, 0.9 + 0.7, 0.05, 0.02)
    F, E, D, R = spectra(f, e, layer_error, ref)
    assert np.allclose(inverse(mpc.apply(F, E, D, R)), inverse(lf * F + le * E + lde * D))


def test_dense_solver_refuses_large_grids_with_reason():
    with pytest.raises(ValueError, match="GiB.*fast per-frequency"):
        check_dense_size((100, 100), 2)
    check_dense_size((20, 20), 5)


@pytest.mark.parametrize("bad", [
    dict(q=[1, 1], s=[0.1, 0.1], r=[0.1, 0.1]),
    dict(q=[1, 1, 1], s=[0.1], r=[0.1, 0.1]),
    dict(q=[1, -1], s=[0.1], r=[0.1]),
    dict(q=[1, 1], s=[np.nan], r=[0.1]),
    dict(q=[1], s=[], r=[]),
    dict(q=[1, 1], s=[0.1], r=[0.1], terminal=-1),
])
def test_invalid_weights_are_refused(bad):
    with pytest.raises(ValueError):
        MpcWeights(**bad)
