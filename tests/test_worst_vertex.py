"""The exact worst spatially invariant member of the interval plant (silc_ros.analysis.worst_vertex)."""
import itertools

import numpy as np
import pytest

from silc_ros.analysis.rmc import IntervalKernel, design_rmc
from silc_ros.analysis.worst_vertex import (
    bin_phases,
    iteration_map_moduli,
    spectral_radius,
    worst_bin_moduli,
    worst_vertex,
)
from silc_ros.laws.presets import no_silc_design
from silc_ros.model.kernels import gaussian_kernel, kernel_transfer


def _all_vertex_moduli(analysis, interval, shape):
    """|T(k)| for every one of the 2^K vertices (brute force)."""
    radius = interval.radius
    return np.array([iteration_map_moduli(analysis.closed_loop, analysis.error_filter,
                                          np.reshape(signs, radius.shape) * radius, shape)
                     for signs in itertools.product((-1.0, 1.0), repeat=radius.size)])


@pytest.mark.parametrize("skew, design", [(0.0, (1e-4, 1e-2)), (0.35, (1e-3, 1e-3)), (0.6, (1e-2, 1e-1))])
def test_worst_vertex_equals_brute_force_enumeration(skew, design):
    kernel = gaussian_kernel(3, 0.8, 0.6, 1.0, skew=skew)          # complex H when skewed
    shape = (6, 8)
    interval = IntervalKernel.from_sigma(kernel, 0.04, 1.0)
    analysis = design_rmc(no_silc_design(1.0, *design), interval, shape)
    every = _all_vertex_moduli(analysis, interval, shape)
    moduli, _ = worst_bin_moduli(analysis.closed_loop, analysis.error_filter, interval.radius, shape)
    # per bin, the zonotope support-function search finds the largest |T| over all 512 vertices
    np.testing.assert_allclose(moduli, every.max(axis=0), rtol=1e-12)
    vertex = worst_vertex(analysis.closed_loop, analysis.error_filter, interval, shape)
    assert vertex.spectral_radius == pytest.approx(every.max(), rel=1e-12)
    assert vertex.spectral_radius >= vertex.nominal_radius
    np.testing.assert_allclose(np.abs(vertex.offset), interval.radius)
    np.testing.assert_allclose(vertex.kernel, interval.centre + vertex.offset)


def test_interior_points_never_beat_the_worst_vertex():
    kernel = gaussian_kernel(3, 0.8, 0.6, 1.0, skew=0.2)
    shape = (8, 8)
    interval = IntervalKernel.from_sigma(kernel, 0.05, 1.0)
    analysis = design_rmc(no_silc_design(1.0, 1e-3, 1e-2), interval, shape)
    vertex = worst_vertex(analysis.closed_loop, analysis.error_filter, interval, shape)
    rng = np.random.default_rng(3)
    for _ in range(200):
        offset = interval.radius * rng.uniform(-1, 1, kernel.shape)
        assert spectral_radius(analysis.closed_loop, analysis.error_filter, offset, shape) \
            <= vertex.spectral_radius + 1e-12


def test_bin_phases_reproduce_the_kernel_transfer():
    kernel = gaussian_kernel(5, 0.9, 0.7, 150.0, skew=0.3)
    shape = (12, 10)
    phases = bin_phases(kernel.shape, shape)
    transfer = np.sum(kernel.reshape(-1, 1, 1) * np.exp(-1j * phases), axis=0)
    np.testing.assert_allclose(transfer, kernel_transfer(kernel, shape), atol=1e-10)


def test_zero_radius_gives_the_nominal_loop():
    kernel = gaussian_kernel()
    interval = IntervalKernel.from_sigma(kernel, 0.0, 1.0)
    analysis = design_rmc(no_silc_design(1.0, 1e-3, 1e-2), interval, (20, 20))
    vertex = worst_vertex(analysis.closed_loop, analysis.error_filter, interval, (20, 20))
    assert vertex.spectral_radius == pytest.approx(np.abs(analysis.closed_loop).max())
    assert not np.any(vertex.offset)


def test_theorem_1_designs_have_no_divergent_vertex_and_the_far_design_has_one():
    kernel = gaussian_kernel()
    shape = (40, 40)
    interval = IntervalKernel.from_sigma(kernel, 1.0, 3.0)
    for s, r in ((1e-2, 1e-3), (3e-3, 1e-3)):
        analysis = design_rmc(no_silc_design(1.0, s, r), interval, shape)
        assert analysis.rmc
        assert worst_vertex(analysis.closed_loop, analysis.error_filter, interval, shape).spectral_radius < 1
    far = design_rmc(no_silc_design(1.0, 1e-4, 1e-2), interval, shape)
    assert not far.rmc
    assert worst_vertex(far.closed_loop, far.error_filter, interval, shape).spectral_radius > 1.05
