"""Constrained SILC-MPC: ADMM against a dense bound-constrained least squares of cost (8)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from silc_ros.laws.constrained_mpc import (
    ClippedDesign,
    ConstrainedDesign,
    ConstrainedSilcMpcLaw,
    HorizonBoxSolver,
    constrained_design,
    input_bounds_um,
)
from silc_ros.laws.presets import ALGORITHMS, PRESETS, ControllerDesign
from silc_ros.laws.silc_mpc import MpcWeights, horizon_matrices, silc_mpc_law, silc_mpc_plan
from silc_ros.laws.silc_mpc_dense import lifted_plant
from silc_ros.loop.controller import LayerController
from silc_ros.loop.simulator import simulate
from silc_ros.model.calibration import PulseCalibration
from silc_ros.model.kernels import SpectralGrid, gaussian_kernel, kernel_transfer
from silc_ros.model.plant import PrinterConfig
from silc_ros.model.references import flat_film

SHAPE = (6, 8)
#: Kernel with unit DC gain: the weights see errors and inputs in the same units.
KERNEL = gaussian_kernel(size=3, sigma_x_px=0.8, sigma_y_px=0.7, total_nm_per_um=1.0, skew=0.2)
TIGHT = {"tolerance": 1e-11, "max_iterations": 50000}


def cost_least_squares(plant, weights: MpcWeights, input_um, total_error, layer_error, increment,
                       error_weight_map=None, roughness=None):
    """Cost (8) as ``‖A f - b‖²`` over the stacked horizon, built term by term from the predictions.

    Eq. (5): ``Δe_{l+1} = d - H f_1``, ``e_{l+1} = e_l + d - H f_1`` with ``d = Δe_l + H f_l``;
    eq. (13): ``e_{l+j} = e_l + j r - H Σ_{k<=j} f_k``; effort terms ``s_j |f_j|²``, ``r_j |f_j - f_{j-1}|²``.
    With ``error_weight_map`` ``W`` every error term is ``q ‖W^{1/2} e‖²``: its rows are scaled by ``sqrt(W)``
    pixel by pixel (the effort rows are not). With ``roughness = (λ_ρ, film_mask)`` every error term also gets
    the rows ``sqrt(q λ_ρ) C_film (·)``, ``C_film`` the film-mean-removing projector: ``‖C e‖² = n var_film(e)``
    (eq. R1 of docs/constrained.md, written out as a dense matrix).
    """
    n, size = weights.horizon, plant.shape[0]
    eye = np.eye(size)
    f0, e0, d0, ref = (np.ravel(v) for v in (input_um, total_error, layer_error, increment))
    d = d0 + plant @ f0
    rows, rhs = [], []

    pixel = np.ones(size) if error_weight_map is None else np.ravel(error_weight_map)
    centring = None
    if roughness is not None:
        film = np.ravel(roughness[1]).astype(float)
        centring = np.sqrt(roughness[0]) * (np.diag(film) - np.outer(film, film) / film.sum())

    def term(weight, blocks, target, rows_weight=None):
        a = np.zeros((size, size * n))
        for j, block in blocks:
            a[:, j * size:(j + 1) * size] += block
        scale = np.sqrt(weight * (1.0 if rows_weight is None else rows_weight))
        rows.append(np.reshape(scale, (-1, 1)) * a)
        rhs.append(scale * target)
        if rows_weight is not None and centring is not None:           # an error term: its roughness rows
            rows.append(np.sqrt(weight) * centring @ a)
            rhs.append(np.sqrt(weight) * centring @ target)

    q = weights.q
    term(q[0], [(0, plant)], d, pixel)                      # Δe_{l+1} = d - H f_1
    term(q[1], [(0, plant)], e0 + d, pixel)                 # e_{l+1}
    for j in range(2, n + 1):
        term(q[j], [(k, plant) for k in range(j)], e0 + j * ref, pixel)
    term(weights.terminal, [(k, plant) for k in range(n)], e0 + n * ref, pixel)
    for j in range(n):
        term(weights.s[j], [(j, eye)], np.zeros(size))
        term(weights.r[j], [(j, eye)] + ([(j - 1, -eye)] if j else []), f0 if j == 0 else np.zeros(size))
    return np.vstack(rows), np.concatenate(rhs)


def dense_constrained_solve(weights, data, lower, upper, error_weight_map=None, roughness=None):
    """Bound-constrained minimiser of cost (8) (row-weighted by ``W``, with roughness rows, if given) by scipy's
    BVLS (exact active set)."""
    a, b = cost_least_squares(lifted_plant(KERNEL, SHAPE), weights, *data, error_weight_map=error_weight_map,
                              roughness=roughness)
    n = weights.horizon
    lo, hi = np.tile(np.ravel(lower), n), np.tile(np.ravel(upper), n)
    fixed = lo == hi                                           # keep-out pixels: eliminate them
    solution = lo.copy()
    result = scipy.optimize.lsq_linear(a[:, ~fixed], b - a[:, fixed] @ lo[fixed], bounds=(lo[~fixed], hi[~fixed]),
                                       method="bvls", tol=1e-15)
    solution[~fixed] = result.x
    return solution.reshape((n,) + SHAPE)


def weights_of(horizon: int, terminal: float = 0.5) -> MpcWeights:
    return MpcWeights(q=np.linspace(1.0, 0.5, horizon + 1), s=np.full(horizon, 0.03), r=np.full(horizon, 0.01),
                      terminal=terminal)


def random_data(seed: int, scale: float = 1.0):
    """``f_l, e_l, Δe_l, r`` maps that push the plan outside ``[0, 2]`` in places."""
    rng = np.random.default_rng(seed)
    increment = np.zeros(SHAPE)
    increment[1:5, 2:6] = 1.0                                    # a pad with a zero margin
    return (rng.uniform(0.0, 2.0, SHAPE), scale * rng.normal(0.0, 1.5, SHAPE),
            scale * rng.normal(0.0, 1.0, SHAPE), increment)


def law_on(weights, **options) -> ConstrainedSilcMpcLaw:
    return ConstrainedSilcMpcLaw(kernel_transfer(KERNEL, SHAPE), weights, **options)


def spectra(grid, data):
    return [grid.forward(v) for v in data]


@pytest.mark.parametrize("horizon", [1, 2, 3])
def test_matches_dense_bound_constrained_least_squares(horizon):
    weights = weights_of(horizon)
    grid = SpectralGrid(SHAPE)
    for seed in range(3):
        data = random_data(seed)
        law = law_on(weights, input_limits_um=(0.0, 2.0), **TIGHT)
        solution = law.plan(grid, *spectra(grid, data))
        lower, upper = law.bounds(grid)
        expected = dense_constrained_solve(weights, data, lower, upper)
        active = np.isclose(expected, 0.0) | np.isclose(expected, 2.0)
        assert active.any() and not active.all()          # the bounds bind, not everywhere
        assert solution.converged and solution.residual <= 1e-11
        np.testing.assert_allclose(solution.horizon_um, expected, atol=1e-6, rtol=0)


def test_matches_dense_with_keep_out_map():
    weights = weights_of(2)
    grid = SpectralGrid(SHAPE)
    data = random_data(7)
    keep_out = np.zeros(SHAPE, bool)
    keep_out[0, :] = keep_out[:, 0] = True
    bound = np.where(keep_out, 0.0, 1.5)
    law = law_on(weights, input_limits_um=(0.1, 2.0), upper_bound_um=bound, **TIGHT)
    solution = law.plan(grid, *spectra(grid, data))
    lower, upper = law.bounds(grid)
    assert np.all(lower[keep_out] == 0) and np.all(upper[keep_out] == 0) and np.all(lower[~keep_out] == 0.1)
    expected = dense_constrained_solve(weights, data, lower, upper)
    np.testing.assert_allclose(solution.horizon_um, expected, atol=1e-6, rtol=0)
    assert np.all(solution.horizon_um[:, keep_out] == 0.0)


def test_kkt_residual_is_zero_only_at_the_minimiser():
    weights = weights_of(2)
    grid = SpectralGrid(SHAPE)
    data = random_data(3)
    law = law_on(weights, **TIGHT)
    solution = law.plan(grid, *spectra(grid, data))
    lower, upper = law.bounds(grid)
    plan = law.unconstrained_plan(*spectra(grid, data))
    solver = law.solver(grid)
    assert solver.kkt_residual(solution.horizon_um, plan, lower, upper) <= 1e-11
    perturbed = np.clip(solution.horizon_um + 1e-3 * np.random.default_rng(0).normal(size=solution.horizon_um.shape),
                        lower, upper)
    assert solver.kkt_residual(perturbed, plan, lower, upper) > 1e-5


def test_gradient_is_the_lifted_hessian_times_the_offset():
    """∇J = X (f - P) by FFT equals the dense lifted gradient ``2 Aᵀ(A f - b)/2``."""
    weights = weights_of(3)
    grid = SpectralGrid(SHAPE)
    data = random_data(5)
    law = law_on(weights)
    plan = law.unconstrained_plan(*spectra(grid, data))
    f = np.random.default_rng(1).uniform(0, 2, (3,) + SHAPE)
    a, b = cost_least_squares(lifted_plant(KERNEL, SHAPE), weights, *data)
    expected = (a.T @ (a @ f.ravel() - b)).reshape(f.shape)
    np.testing.assert_allclose(law.solver(grid).gradient(f, plan), expected, atol=1e-10)


@pytest.mark.parametrize("horizon", [1, 2, 3])
def test_inactive_bounds_give_the_unconstrained_fast_solver(horizon):
    weights = weights_of(horizon)
    grid = SpectralGrid(SHAPE)
    transfer = kernel_transfer(KERNEL, SHAPE)
    rng = np.random.default_rng(horizon)
    data = (1.0 + 0.05 * rng.normal(size=SHAPE), 0.05 * rng.normal(size=SHAPE), 0.05 * rng.normal(size=SHAPE),
            np.ones(SHAPE))
    specs = spectra(grid, data)
    unconstrained = grid.inverse(silc_mpc_plan(transfer, weights, *specs))
    assert unconstrained.min() > 0.1 and unconstrained.max() < 1.9
    law = law_on(weights, input_limits_um=(0.0, 2.0))
    solution = law.plan(grid, *specs)
    assert solution.iterations == 0 and solution.residual == 0.0
    np.testing.assert_allclose(solution.horizon_um, unconstrained, atol=1e-12)
    law.reset()
    np.testing.assert_allclose(law.next_input(grid, *specs), silc_mpc_law(transfer, weights).next_input(grid, *specs),
                               atol=1e-12)


def assert_two_layers_within_bounds(law, grid, seed, scale, iterations):
    """Two solves (the second warm-started) return finite inputs inside the law's bounds, with diagnostics."""
    lower, upper = law.bounds(grid)
    for layer in range(2):                                     # also from a warm start
        solution = law.plan(grid, *spectra(grid, random_data(seed + layer, scale)))
        assert np.all(np.isfinite(solution.horizon_um))
        assert np.all(solution.horizon_um >= lower) and np.all(solution.horizon_um <= upper)
        assert law.last_iterations == solution.iterations <= iterations
        assert law.last_residual == solution.residual >= 0


