"""The replay comparison (no DDS): per-layer differences, first diverging layer, verdict and exit code."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from silc_ros.cell.replay import compare_layers, max_abs_difference


@st.composite
def recordings(draw):
    layers = draw(st.integers(1, 12))
    first = draw(st.integers(0, 1))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    shape = (draw(st.integers(1, 5)), draw(st.integers(1, 5)))
    return {n: rng.normal(500, 100, shape).astype(np.float32) for n in range(first, first + layers)}


@settings(max_examples=80, deadline=None)
@given(recordings(), st.floats(0, 10))
def test_an_exact_replay_agrees_at_any_tolerance(recorded, tol):
    replayed = {n: a.copy() for n, a in recorded.items()}
    result = compare_layers(recorded, replayed, node="controller", job_id="j", tol=tol)
    assert result.ok and result.exit_code == 0 and result.first_diverging is None
    assert [c.layer for c in result.layers] == sorted(recorded) and all(c.max_abs_diff == 0 for c in result.layers)
    assert result.table().splitlines()[-1].startswith(f"OK: all {len(recorded)} pulse-width maps")


@settings(max_examples=80, deadline=None)
@given(recordings(), st.data(), st.floats(1e-6, 100), st.floats(0, 1e3))
def test_the_first_layer_changed_by_more_than_the_tolerance_is_the_first_diverging(recorded, data, change, tol):
    layers = sorted(recorded)
    changed = data.draw(st.sets(st.sampled_from(layers), min_size=1))
    replayed = {n: a.astype(np.float64) for n, a in recorded.items()}
    for n in changed:
        replayed[n].flat[data.draw(st.integers(0, replayed[n].size - 1))] += change
    result = compare_layers(recorded, replayed, node="printer", job_id="j", tol=tol)
    for c in result.layers:
        assert c.max_abs_diff == pytest.approx(change if c.layer in changed else 0.0, rel=1e-9, abs=1e-9)
    over = sorted(n for n in changed if change > tol * (1 + 1e-9) + 1e-9)
    under = [n for n in changed if change < tol * (1 - 1e-9) - 1e-9]
    if over:
        assert result.first_diverging == over[0] and result.exit_code == 1
        assert f"first diverging layer: {over[0]}" in result.table()
    elif len(under) == len(changed):
        assert result.ok


@settings(max_examples=40, deadline=None)
@given(recordings(), st.data())
def test_a_layer_not_replayed_diverges_and_extra_layers_are_listed(recorded, data):
    layers = sorted(recorded)
    missing = data.draw(st.sampled_from(layers))
    replayed = {n: a for n, a in recorded.items() if n != missing}
    replayed[layers[-1] + 1] = recorded[layers[-1]]
    result = compare_layers(recorded, replayed, node="controller", job_id="j", tol=1.0)
    assert result.first_diverging == missing and result.diverging == (missing,)
    row = next(c for c in result.layers if c.layer == missing)
    assert not row.replayed and math.isnan(row.max_abs_diff)
    assert result.extra_layers == (layers[-1] + 1,)
    assert "not replayed  MISSING" in result.table() and "1 more replayed layer(s) not in the bag" in result.table()


def test_shape_and_non_finite_differences_are_infinite():
    a = np.array([[1.0, np.nan], [np.inf, 2.0]])
    assert max_abs_difference(a, a.copy()) == 0.0
    assert max_abs_difference(a, np.array([[1.0, 0.0], [np.inf, 2.0]])) == math.inf
    assert max_abs_difference(a, np.array([[1.0, np.nan], [-np.inf, 2.0]])) == math.inf
    assert max_abs_difference(a, np.ones((2, 3))) == math.inf
    empty = compare_layers({}, {1: a}, node="controller", job_id="j")
    assert not empty.ok and empty.table().splitlines()[-1].startswith("FAIL: the bag records no")
    with pytest.raises(ValueError):
        compare_layers({1: a}, {1: a}, node="supervisor", job_id="j")
    with pytest.raises(ValueError):
        compare_layers({1: a}, {1: a}, node="printer", job_id="j", tol=-1)
