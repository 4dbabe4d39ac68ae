"""The LPV build-to-build learner (docs/build_to_build.md, eq. L1-L8): solver, model, campaigns, state."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from silc_ros.laws.build_to_build_lpv import (
    DropletKernels,
    LpvBuildToBuildLearner,
    LpvBuildToBuildOptions,
    invariant_axes,
    solve_feed_forward,
    symmetrize,
)
from silc_ros.laws.design import DesignOptions, build_design
from silc_ros.laws.presets import preset
from silc_ros.loop.campaign import CampaignLaw, run_campaign
from silc_ros.loop.simulator import simulate
from silc_ros.model.kernels import SpectralGrid, kernel_transfer
from silc_ros.model.patterns import pattern_reference, square_pad, staircase, with_keep_out
from silc_ros.model.plant import EjetPrinter, PrinterConfig
from silc_ros.model.references import flat_film


def _pad_problem(n=10, seed=0):
    """A small pad, kernels of a printed-looking topography (steps at the edge), a nontrivial box."""
    rng = np.random.default_rng(seed)
    config = PrinterConfig(rows=n, cols=n)
    reference = square_pad((n, n), margin_px=n // 4)
    model = DropletKernels(config)
    topography = 900.0 * reference.film_mask + rng.normal(0, 20, (n, n))
    kernels = 1.1 * model.at(topography) / 1000.0
    target = reference.total_nm(6) / 1000.0
    base = rng.normal(0, 0.02, (n, n))
    upper = np.where(reference.film_mask, 6.5, 3.0)
    upper[0, 0] = 0.2
    return model, kernels, base, target, reference.film_mask, upper, rng.uniform(0, 3, (n, n))


def _dense(model, kernels, n):
    columns = []
    for i in range(n * n):
        unit = np.zeros(n * n)
        unit[i] = 1.0
        columns.append(model.forward(kernels, unit.reshape(n, n)).ravel())
    return np.stack(columns, axis=1)


def test_feed_forward_solve_equals_the_lifted_bounded_least_squares():
    """(L5) run to convergence is the minimiser of (L4): ``scipy.optimize.lsq_linear`` on the stacked problem."""
    n = 10
    model, kernels, base, target, film, upper, start = _pad_problem(n)
    options = LpvBuildToBuildOptions(roughness_weight=5.0, input_weight=1e-3)
    solution = solve_feed_forward(model, kernels, base, target, film, start, upper, options, iterations=6000)
    a = _dense(model, kernels, n)
    mask = film.ravel()
    centre = np.eye(n * n)[mask] - np.ones((mask.sum(), 1)) @ np.eye(n * n)[mask].mean(axis=0, keepdims=True)
    lam, mu = options.roughness_weight, options.input_weight
    stacked = np.vstack([a, np.sqrt(lam) * centre @ a, np.sqrt(mu) * np.eye(n * n)])
    rhs = (target - base).ravel()
    stacked_rhs = np.concatenate([rhs, np.sqrt(lam) * centre @ rhs, np.sqrt(mu) * start.ravel()])
    exact = scipy.optimize.lsq_linear(stacked, stacked_rhs, bounds=(0.0, upper.ravel()), method="bvls",
                                      tol=1e-14).x
    np.testing.assert_allclose(solution.total_input_um.ravel(), exact, atol=1e-6 * np.abs(exact).max())
    assert solution.residual < 1e-9
    assert np.isclose(solution.cost, 0.5 * np.sum((stacked @ exact - stacked_rhs) ** 2), rtol=1e-10)
    active = (exact < 1e-9) | (exact > upper.ravel() - 1e-9)
    assert 0 < active.sum() < n * n, "the box should bind somewhere, not everywhere"
    unbounded = np.linalg.lstsq(stacked, stacked_rhs, rcond=None)[0]
    assert np.abs(unbounded - exact).max() > 1e-2          # the bounds matter here
    few = solve_feed_forward(model, kernels, base, target, film, start, upper, options, iterations=40)
    assert solution.cost <= few.cost < solve_feed_forward(model, kernels, base, target, film, start, upper,
                                                          options, iterations=1).cost


def test_the_model_is_the_printers_structure_with_the_nominal_kernel():
    """``DropletKernels`` prints what a noiseless printer without model error prints, and has an exact adjoint."""
    config = PrinterConfig(rows=12, cols=12, noise_variance=0.0, repetitive_error=0.0, substrate_roughness_nm=7.0)
    printer = EjetPrinter(config)
    rng = np.random.default_rng(4)
    printer.topography_nm = printer.topography_nm + 400.0 * (rng.random((12, 12)) > 0.5)
    model = DropletKernels(config.with_(noise_variance=0.2, repetitive_error=0.3, kernel_offset=np.full((5, 5), 1.0)))
    inputs = rng.uniform(0, 2, (12, 12))
    increment, _ = printer.deposit(inputs, 1)
    kernels = model.at(printer.topography_nm)
    np.testing.assert_allclose(model.forward(kernels, inputs), increment, rtol=1e-12, atol=1e-9)
    y = rng.normal(size=(12, 12))
    assert np.isclose(np.sum(model.forward(kernels, inputs) * y), np.sum(inputs * model.adjoint(kernels, y)),
                      rtol=1e-12)


def test_on_an_exactly_modelled_plant_build_2_prints_the_prediction():
    """κ = 0 and only a repetitive gain error: (L3) identifies the gain, (L2) is exact, (L7) adds nothing."""
    shape = (16, 16)
    config = PrinterConfig(rows=16, cols=16, spreading_per_nm=0.0, noise_variance=0.0, scan_noise_nm=0.0,
                           substrate_roughness_nm=0.0, repetitive_error=0.1)
    reference = pattern_reference("staircase", shape)
    design = build_design(DesignOptions(preset="test4"), reference=reference)
    campaign = CampaignLaw(design, config, reference, 8)
    runs = []
    for build in range(2):
        build_config = config.with_(build=build)
        runs.append(simulate(campaign, build_config, 8, reference=reference, keep_maps=True,
                             first_pulse_width_us=campaign.first_pulse_width_us(build_config, reference)))
        if build == 0:
            learner = campaign.learner
            assert learner.gain_correction == pytest.approx(0.1, rel=1e-5)
            assert np.abs(learner.residual).max() < 1e-3 * reference.total_nm(8).max()
            predicted, feed_forward = learner.next_predicted_final.copy(), learner.next_feed_forward.copy()
    applied = np.array([config.calibration.input_um(p) for p in runs[1].pulse_widths_us])
    np.testing.assert_allclose(applied, learner.share * feed_forward, atol=1e-5)     # w = 0: no deviation
    np.testing.assert_allclose(runs[1].scans_nm[-1], predicted, atol=1e-3)
    def cost(scan):          # (L4) without the input term, µm
        error = (reference.total_nm(8) - np.asarray(scan, float)) / 1000.0
        return 0.5 * np.sum(error ** 2) + 0.5 * learner.options.roughness_weight * np.sum(
            (error - error.mean()) ** 2)
    assert cost(runs[1].scans_nm[-1]) < 0.5 * cost(runs[0].scans_nm[-1])


def test_mean_total_error_decreases_over_builds_on_an_lti_plant():
    """The default (LPV) learner, LTI plant with the repetitive error and a fresh substrate every build.

    Tolerance as for the h0 learner: a build may exceed the previous one by at most 10 % of build 1's mean
    total error; the last build is at most a third of the first.
    """
    config = PrinterConfig(rows=32, cols=32, spreading_per_nm=0.0, noise_variance=0.0)
    mean_total = run_campaign(preset("test4"), config, 25, 5, flat_film((32, 32))).mean_over_layers("total_error")
    assert np.all(np.diff(mean_total) <= 0.1 * mean_total[0]), mean_total
    assert mean_total[-1] < mean_total[0] / 3


def _lpv_learner(layers=4, keep_out=None, options=None):
    shape = (8, 8)
    reference = square_pad(shape, margin_px=2)
    if keep_out is not None:
        reference = with_keep_out(reference, keep_out & ~reference.film_mask)
    config = PrinterConfig(rows=8, cols=8)
    law = preset("test4").build_law(kernel_transfer(config.kernel, shape))
    upper = reference.input_upper_bound_um(2.0) if keep_out is not None else np.full(shape, 2.0)
    return LpvBuildToBuildLearner(law, config, reference, layers, (np.zeros(shape), upper), options), upper


def _drive_lpv(learner, rng, builds, stop_at=None, state_out=None, resume=False):
    """Feed random scans and inputs; return every input map. Optionally checkpoint at (build, layer)."""
    grid = SpectralGrid((8, 8))
    out = []
    for build in range(builds):
        if not (resume and build == 0):
            out.append(learner.first_input(rng.uniform(0, 2, (8, 8))))
        for layer in range(learner.layer + 1, learner.layers + 1):
            if stop_at == (build, layer) and state_out is not None:
                state_out.update(learner.state())
                return out
            spectra = grid.forward(np.stack([rng.uniform(0, 2, (8, 8)), rng.normal(0, 60, (8, 8)),
                                             rng.normal(0, 30, (8, 8)), np.full((8, 8), 150.0)]))
            out.append(learner.next_input(grid, *spectra))
    return out


def test_lpv_state_restores_bit_for_bit_and_does_not_grow(tmp_path):
    uninterrupted = _drive_lpv(_lpv_learner()[0], np.random.default_rng(1), builds=4)
    first, state = _lpv_learner()[0], {}
    rng = np.random.default_rng(1)
    head = _drive_lpv(first, rng, builds=4, stop_at=(2, 3), state_out=state)
    np.savez(tmp_path / "b2b.npz", **state)
    resumed = _lpv_learner()[0]
    with np.load(tmp_path / "b2b.npz", allow_pickle=False) as stored:
        resumed.restore(dict(stored))
    tail = _drive_lpv(resumed, rng, builds=2, resume=True)
    assert len(head + tail) == len(uninterrupted)
    for a, b in zip(uninterrupted, head + tail):
        np.testing.assert_array_equal(a, b)
    after_four = _lpv_learner()[0]
    _drive_lpv(after_four, np.random.default_rng(2), builds=4)
    assert {k: v.nbytes for k, v in state.items()} == {k: v.nbytes for k, v in after_four.state().items()}
    with pytest.raises(ValueError, match="shape"):
        _lpv_learner(layers=5)[0].restore({**state, "b2b_combined_kernels": np.zeros((3, 8, 8))})


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), keep_out=st.floats(0, 0.6), weight=st.floats(0, 50))
def test_lpv_input_is_always_feasible(seed, keep_out, weight):
    rng = np.random.default_rng(seed)
    mask = rng.random((8, 8)) < keep_out
    learner, upper = _lpv_learner(layers=3, keep_out=mask, options=LpvBuildToBuildOptions(roughness_weight=weight))
    for applied in _drive_lpv(learner, rng, builds=3):
        assert np.all(applied >= 0) and np.all(applied <= upper)
    assert learner.builds_done == 3 and np.all(learner.next_feed_forward <= learner.total_upper_um)


def test_lpv_options_refuse_bad_values():
    for kwargs in ({"roughness_weight": -1}, {"input_weight": 0}, {"gain": 0}, {"gain": 1.5}, {"iterations": 0},
                   {"iterations": 2.5}, {"roughness_weight": np.nan}, {"kernels": "h0"}, {"symmetric": "yes"}):
        with pytest.raises(ValueError):
            LpvBuildToBuildOptions(**kwargs)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 7), cols=st.integers(1, 7),
       axes=st.sampled_from([(), (-2,), (-1,), (-2, -1)]))
def test_symmetrize_is_the_average_over_the_invariant_translations(seed, rows, cols, axes):
    """(L9): invariant along the axes, idempotent (to rounding), the same mean, an invariant map unchanged."""
    x = np.random.default_rng(seed).normal(size=(2, rows, cols))
    y = symmetrize(x, axes)
    assert set(invariant_axes(y)) >= set(axes)
    np.testing.assert_allclose(symmetrize(y, axes), y, rtol=0, atol=1e-15)
    np.testing.assert_allclose(y.mean(axis=(-2, -1)), x.mean(axis=(-2, -1)), rtol=0, atol=1e-12)
    invariant = np.broadcast_to(x[..., :1, :1], x.shape)
    np.testing.assert_allclose(symmetrize(invariant, (-2, -1)), invariant, rtol=0, atol=1e-15)


def test_the_learner_finds_the_parts_translations():
    """A flat film is invariant under every translation, a staircase along its steps, a pad under none."""
    def axes(reference):
        config = PrinterConfig(rows=24, cols=24)
        return CampaignLaw(preset("test4"), config, reference, 6).learner.symmetric_axes
    assert axes(flat_film((24, 24))) == (-2, -1)
    assert len(axes(staircase((24, 24)))) == 1
    assert axes(square_pad((24, 24))) == ()
    off = CampaignLaw(preset("test4"), PrinterConfig(rows=24, cols=24), flat_film((24, 24)), 6,
                      LpvBuildToBuildOptions(symmetric=False))
    assert off.learner.symmetric_axes == ()


def test_a_flat_film_is_not_made_rougher_by_learning():
    """Paired builds (the same printer noise with and without the learner): on a flat film (L9) leaves the
    learner only the film's mean to learn, so every build's film roughness equals the law alone's to
    1e-3 nm; without (L9) the feed-forward carries build 1's substrate and every build is rougher."""
    config, layers, builds = PrinterConfig(rows=32, cols=32, seed=3), 12, 4
    reference = flat_film((32, 32))
    design = build_design(DesignOptions(preset="test4", algorithm="silc_mpc_constrained"), reference=reference)
    alone = [simulate(design, config.with_(build=b), layers, reference=reference).metrics[-1].roughness_nm
             for b in range(builds)]
    learned = run_campaign(design, config, layers, builds, reference)
    unsym = run_campaign(design, config, layers, builds, reference, LpvBuildToBuildOptions(symmetric=False))
    rough = [run.metrics[-1].roughness_nm for run in learned.builds]
    rough_unsym = [run.metrics[-1].roughness_nm for run in unsym.builds]
    assert rough[0] == alone[0] and rough_unsym[0] == alone[0]        # build 1 is the law alone
    np.testing.assert_allclose(rough[1:], alone[1:], rtol=0, atol=1e-3)
    assert all(u > a + 2e-3 for u, a in zip(rough_unsym[1:], alone[1:])), (rough_unsym, alone)