@settings(max_examples=40, deadline=None)
@given(q=st.lists(st.floats(0.0, 2.0), min_size=3, max_size=3), s=st.floats(0.001, 0.5), r=st.floats(0.0, 0.5),
       terminal=st.floats(0.0, 3.0), seed=st.integers(0, 10_000), scale=st.floats(0.01, 20.0),
       f_max=st.floats(0.2, 5.0), f_min=st.floats(-1.0, 0.15), iterations=st.integers(1, 40))
def test_returned_input_always_satisfies_the_bounds(q, s, r, terminal, seed, scale, f_max, f_min, iterations):
    weights = MpcWeights(q=q, s=(s, s), r=(r, r), terminal=terminal)
    grid = SpectralGrid(SHAPE)
    rng = np.random.default_rng(seed)
    bound = np.where(rng.random(SHAPE) < 0.2, 0.0, rng.uniform(0.0, 2 * f_max, SHAPE))
    law = law_on(weights, input_limits_um=(f_min, f_max), upper_bound_um=bound, max_iterations=iterations)
    lower, upper = law.bounds(grid)
    assert np.all(lower >= 0) and np.all(lower <= upper) and np.all(upper <= f_max)
    assert_two_layers_within_bounds(law, grid, seed, scale, iterations)


def test_warm_start_reduces_iterations():
    config = PrinterConfig(rows=24, cols=24, seed=3)
    from silc_ros.model.patterns import square_pad

    reference = square_pad(config.shape, margin_px=5)
    counts = {}
    for warm in (True, False):
        design = constrained_design(PRESETS["test6"].weights, tolerance=1e-8, warm_start=warm)
        law = design.build_law(kernel_transfer(config.kernel, config.shape))
        controller = LayerController(law, reference, config.calibration, 1000.0)
        from silc_ros.model.plant import EjetPrinter

        printer = EjetPrinter(config)
        pulse = controller.start(printer.scan())
        for _ in range(6):
            printer.print_layer(pulse)
            pulse, _ = controller.update(printer.scan())
        counts[warm] = law.iteration_history
    assert len(counts[True]) == 6 and counts[True][0] == counts[False][0]
    assert sum(counts[True][1:]) < sum(counts[False][1:])


