"""Build-to-build learning (docs/build_to_build.md): the h0 learner (B1-B8), the LPV learner (L1-L8), campaigns."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from silc_ros.analysis.build_to_build import build_operators, increment_ratios, lti_plant_transfer, predict_errors
from silc_ros.cli import sim
from silc_ros.laws.build_to_build import BuildToBuildLearner, BuildToBuildOptions
from silc_ros.laws.build_to_build_lpv import LpvBuildToBuildOptions
from silc_ros.laws.design import DesignOptions, build_design
from silc_ros.laws.presets import preset
from silc_ros.loop.campaign import CampaignLaw, run_campaign
from silc_ros.loop.simulator import simulate
from silc_ros.model.kernels import SpectralGrid, kernel_transfer
from silc_ros.model.patterns import heightmap_reference, pattern_reference
from silc_ros.model.plant import EjetPrinter, PrinterConfig
from silc_ros.model.references import flat_film

SHAPE = (16, 16)
LTI = {"spreading_per_nm": 0.0, "noise_variance": 0.0, "substrate_roughness_nm": 0.0, "scan_noise_nm": 0.0}


def smooth_reference(shape=SHAPE):
    """A repeatable pattern that excites DC and a few low bins, never near a bound."""
    x = np.arange(shape[1])
    y = np.arange(shape[0])
    height = 0.75 + 0.25 * np.cos(2 * np.pi * x / shape[1])[None, :] + 0.1 * np.sin(4 * np.pi * y / shape[0])[:, None]
    return heightmap_reference(height, 150.0)


def error_spectra(campaign, reference):
    grid = SpectralGrid(reference.shape)
    return np.array([[grid.forward(reference.total_nm(layer) - np.asarray(scan, float))
                      for layer, scan in enumerate(run.scans_nm, start=1)] for run in campaign.builds])


def lti_case(gain, repetitive_error, builds, layers=10):
    config = PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], repetitive_error=repetitive_error, **LTI)
    reference = smooth_reference()
    options = BuildToBuildOptions(gain=gain)
    design = preset("test4")
    campaign = run_campaign(design, config, layers, builds, reference, options, keep_maps=True)
    transfer = kernel_transfer(config.kernel, SHAPE)
    operators = build_operators(design.build_law(transfer), transfer, lti_plant_transfer(config), layers, options)
    return campaign, error_spectra(campaign, reference), operators


BINS = [(0, 0), (0, 1), (2, 0)]


def test_build_factor_predicted_and_measured_on_an_lti_plant():
    """(B7)-(B8): the per-frequency error increments shrink by the predicted ratios, to 3 digits."""
    campaign, measured, operators = lti_case(gain=1.0, repetitive_error=0.3, builds=5)
    predicted = predict_errors(operators, measured[0], 5)
    assert np.abs(predicted - measured).max() < 1e-4 * np.abs(measured).max()
    ratios_measured, ratios_predicted = increment_ratios(measured), increment_ratios(predicted)
    for row, col in BINS:
        assert 0.05 < ratios_predicted[-1, row, col] < 1 and 0.05 < operators.factor[row, col] < 1
        np.testing.assert_allclose(ratios_measured[:, row, col], ratios_predicted[:, row, col], rtol=5e-4)
    # on the exact model the factor is 1 - γ: one build suffices at γ = 1
    exact = build_operators(preset("test4").build_law(kernel_transfer(PrinterConfig().kernel, SHAPE)),
                            kernel_transfer(PrinterConfig().kernel, SHAPE),
                            kernel_transfer(PrinterConfig().kernel, SHAPE), 10, BuildToBuildOptions(gain=1.0))
    assert exact.factor.max() < 1e-9


def test_a_design_predicted_to_diverge_diverges():
    campaign, measured, operators = lti_case(gain=2.5, repetitive_error=0.0, builds=5)
    assert not operators.converges()
    np.testing.assert_allclose(operators.factor[0, 0], 1.5, rtol=1e-9)
    ratios = increment_ratios(measured)
    np.testing.assert_allclose(ratios[:2, 0, 0], operators.factor[0, 0], rtol=5e-4)
    mean_total = campaign.mean_over_layers("total_error")
    assert np.all(np.diff(mean_total[1:]) > 0) and mean_total[-1] > 3 * mean_total[0]


def test_mean_total_error_decreases_monotonically_over_builds():
    """Default 1/k gain, LTI plant with the repetitive error and a fresh substrate every build.

    Tolerance: a build may exceed the previous one by at most 10 % of build 1's mean total error
    (the floor of the non-repeatable substrate); the last build is at most a third of the first.
    """
    config = PrinterConfig(rows=32, cols=32, spreading_per_nm=0.0, noise_variance=0.0)
    campaign = run_campaign(preset("test4"), config, 25, 5, flat_film((32, 32)), BuildToBuildOptions())
    mean_total = campaign.mean_over_layers("total_error")
    assert np.all(np.diff(mean_total) <= 0.1 * mean_total[0]), mean_total
    assert mean_total[-1] < mean_total[0] / 3


def _noise_campaign(design, options, memory):
    """Default printer, flat film, 6 builds: the step of the learner's ``memory`` after every build, the
    figures averaged over the layers of builds 2-6, with learning and without (the same builds' noise)."""
    config = PrinterConfig(rows=32, cols=32)
    reference = flat_film((32, 32))
    campaign = CampaignLaw(design, config, reference, 25, options)
    steps, learned, baseline = [], [], []
    previous = getattr(campaign.learner, memory).copy()
    for build in range(6):
        build_config = config.with_(build=build)
        learned.append(simulate(campaign, build_config, 25, reference=reference,
                                first_pulse_width_us=campaign.first_pulse_width_us(build_config, reference)))
        baseline.append(simulate(design, build_config, 25, reference=reference))
        steps.append(np.linalg.norm(getattr(campaign.learner, memory) - previous))
        previous = getattr(campaign.learner, memory).copy()
    figures = {name: (np.mean([run.series(name).mean() for run in learned[1:]]),
                      np.mean([run.series(name).mean() for run in baseline[1:]]))
               for name in ("total_error", "roughness_nm")}
    return steps, figures


def test_learner_does_not_chase_the_non_repeatable_noise():
    """h0 learner: the corrections converge (1/k steps), the figures stay within 5 % of the baseline's."""
    steps, figures = _noise_campaign(preset("test4"), BuildToBuildOptions(), "next_correction")
    assert steps[-1] < steps[1] < steps[0] and steps[-1] < 0.35 * steps[0], steps      # a floor, not oscillation
    for name, (with_learning, without) in figures.items():
        assert with_learning <= 1.05 * without, (name, with_learning, without)


def test_lpv_learner_does_not_chase_the_non_repeatable_noise():
    """LPV learner: after the first feed-forward (step 1) the steps shrink to a floor; figures within 5 %."""
    design = build_design(DesignOptions(preset="test4", algorithm="silc_mpc_constrained"),
                          reference=flat_film((32, 32)))
    steps, figures = _noise_campaign(design, LpvBuildToBuildOptions(), "next_feed_forward")
    assert steps[-1] < 0.5 * steps[1] and max(steps[2:]) < steps[1], steps
    for name, (with_learning, without) in figures.items():
        assert with_learning <= 1.05 * without, (name, with_learning, without)


@pytest.mark.parametrize("options", [LpvBuildToBuildOptions(), BuildToBuildOptions()], ids=["lpv", "h0"])
def test_first_build_is_simulate_bit_for_bit(options):
    reference = pattern_reference("pad", SHAPE)
    design = build_design(DesignOptions(preset="test4"), reference=reference)
    config = PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], seed=3)
    campaign = run_campaign(design, config, 6, 2, reference, options, keep_maps=True)
    plain = simulate(design, config, 6, reference=reference, keep_maps=True)
    first = campaign.builds[0]
    for a, b in zip(first.pulse_widths_us + first.scans_nm, plain.pulse_widths_us + plain.scans_nm):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(campaign.builds[1].pulse_widths_us[0], plain.pulse_widths_us[0])


