"""The build-domain convergence certificate (docs/build_to_build.md, eq. C1-C6) on the printer."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.fft

from silc_ros.analysis.rmc import IntervalKernel
from silc_ros.analysis.worst_vertex import worst_vertex
from silc_ros.laws.build_to_build_certificate import KernelInterval, certify_gain, worst_factor, zonotope_vertices
from silc_ros.laws.build_to_build_lpv import LpvBuildToBuildOptions
from silc_ros.laws.design import DesignOptions, build_design
from silc_ros.loop.campaign import CampaignLaw, run_campaign
from silc_ros.model.kernels import gaussian_kernel, kernel_transfer
from silc_ros.model.patterns import heightmap_reference, pattern_errors
from silc_ros.model.plant import PrinterConfig


def test_the_vertices_give_the_exact_worst_member():
    """(C3)-(C4): on a 3 x 3 kernel, the largest |1 - S P| over all 2^10 corners of the interval set (the gain
    error and every tap at a bound) equals the one over the zonotope's vertices at every bin, and random
    members inside the set stay below it."""
    import itertools

    rng = np.random.default_rng(0)
    h0, shape, eps, gain = gaussian_kernel(size=3), (8, 8), 0.3, 0.1
    certificate = certify_gain(h0, shape, KernelInterval(repetitive=gain, taps=eps, spreading=0.0, layer=0.0),
                               11.0, 1e-3, 0.1)
    bound = worst_factor(certificate.step, certificate.vertices, 1.0)

    def factor(g, signs):
        taps = h0 * (1 + g) + eps * h0 * np.reshape(signs, h0.shape)
        return np.abs(1.0 - certificate.step * kernel_transfer(taps, shape) / 1000.0)

    corners = np.max([factor(g, signs) for g in (-gain, gain)
                      for signs in itertools.product((-1.0, 1.0), repeat=h0.size)], axis=0)
    np.testing.assert_allclose(corners, bound, rtol=1e-12)
    inside = np.max([factor(rng.uniform(-gain, gain), rng.uniform(-1, 1, h0.size)) for _ in range(200)], axis=0)
    assert np.all(inside <= bound + 1e-12)
    transfer = kernel_transfer(h0, shape) / 1000.0
    ends = zonotope_vertices(transfer, gain * transfer[None])              # one generator: a segment's two ends
    np.testing.assert_allclose(np.sort(ends[:, 0, 0].real), [0.9 * transfer[0, 0].real, 1.1 * transfer[0, 0].real])


def _vertex_printer(n, eps, options):
    """A printer whose kernel is the vertex of the interval set ``h0 ± eps h0`` worst for the gain 1 (exact, by
    the zonotope's support function), and the certificate of a learner that knows that interval."""
    h0 = gaussian_kernel()
    certificate = certify_gain(h0, (n, n), options.kernel_interval(PrinterConfig(rows=n, cols=n, noise_variance=0.0,
                                                                                  spreading_per_nm=0.0),
                                                                    np.ones((1, n, n))),
                               options.roughness_weight, options.input_weight, options.margin)
    transfer = kernel_transfer(h0, (n, n)) / 1000.0
    vertex = worst_vertex(1.0 - certificate.step * transfer, certificate.step / 1000.0,
                          IntervalKernel(h0 - eps * h0, h0 + eps * h0), (n, n))
    config = PrinterConfig(rows=n, cols=n, spreading_per_nm=0.0, noise_variance=0.0, scan_noise_nm=0.0,
                           substrate_roughness_nm=0.0, repetitive_error=0.0, kernel_offset=vertex.offset)
    return config, certificate, vertex


def test_a_gain_the_certificate_rejects_makes_builds_worse_and_the_chosen_gain_does_not():
    """On the printer (its kernel a vertex of the interval set, κ = 0, no noise): the gain 1 at every frequency
    violates (C4) and the builds' total error rises build after build; the certified gain (C5) makes every build
    at least as good as the one before, and the error at the learned frequencies falls every build."""
    n, layers, builds, eps = 12, 6, 5, 0.3
    common = dict(roughness_weight=0.0, input_weight=1e-6, repetitive_bound=0.0, tap_bound=eps, spreading_nm=0.0,
                  symmetric=False)
    config, certificate, vertex = _vertex_printer(n, eps, LpvBuildToBuildOptions(**common))
    assert np.all(np.abs(vertex.offset) <= eps * gaussian_kernel() + 1e-12)       # the printer is in the set
    assert not certificate.certifies(1.0) and vertex.spectral_radius > 1.5         # (C4) rejects the gain 1
    assert certificate.certifies(certificate.gain) and certificate.worst_learned_factor <= 0.9
    assert 0.2 < certificate.learned_fraction < 0.9
    reference = heightmap_reference(1.0 + np.random.default_rng(7).uniform(0, 1, (n, n)), increment_nm=100.0,
                                    full_scale=2.0)
    design = build_design(DesignOptions(preset="test4"), reference=reference)
    learned = certificate.gain > 0
    figures = {}
    for step in ("unity", "certified"):
        campaign = run_campaign(design, config, layers, builds, reference, LpvBuildToBuildOptions(step=step, **common),
                                keep_maps=True)
        errors = [reference.total_nm(layers) - run.scans_nm[-1] for run in campaign.builds]
        spectra = [scipy.fft.rfft2(e) for e in errors]
        figures[step] = (np.array([pattern_errors(reference, layers, run.scans_nm[-1])["total_error"]
                                   for run in campaign.builds]),
                         np.array([np.sum(np.abs(s[learned]) ** 2) for s in spectra]))
    unity, certified = figures["unity"][0], figures["certified"][0]
    assert unity[0] == certified[0]                                              # build 1: the law alone
    assert np.all(np.diff(unity) > 0) and unity[-1] > 1.2 * unity[0], unity     # non-monotone: worse every build
    assert np.all(np.diff(certified) <= 1e-6 * certified[0]), certified
    assert certified[-1] < 0.95 * certified[0]
    assert np.all(np.diff(figures["certified"][1]) < 0), figures["certified"][1]


def test_the_learner_takes_its_gain_from_the_certificate():
    """The default learner's β is (C5) for its interval (C2); step="unity" is the gain 1 everywhere."""
    config = PrinterConfig(rows=16, cols=16)
    reference = heightmap_reference(np.ones((16, 16)), increment_nm=100.0)
    design = build_design(DesignOptions(preset="test4"), reference=reference)
    campaign = CampaignLaw(design, config, reference, 5)
    learner = campaign.learner
    interval = learner.options.kernel_interval(config, learner.share)
    assert interval.spreading == pytest.approx(np.expm1(2 * 0.004 * 5.0))
    assert interval.layer == pytest.approx(np.sqrt(0.2 / 5))                      # σ² Σ φ_l², φ = 1/5
    expected = certify_gain(config.kernel, config.shape, interval, learner.options.roughness_weight,
                            learner.options.input_weight, learner.options.margin)
    np.testing.assert_array_equal(learner.step_gain, expected.gain)
    assert 0 < expected.learned_fraction < 1
    unity = CampaignLaw(design, config, reference, 5, LpvBuildToBuildOptions(step="unity")).learner
    assert np.all(unity.step_gain == 1.0)


def test_certificate_options_refuse_bad_values():
    for bad in (dict(step="fast"), dict(margin=1.0), dict(margin=-0.1), dict(tap_bound=-1.0),
                dict(spreading_nm=float("nan")), dict(layer_sigmas=-1.0), dict(repetitive_bound=float("inf"))):
        with pytest.raises(ValueError):
            LpvBuildToBuildOptions(**bad)
    with pytest.raises(ValueError):
        KernelInterval(repetitive=-0.1, taps=0.0, spreading=0.0, layer=0.0)