def test_registered_in_presets_and_normalised_like_the_fast_law():
    assert "silc_mpc_constrained" in ALGORITHMS
    weights = PRESETS["test4"].weights
    transfer = kernel_transfer(gaussian_kernel(), SHAPE)
    law = ConstrainedDesign(weights=weights).build_law(transfer)
    fast = ControllerDesign("silc_mpc", weights).build_law(transfer)
    assert isinstance(law, ConstrainedSilcMpcLaw) and law.name == "silc_mpc_constrained"
    assert law.input_filter.shape == fast.input_filter.shape
    np.testing.assert_allclose(law.input_filter, fast.input_filter, atol=1e-12)
    assert tuple(law.parameters["input_limits_um"]) == PulseCalibration().input_limits_um
    grid = SpectralGrid(SHAPE)
    rng = np.random.default_rng(0)
    data = [rng.uniform(0.9, 1.1, SHAPE)] + [rng.normal(0, 5.0, SHAPE) for _ in range(2)] + [np.full(SHAPE, 150.0)]
    np.testing.assert_allclose(law.next_input(grid, *spectra(grid, data)), fast.next_input(grid, *spectra(grid, data)),
                               atol=1e-10)


def test_design_subclass_carries_bounds_into_simulate_and_keeps_out():
    from silc_ros.model.patterns import square_pad, with_keep_out

    config = PrinterConfig(rows=20, cols=20, seed=2)
    keep_out = np.zeros(config.shape, bool)
    keep_out[:, :3] = True
    reference = with_keep_out(square_pad(config.shape, margin_px=5), keep_out)
    f_min, f_max = config.calibration.input_limits_um
    design = constrained_design(PRESETS["test4"].weights, config.calibration,
                                upper_bound_um=reference.input_upper_bound_um(f_max))
    assert isinstance(design, ConstrainedDesign) and design.as_dict()["upper_bound_map"]
    result = simulate(design, config, layers=4, reference=reference, keep_maps=True)
    assert len(result.metrics) == 4
    for pulse in result.pulse_widths_us[1:]:
        assert np.all(pulse[keep_out] == 0.0)
        assert pulse.max() <= config.calibration.max_pulse_us