def test_build_index_keys_the_randomness():
    base = PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], seed=4)
    lone = EjetPrinter(base)
    for layer, stream in ((0, 0), (7, 1), (25, 2)):      # build 0: the key of a lone job, unchanged
        assert lone._rng(layer, stream).random() == np.random.default_rng([4, layer, stream]).random()
    np.testing.assert_array_equal(lone.substrate_nm, EjetPrinter(base.with_(build=0)).substrate_nm)
    assert not np.array_equal(lone.substrate_nm, EjetPrinter(base.with_(build=1)).substrate_nm)
    assert base.with_(build=2).as_dict()["build"] == 2
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="build"):
            PrinterConfig(build=bad)


def _learner(layers=4, options=None):
    transfer = kernel_transfer(PrinterConfig().kernel, (8, 8))
    return BuildToBuildLearner(preset("test4").build_law(transfer), transfer, (8, 8), layers, options)


def _drive(learner, rng, builds, stop_at=None, state_out=None):
    """Feed random proposals and errors; return every applied input. Optionally checkpoint at (build, layer)."""
    lower, upper = np.zeros((8, 8)), np.full((8, 8), 2.0)
    grid = SpectralGrid((8, 8))
    applied = []
    for build in range(builds):
        learner.begin_build()
        for layer in range(learner.layer + 1, learner.layers + 1):
            if stop_at == (build, layer) and state_out is not None:
                state_out.update(learner.state())
                return applied
            applied.append(learner.corrected_input(layer, rng.uniform(-0.5, 2.5, (8, 8)), (lower, upper)))
            learner.record(layer, grid.forward(rng.normal(0, 50, (8, 8))))
    return applied


