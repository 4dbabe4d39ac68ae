"""A job's reference: built from a pattern spec as silc-sim builds it, stored as planes and read back exactly."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cell_bags import assert_same_reference
from silc_ros.cli.sim import build_parser, reference_from_args
from silc_ros.laws.design import DesignOptions, build_design
from silc_ros.model.calibration import PulseCalibration
from silc_ros.model.patterns import (
    ScheduledReference,
    job_reference,
    load_reference_and_weights,
    pattern_reference,
    reference_from_planes,
    reference_planes,
    save_reference,
    square_pad,
    stopping_staircase,
    with_keep_out,
)
from silc_ros.model.references import flat_film


@st.composite
def references(draw):
    rows, cols = draw(st.integers(4, 12)), draw(st.integers(4, 12))
    kind = draw(st.sampled_from(["flat", "pad", "ring", "staircase", "stopping_staircase", "random"]))
    increment = draw(st.floats(1.0, 500.0))
    if kind == "random":
        seed = draw(st.integers(0, 2**16))
        height = np.random.default_rng(seed).uniform(0, increment, (rows, cols))
        height[0, 0] = increment
        ref = pattern_reference("flat", (rows, cols), increment)
        ref = type(ref)(height, height > 0, name="random")
    elif kind == "pad":
        ref = square_pad((rows, cols), margin_px=1, increment_nm=increment)
    elif kind == "stopping_staircase":
        ref = stopping_staircase((rows, cols), steps=min(4, cols), layers_per_step=draw(st.integers(1, 6)),
                                 increment_nm=increment)
    else:
        ref = pattern_reference(kind, (rows, cols), increment)
    if draw(st.booleans()):
        mask = np.zeros((rows, cols), bool)
        mask[draw(st.integers(0, rows - 1)), draw(st.integers(0, cols - 1))] = True
        ref = with_keep_out(ref, mask) if not mask.all() and (ref.film_mask & ~mask).any() else ref
    return ref


@settings(max_examples=60, deadline=None)
@given(references(), st.booleans())
def test_planes_rebuild_the_reference_exactly(reference, weighted):
    weight = np.linspace(0, 1, reference.increment_nm.size).reshape(reference.shape) if weighted else None
    names, planes = reference_planes(reference, weight)
    assert planes.dtype == np.float64 and planes.shape == (len(names),) + reference.shape
    rebuilt, rebuilt_weight = reference_from_planes(names, planes, "x")
    assert_same_reference(reference, rebuilt)
    if weighted:
        np.testing.assert_array_equal(rebuilt_weight, weight)
    else:
        assert rebuilt_weight is None


def test_saved_reference_is_read_back_and_usable_as_a_pattern(tmp_path):
    ref = stopping_staircase((8, 12), steps=4, layers_per_step=2)
    weight = np.where(ref.film_mask, 1.0, 0.25)
    path = save_reference(tmp_path / "cell" / "reference.npz", ref, weight)
    loaded, loaded_weight = load_reference_and_weights(path)
    assert isinstance(loaded, ScheduledReference) and loaded.name == ref.name
    assert_same_reference(ref, loaded)
    np.testing.assert_array_equal(loaded_weight, weight)
    assert_same_reference(ref, job_reference(str(path), (8, 12)))
    with pytest.raises(ValueError, match="is 8x12, the grid is 8x10"):
        job_reference(str(path), (8, 10))
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="cannot read reference"):
        job_reference(str(tmp_path / "bad.npz"), (8, 12))


@pytest.mark.parametrize("pattern", ["flat", "pad", "ring", "staircase", "stopping_staircase", "stopping-staircase"])
def test_job_reference_is_what_silc_sim_builds(pattern, tmp_path):
    mask = np.zeros((20, 24))
    mask[2:4, 2:5] = 1
    np.save(tmp_path / "mask.npy", mask)
    for keep_out in (None, str(tmp_path / "mask.npy")):
        argv = ["--pattern", pattern, "--grid", "20x24"] + (["--keep-out", keep_out] if keep_out else [])
        args = build_parser().parse_args(argv)
        assert_same_reference(reference_from_args(args, (20, 24)), job_reference(pattern, (20, 24), 150.0, keep_out))
    # a mask of another size than the grid is resampled to it, as a heightmap is (nearest neighbour)
    resampled = job_reference(pattern, (10, 12), 150.0, str(tmp_path / "mask.npy")).keep_out_mask
    np.testing.assert_array_equal(resampled, mask[::2, ::2] > 0)


def test_a_flat_pattern_designs_and_measures_like_the_flat_film():
    """The cell's old flat_film and the ``flat`` pattern are the same job (law, bounds, metrics)."""
    old, new = flat_film((10, 10)), job_reference("flat", (10, 10))
    assert_same_reference(old, new)
    rebuilt, _ = reference_from_planes(*reference_planes(old))
    options = DesignOptions(preset="test4", algorithm="silc_mpc_constrained")
    a = build_design(options, calibration=PulseCalibration(), reference=old)
    b = build_design(options, calibration=PulseCalibration(), reference=rebuilt)
    assert a.as_dict() == b.as_dict()