def test_flat_film_where_nothing_binds_follows_the_fast_law():
    config = PrinterConfig(rows=16, cols=16, seed=4)
    fast = simulate(PRESETS["test4"], config, layers=5, keep_maps=True)
    constrained = simulate(ConstrainedDesign(weights=PRESETS["test4"].weights), config, layers=5,
                           keep_maps=True)
    for a, b in zip(fast.pulse_widths_us, constrained.pulse_widths_us):
        np.testing.assert_allclose(a, b, rtol=1e-5)


def test_bounds_validation():
    with pytest.raises(ValueError):
        input_bounds_um(SHAPE, (1.0, 1.0))
    with pytest.raises(ValueError):
        input_bounds_um(SHAPE, None, np.zeros((2, 2)))
    with pytest.raises(ValueError):
        input_bounds_um(SHAPE, None, -np.ones(SHAPE))
    lower, upper = input_bounds_um(SHAPE, (-0.5, 3.0))
    assert np.all(lower == 0) and np.all(upper == 3.0)
    with pytest.raises(ValueError):
        law_on(weights_of(1), relaxation=2.5)
    with pytest.raises(ValueError):
        HorizonBoxSolver(horizon_matrices(np.zeros((2, 2)), MpcWeights(q=(1, 1), s=(0,), r=(0,))), SpectralGrid((2, 2)))
    law = law_on(weights_of(1))
    with pytest.raises(ValueError):
        law.next_input(SpectralGrid((4, 4)), *[np.zeros((4, 3))] * 4)


def test_controller_runs_the_law_and_reports_diagnostics():
    config = PrinterConfig(rows=12, cols=12)
    law = ConstrainedDesign(weights=PRESETS["test6"].weights).build_law(
        kernel_transfer(config.kernel, config.shape))
    controller = LayerController(law, flat_film(config.shape), config.calibration, 1000.0)
    controller.start(np.zeros(config.shape))
    pulse, info = controller.update(np.full(config.shape, 140.0))
    assert pulse.shape == config.shape and info.layer == 1
    assert law.last_iterations == 0 and law.last_residual == 0.0       # nothing binds on a flat film
    bump = np.full(config.shape, 280.0)
    bump[3:7, 3:7] = 900.0                                              # far too high: wants f < 0 there
    pulse, info = controller.update(bump)
    assert law.last_iterations >= 1 and law.last_residual <= law.parameters["tolerance"]
    assert info.saturated_fraction == 0.0 and pulse.min() == 0.0


def test_warm_start_state_round_trip_is_bit_identical():
    weights = weights_of(2)
    grid = SpectralGrid(SHAPE)
    first, second = (spectra(grid, random_data(seed)) for seed in (11, 12))
    law = law_on(weights)
    law.plan(grid, *first)
    state = law.warm_start_state()
    expected = law.next_input(grid, *second)
    other = law_on(weights)
    assert other.warm_start_state() is None
    other.restore_warm_start(state)
    np.testing.assert_array_equal(other.next_input(grid, *second), expected)
    with pytest.raises(ValueError):
        other.restore_warm_start({"horizon_um": np.zeros((3,) + SHAPE), "dual": np.zeros((3,) + SHAPE)})


def test_clipped_baseline_is_the_fast_law_projected_onto_the_same_bounds():
    transfer = kernel_transfer(gaussian_kernel(), SHAPE)
    weights = PRESETS["test4"].weights
    keep_out = np.zeros(SHAPE, bool)
    keep_out[:, :2] = True
    bound = np.where(keep_out, 0.0, 2.0)
    clipped = ClippedDesign(weights=weights, upper_bound_um=bound).build_law(transfer)
    fast = PRESETS["test4"].build_law(transfer)
    assert clipped.input_filter.shape == fast.input_filter.shape
    grid = SpectralGrid(SHAPE)
    rng = np.random.default_rng(2)
    data = spectra(grid, [rng.uniform(0, 2, SHAPE), rng.normal(0, 300, SHAPE), rng.normal(0, 300, SHAPE),
                          np.full(SHAPE, 150.0)])
    expected = np.clip(fast.next_input(grid, *data), 0.0, bound)
    np.testing.assert_allclose(clipped.next_input(grid, *data), expected, atol=1e-12)
    assert np.all(clipped.next_input(grid, *data)[keep_out] == 0.0)