def test_state_restores_bit_for_bit_and_does_not_grow(tmp_path):
    uninterrupted = _drive(_learner(), np.random.default_rng(1), builds=4)
    first, state = _learner(), {}
    rng = np.random.default_rng(1)
    head = _drive(first, rng, builds=4, stop_at=(2, 3), state_out=state)
    np.savez(tmp_path / "b2b.npz", **state)
    resumed = _learner()
    with np.load(tmp_path / "b2b.npz", allow_pickle=False) as stored:
        resumed.restore(dict(stored))
    tail = []
    lower, upper = np.zeros((8, 8)), np.full((8, 8), 2.0)
    grid = SpectralGrid((8, 8))
    for build in range(2, 4):
        if build > 2:
            resumed.begin_build()
        for layer in range(resumed.layer + 1, resumed.layers + 1):
            tail.append(resumed.corrected_input(layer, rng.uniform(-0.5, 2.5, (8, 8)), (lower, upper)))
            resumed.record(layer, grid.forward(rng.normal(0, 50, (8, 8))))
    for a, b in zip(uninterrupted, head + tail):
        np.testing.assert_array_equal(a, b)
    assert len(head + tail) == len(uninterrupted)
    sizes = {k: v.nbytes for k, v in state.items()}
    assert sizes == {k: v.nbytes for k, v in resumed.state().items()}     # after 2 or 4 builds: the same
    with pytest.raises(ValueError, match="shape"):
        _learner(layers=5).restore(state)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), keep_out=st.floats(0, 0.5), weight=st.floats(1e-4, 10))
def test_corrected_input_is_always_feasible(seed, keep_out, weight):
    rng = np.random.default_rng(seed)
    learner = _learner(layers=3, options=BuildToBuildOptions(input_weight=weight))
    upper = np.where(rng.random((8, 8)) < keep_out, 0.0, 2.0)
    lower = np.zeros((8, 8))
    grid = SpectralGrid((8, 8))
    for _ in range(3):
        learner.begin_build()
        for layer in range(1, 4):
            proposal = rng.normal(1.0, 2.0, (8, 8))
            applied = learner.corrected_input(layer, proposal, (lower, upper))
            assert np.all(applied >= lower) and np.all(applied <= upper)
            np.testing.assert_array_equal(learner.pending, applied - np.clip(proposal, lower, upper))
            learner.record(layer, grid.forward(rng.normal(0, 100, (8, 8))))
    assert np.any(learner.next_correction != 0)


def test_options_refuse_bad_values():
    for kwargs in ({"input_weight": 0}, {"gain": -1}, {"layer_weights": (0, 0)}, {"layer_weights": (1, np.nan)}):
        with pytest.raises(ValueError):
            BuildToBuildOptions(**kwargs)
    with pytest.raises(ValueError, match="layer weights"):
        _learner(layers=4, options=BuildToBuildOptions(layer_weights=(1, 1)))
    with pytest.raises(ValueError, match="expected layer"):
        _learner().record(2, np.zeros((8, 5), complex))


def test_silc_sim_builds(tmp_path, capsys):
    out = tmp_path / "campaign.json"
    assert sim.main(["--test", "4", "--builds", "2", "--grid", "16x16", "--layers", "4", "--quiet",
                     "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    (campaigns,) = payload["campaigns"].values()
    builds = campaigns[0]["builds"]
    assert [b["config"]["printer"].get("build", 0) for b in builds] == [0, 1] and len(builds[1]["layers"]) == 4
    assert campaigns[0]["config"]["design"]["build_to_build"]["model"] == "lpv"
    assert "build 2" in capsys.readouterr().out
    assert sim.main(["--test", "4", "--builds", "2", "--grid", "16x16", "--layers", "3", "--quiet", "--b2b-model",
                     "h0", "--b2b-input-weight", "0.1", "--json", str(out)]) == 0
    (campaigns,) = json.loads(out.read_text())["campaigns"].values()
    assert campaigns[0]["config"]["design"]["build_to_build"]["input_weight"] == 0.1
    for argv, message in ((["--builds", "0"], "--builds must be at least 1"),
                          (["--builds", "2", "--b2b-model", "h0", "--b2b-gain", "-1"], "gain must be > 0"),
                          (["--builds", "2", "--b2b-gain", "1.5"], "gain of the LPV learner must be in (0, 1]"),
                          (["--builds", "2", "--b2b-input-weight", "0"], "input weight must be > 0"),
                          (["--builds", "2", "--b2b-roughness-weight", "-1"], "roughness weight must be >= 0"),
                          (["--builds", "2", "--b2b-iterations", "0"], "iterations must be an integer >= 1"),
                          (["--builds", "2", "--b2b-model", "h0", "--b2b-roughness-weight", "3"],
                           "--b2b-roughness-weight needs --b2b-model lpv")):
        assert sim.main(argv) == 2
        assert message in capsys.readouterr().err