# ---- spatial error weight W(x, y) (eq. W1-W6 of docs/constrained.md) ----

def weight_map(seed: int) -> np.ndarray:
    """1 on the pad of :func:`random_data`, margin weights 0, 0.1 or 0.5 (zeros included) off it."""
    rng = np.random.default_rng(seed + 100)
    return np.where(random_data(seed)[3] > 0, 1.0, rng.choice([0.0, 0.1, 0.5], SHAPE))


def dense_weighted_minimiser(weights, data, error_weight_map):
    """Unconstrained minimiser of the row-weighted lifted cost (numpy lstsq)."""
    a, b = cost_least_squares(lifted_plant(KERNEL, SHAPE), weights, *data, error_weight_map=error_weight_map)
    return np.linalg.lstsq(a, b, rcond=None)[0].reshape((weights.horizon,) + SHAPE)


@pytest.mark.parametrize("horizon", [1, 2, 3])
def test_weighted_matches_dense_bound_constrained_weighted_least_squares(horizon):
    weights = weights_of(horizon)
    grid = SpectralGrid(SHAPE)
    for seed in range(3):
        data, error_weight = random_data(seed), weight_map(seed)
        law = law_on(weights, input_limits_um=(0.0, 2.0), error_weight_map=error_weight, **TIGHT)
        solution = law.plan(grid, *spectra(grid, data))
        lower, upper = law.bounds(grid)
        expected = dense_constrained_solve(weights, data, lower, upper, error_weight)
        active = np.isclose(expected, 0.0) | np.isclose(expected, 2.0)
        assert active.any() and not active.all()
        assert solution.converged and solution.residual <= 1e-11 and solution.iterations > 0
        np.testing.assert_allclose(solution.horizon_um, expected, atol=1e-6, rtol=0)
        # and the weight matters: the unweighted optimum is a different point
        assert np.abs(expected - dense_constrained_solve(weights, data, lower, upper)).max() > 1e-3


def test_weighted_matches_dense_with_keep_out_map_and_lower_bound():
    weights = weights_of(2)
    grid = SpectralGrid(SHAPE)
    data, error_weight = random_data(7), weight_map(7)
    keep_out = np.zeros(SHAPE, bool)
    keep_out[0, :] = keep_out[:, 0] = True
    law = law_on(weights, input_limits_um=(0.1, 2.0), upper_bound_um=np.where(keep_out, 0.0, 1.5),
                 error_weight_map=error_weight, **TIGHT)
    solution = law.plan(grid, *spectra(grid, data))
    lower, upper = law.bounds(grid)
    expected = dense_constrained_solve(weights, data, lower, upper, error_weight)
    np.testing.assert_allclose(solution.horizon_um, expected, atol=1e-6, rtol=0)
    assert np.all(solution.horizon_um[:, keep_out] == 0.0)


def test_weighted_gradient_is_the_lifted_row_weighted_gradient():
    weights = weights_of(3)
    grid = SpectralGrid(SHAPE)
    data, error_weight = random_data(5), weight_map(5)
    law = law_on(weights, error_weight_map=error_weight)
    solver = law.weighted_solver(grid)
    layer = solver.layer_data(*spectra(grid, data))
    f = np.random.default_rng(1).uniform(0, 2, (3,) + SHAPE)
    a, b = cost_least_squares(lifted_plant(KERNEL, SHAPE), weights, *data, error_weight_map=error_weight)
    expected = (a.T @ (a @ f.ravel() - b)).reshape(f.shape)
    np.testing.assert_allclose(solver.gradient(f, layer), expected, atol=1e-10)
    lower, upper = law.bounds(grid)
    optimum = law.plan(grid, *spectra(grid, data)).horizon_um
    assert solver.kkt_residual(optimum, layer, lower, upper) <= law.parameters["tolerance"]
    assert solver.kkt_residual(np.clip(f, lower, upper), layer, lower, upper) > 1e-3


def test_unit_weight_map_is_the_existing_law_bit_for_bit():
    weights = weights_of(2)
    grid = SpectralGrid(SHAPE)
    plain, unit = law_on(weights), law_on(weights, error_weight_map=np.ones(SHAPE))
    assert unit.weighted_solver(grid) is None and unit.parameters == plain.parameters
    for seed in (11, 12, 13):                                # warm-started layers
        specs = spectra(grid, random_data(seed))
        np.testing.assert_array_equal(unit.next_input(grid, *specs), plain.next_input(grid, *specs))
    assert unit.iteration_history == plain.iteration_history


@pytest.mark.parametrize("horizon", [1, 3])
def test_weighted_solver_with_unit_weight_solves_cost_8(horizon):
    """The weighted split (W1-W6) with W ≡ 1, forced, reaches the existing solver's optimum: the regrouped
    error terms of :func:`horizon_error_terms` are cost (8)."""
    from silc_ros.laws.constrained_mpc import WeightedHorizonSolver

    weights = weights_of(horizon)
    grid = SpectralGrid(SHAPE)
    transfer = kernel_transfer(KERNEL, SHAPE)
    data = spectra(grid, random_data(4))
    law = law_on(weights, input_limits_um=(0.0, 2.0), **TIGHT)
    expected = law.plan(grid, *data).horizon_um
    lower, upper = law.bounds(grid)
    solver = WeightedHorizonSolver(transfer, weights, np.ones(SHAPE), grid, **TIGHT)
    solution = solver.solve(solver.layer_data(*data), lower, upper, np.clip(grid.inverse(
        law.unconstrained_plan(*data)), lower, upper))
    np.testing.assert_allclose(solution.horizon_um, expected, atol=1e-6, rtol=0)
    free = solver.solve(solver.layer_data(*data), -np.inf, np.inf, np.zeros((horizon,) + SHAPE))
    np.testing.assert_allclose(free.horizon_um, grid.inverse(silc_mpc_plan(transfer, weights, *data)), atol=1e-6)


@pytest.mark.parametrize("horizon", [1, 2, 3])
def test_weighted_with_inactive_bounds_is_the_dense_unconstrained_weighted_minimiser(horizon):
    weights = weights_of(horizon)
    grid = SpectralGrid(SHAPE)
    rng = np.random.default_rng(horizon)
    data = (1.0 + 0.05 * rng.normal(size=SHAPE), 0.05 * rng.normal(size=SHAPE), 0.05 * rng.normal(size=SHAPE),
            np.ones(SHAPE))
    error_weight = rng.uniform(0.0, 1.0, SHAPE)
    expected = dense_weighted_minimiser(weights, data, error_weight)
    assert expected.min() > 0.1 and expected.max() < 1.9              # the bounds [0, 2] are inactive
    for bounded in (True, False):
        law = law_on(weights, input_limits_um=(0.0, 2.0), error_weight_map=error_weight, bound_horizon=bounded,
                     **TIGHT)
        solution = law.plan(grid, *spectra(grid, data))
        np.testing.assert_allclose(solution.horizon_um, expected, atol=1e-6, rtol=0)


def test_unbounded_horizon_clips_only_the_applied_input():
    weights = weights_of(2)
    grid = SpectralGrid(SHAPE)
    data, error_weight = random_data(2), weight_map(2)
    law = law_on(weights, input_limits_um=(0.0, 2.0), error_weight_map=error_weight, bound_horizon=False, **TIGHT)
    specs = spectra(grid, data)
    applied = law.next_input(grid, *specs)
    free = dense_weighted_minimiser(weights, data, error_weight)
    assert free.min() < 0 and free.max() > 2                            # the optimum leaves the box
    np.testing.assert_allclose(applied, np.clip(free[0], 0.0, 2.0), atol=1e-6)
    assert law.parameters["bound_horizon"] is False and law.parameters["error_weight_map"] is True
    # unweighted and unbounded: the clipped fast law
    plain = law_on(weights, input_limits_um=(0.0, 2.0), bound_horizon=False)
    transfer = kernel_transfer(KERNEL, SHAPE)
    np.testing.assert_allclose(plain.next_input(grid, *specs),
                               np.clip(silc_mpc_law(transfer, weights).next_input(grid, *specs), 0.0, 2.0), atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(q=st.lists(st.floats(0.0, 2.0), min_size=3, max_size=3), s=st.floats(0.001, 0.5), r=st.floats(0.0, 0.5),
       terminal=st.floats(0.0, 3.0), seed=st.integers(0, 10_000), scale=st.floats(0.01, 20.0),
       f_max=st.floats(0.2, 5.0), f_min=st.floats(-1.0, 0.15), iterations=st.integers(1, 40),
       margin=st.floats(0.0, 1.0), penalty=st.one_of(st.none(), st.floats(0.01, 10.0)))
def test_weighted_returned_input_always_satisfies_the_bounds(q, s, r, terminal, seed, scale, f_max, f_min, iterations,
                                                             margin, penalty):
    weights = MpcWeights(q=q, s=(s, s), r=(r, r), terminal=terminal)
    grid = SpectralGrid(SHAPE)
    rng = np.random.default_rng(seed)
    bound = np.where(rng.random(SHAPE) < 0.2, 0.0, rng.uniform(0.0, 2 * f_max, SHAPE))
    error_weight = np.where(rng.random(SHAPE) < 0.5, 1.0, margin * rng.random(SHAPE))
    law = law_on(weights, input_limits_um=(f_min, f_max), upper_bound_um=bound, max_iterations=iterations,
                 error_weight_map=error_weight, error_penalty=penalty)
    assert_two_layers_within_bounds(law, grid, seed, scale, iterations)


def test_weighted_warm_start_state_round_trip_is_bit_identical():
    weights = weights_of(2)
    grid = SpectralGrid(SHAPE)
    first, second = (spectra(grid, random_data(seed)) for seed in (11, 12))
    law = law_on(weights, error_weight_map=weight_map(11))
    law.plan(grid, *first)
    other = law_on(weights, error_weight_map=weight_map(11))
    other.restore_warm_start(law.warm_start_state())
    expected = law.next_input(grid, *second)
    np.testing.assert_array_equal(other.next_input(grid, *second), expected)
    assert other.last_iterations == law.last_iterations > 0


def test_margin_weight_design_through_simulate_keeps_out_and_reports_diagnostics():
    from silc_ros.model.patterns import film_error_weights, square_pad, with_keep_out

    config = PrinterConfig(rows=20, cols=20, seed=2)
    keep_out = np.zeros(config.shape, bool)
    keep_out[:, :3] = True
    reference = with_keep_out(square_pad(config.shape, margin_px=5), keep_out)
    weight = film_error_weights(reference, 0.2)
    assert set(np.unique(weight)) == {0.2, 1.0} and np.all(weight[reference.film_mask] == 1.0)
    assert np.all(weight[keep_out] == 0.2)
    f_max = config.calibration.input_limits_um[1]
    design = constrained_design(PRESETS["test4"].weights, config.calibration, margin_weight=0.2, reference=reference,
                                upper_bound_um=reference.input_upper_bound_um(f_max))
    np.testing.assert_array_equal(design.error_weight_map, weight)
    assert design.as_dict()["error_weight_range"] == [0.2, 1.0]
    result = simulate(design, config, layers=4, reference=reference, keep_maps=True)
    assert all(s["solver_iterations"] > 0 for s in result.solver[1:])
    for pulse in result.pulse_widths_us[1:]:
        assert np.all(pulse[keep_out] == 0.0) and pulse.max() <= config.calibration.max_pulse_us
    unweighted = simulate(constrained_design(PRESETS["test4"].weights, config.calibration,
                                             upper_bound_um=reference.input_upper_bound_um(f_max)),
                          config, layers=4, reference=reference, keep_maps=True)
    assert np.abs(result.pulse_widths_us[-1] - unweighted.pulse_widths_us[-1]).max() > 1.0   # µs: W acts


def test_error_weight_validation():
    from silc_ros.model.patterns import film_error_weights, square_pad

    with pytest.raises(ValueError):
        law_on(weights_of(1), error_weight_map=-np.ones(SHAPE))
    with pytest.raises(ValueError):
        law_on(weights_of(1), error_weight_map=np.zeros(SHAPE))
    with pytest.raises(ValueError):
        law_on(weights_of(1), error_weight_map=np.full((2, 2), 0.5)).next_input(SpectralGrid(SHAPE),
                                                                                *[np.zeros((6, 5))] * 4)
    with pytest.raises(ValueError):                    # W = 0 somewhere and no input weight: not strongly convex
        law_on(MpcWeights(q=(1, 1), s=(0,), r=(0,)), error_weight_map=weight_map(0)).next_input(
            SpectralGrid(SHAPE), *[np.zeros((6, 5))] * 4)
    with pytest.raises(ValueError):
        film_error_weights(square_pad(SHAPE, margin_px=1), 1.5)
    with pytest.raises(ValueError):
        constrained_design(weights_of(1), margin_weight=0.5)          # needs a reference


# ---- roughness weight λ_ρ: Q = diag(W) + λ_ρ C_film (eq. R1-R2 of docs/constrained.md) ----

def film_of(seed: int) -> np.ndarray:
    """The pad of :func:`random_data` as the film."""
    return random_data(seed)[3] > 0


def dense_norm(error_norm) -> np.ndarray:
    """``Q`` as a dense matrix, from its definition (R1)."""
    film = np.ravel(error_norm.film_mask).astype(float) if error_norm.film_mask is not None else None
    q = np.diag(np.ravel(error_norm.weight))
    if film is not None:
        q += error_norm.roughness_weight * (np.diag(film) - np.outer(film, film) / film.sum())
    return q


@pytest.mark.parametrize("roughness_weight", [0.0, 0.3, 4.0])
def test_error_norm_apply_and_shifted_solve_are_the_dense_operator(roughness_weight):
    from silc_ros.laws.error_norm import ErrorNorm

    rng = np.random.default_rng(3)
    norm = ErrorNorm(weight_map(3), roughness_weight, film_of(3) if roughness_weight else None)
    q = dense_norm(norm)
    maps = rng.normal(size=(2,) + SHAPE)
    for k in range(2):
        np.testing.assert_allclose(norm.apply(maps)[k].ravel(), q @ maps[k].ravel(), atol=1e-12)
        np.testing.assert_allclose(norm.shifted_solve(maps, 0.7)[k].ravel(),
                                   np.linalg.solve(q + 0.7 * np.eye(q.shape[0]), maps[k].ravel()), atol=1e-12)
    low, high = norm.eigenvalue_bounds
    eigenvalues = np.linalg.eigvalsh(q)
    assert low - 1e-12 <= eigenvalues.min() and eigenvalues.max() <= high + 1e-12
    # the roughness term is n_film times the film variance of e (what pattern_errors reports, squared)
    e = maps[0]
    extra = e.ravel() @ (q - np.diag(np.ravel(norm.weight))) @ e.ravel()
    expected = roughness_weight * film_of(3).sum() * np.var(e[film_of(3)]) if roughness_weight else 0.0
    assert extra == pytest.approx(expected, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("horizon", [1, 2, 3])
def test_roughness_weight_matches_dense_bound_constrained_least_squares(horizon):
    weights = weights_of(horizon)
    grid = SpectralGrid(SHAPE)
    for seed, with_map in ((0, False), (1, True), (2, True)):
        data, film = random_data(seed), film_of(seed)
        error_weight = weight_map(seed) if with_map else None
        law = law_on(weights, input_limits_um=(0.0, 2.0), error_weight_map=error_weight, roughness_weight=2.0,
                     film_mask=film, **TIGHT)
        assert law.weighted_solver(grid) is not None and law.parameters["roughness_weight"] == 2.0
        solution = law.plan(grid, *spectra(grid, data))
        lower, upper = law.bounds(grid)
        expected = dense_constrained_solve(weights, data, lower, upper, error_weight, roughness=(2.0, film))
        active = np.isclose(expected, 0.0) | np.isclose(expected, 2.0)
        assert active.any() and not active.all()
        assert solution.converged and solution.residual <= 1e-11
        np.testing.assert_allclose(solution.horizon_um, expected, atol=1e-6, rtol=0)
        # the roughness term matters: without it the optimum is another point
        assert np.abs(expected - dense_constrained_solve(weights, data, lower, upper, error_weight)).max() > 1e-3


def test_roughness_weight_gradient_is_the_lifted_gradient():
    weights = weights_of(2)
    grid = SpectralGrid(SHAPE)
    data, film = random_data(6), film_of(6)
    law = law_on(weights, error_weight_map=weight_map(6), roughness_weight=0.8, film_mask=film)
    solver = law.weighted_solver(grid)
    layer = solver.layer_data(*spectra(grid, data))
    f = np.random.default_rng(2).uniform(0, 2, (2,) + SHAPE)
    a, b = cost_least_squares(lifted_plant(KERNEL, SHAPE), weights, *data, error_weight_map=weight_map(6),
                              roughness=(0.8, film))
    np.testing.assert_allclose(solver.gradient(f, layer), (a.T @ (a @ f.ravel() - b)).reshape(f.shape), atol=1e-10)


def test_roughness_weight_validation():
    from silc_ros.model.patterns import square_pad

    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="roughness weight"):
            law_on(weights_of(1), roughness_weight=bad, film_mask=film_of(0))
    with pytest.raises(ValueError, match="film mask"):
        law_on(weights_of(1), roughness_weight=1.0)
    with pytest.raises(ValueError, match="film mask"):
        law_on(weights_of(1), roughness_weight=1.0, film_mask=film_of(0).astype(float))
    with pytest.raises(ValueError, match="at least 2"):
        law_on(weights_of(1), roughness_weight=1.0, film_mask=np.zeros(SHAPE, bool))
    with pytest.raises(ValueError):                    # the mask must be the grid's
        law_on(weights_of(1), roughness_weight=1.0, film_mask=np.ones((3, 3), bool)).next_input(
            SpectralGrid(SHAPE), *[np.zeros((6, 5))] * 4)
    with pytest.raises(ValueError, match="reference"):
        constrained_design(weights_of(1), roughness_weight=1.0)
    design = constrained_design(weights_of(1), roughness_weight=0.0, reference=square_pad(SHAPE, margin_px=1))
    assert design.film_mask is None and "roughness_weight" not in design.as_dict()


def test_roughness_weight_flattens_the_film_of_a_printed_pad():
    """Closed loop on the LPV printer: the roughness term lowers the film roughness of a pad (its purpose) and
    costs total error (the trade-off of docs/constrained.md); λ_ρ = 0 is the unweighted law bit for bit."""
    from silc_ros.model.patterns import pattern_errors, square_pad

    config = PrinterConfig(rows=32, cols=32, seed=1)
    reference = square_pad(config.shape, margin_px=8)
    weights = PRESETS["test4"].weights

    def final(design):
        result = simulate(design, config, layers=8, reference=reference, keep_maps=True)
        return pattern_errors(reference, 8, result.scans_nm[-1]), result

    plain, plain_run = final(constrained_design(weights, config.calibration))
    zero, zero_run = final(constrained_design(weights, config.calibration, roughness_weight=0.0, reference=reference))
    np.testing.assert_array_equal(zero_run.pulse_widths_us[-1], plain_run.pulse_widths_us[-1])
    rough, rough_run = final(constrained_design(weights, config.calibration, roughness_weight=3.0,
                                                reference=reference))
    assert all(s["solver_iterations"] > 0 for s in rough_run.solver[1:])
    assert rough["roughness_nm"] < 0.8 * plain["roughness_nm"]
    assert rough["total_error"] > plain["total_error"]
