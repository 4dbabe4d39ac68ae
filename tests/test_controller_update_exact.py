"""The compiled layer update equals the numpy formulation it replaced, bit for bit.

``numpy_update`` below is the previous ``LayerController.update`` (numpy arrays between the FFTs,
kept here as the reference): for every law, reference kind and calibration the controller's pulse
maps, applied inputs and saturated fractions are compared with it bit for bit over layers that clip.
"""
import numpy as np
import pytest

from silc_ros.laws.presets import PRESETS, no_silc_design
from silc_ros.laws.spectral_law import SpectralLaw
from silc_ros.loop import update_kernels
from silc_ros.loop.simulator import build_controller
from silc_ros.model.calibration import PulseCalibration
from silc_ros.model.patterns import ScheduledReference
from silc_ros.model.plant import PrinterConfig
from silc_ros.model.references import flat_film

SHAPE = (24, 30)


def _numpy_multiplies_fused() -> bool:
    """Whether numpy's complex product is ``fma(a_r, b_r, -a_i b_i)``: with AVX2/FMA or AVX-512 it is.

    Elsewhere numpy rounds the two products apart and the compiled loop (always fused) agrees with it
    only to rounding.
    """
    rng = np.random.default_rng(0)
    a, b = (rng.normal(size=64) + 1j * rng.normal(size=64) for _ in range(2))
    plain = a.real * b.real - a.imag * b.imag
    return not np.array_equal((a * b).real, plain)


FUSED = _numpy_multiplies_fused()


def assert_same(new: np.ndarray, old: np.ndarray) -> None:
    if FUSED:
        assert new.dtype == old.dtype and np.array_equal(new, old)
    else:   # pragma: no cover - CPUs without FMA
        np.testing.assert_allclose(new, old, rtol=1e-12, atol=0)


def numpy_update(ctl, state, scan_nm):
    """The previous formulation of one update on ``state`` = (layer, input_um, previous scan spectrum)."""
    layer, input_um, previous_spectrum = state
    layer += 1
    scan = np.asarray(scan_nm, dtype=np.float32)
    scan_spectrum, input_spectrum = ctl.grid.forward(np.stack([scan.astype(float), input_um]))
    if ctl.reference.layer_dependent and not ctl.run_to_run:
        desired = ctl.grid.forward(np.stack([ctl.reference.increment_at(layer), ctl.reference.total_nm(layer),
                                             ctl.reference.increment_at(layer + 1)]))
        increment, total_error, reference = desired[0], desired[1] - scan_spectrum, desired[2]
    else:
        reference = increment = ctl.grid.forward(ctl.reference.increment_nm)
        total_error = (1 if ctl.run_to_run else layer) * reference - scan_spectrum
    layer_error = increment - (scan_spectrum - previous_spectrum)
    next_input = ctl.law.next_input(ctl.grid, input_spectrum, total_error, layer_error, reference)
    cal = ctl.calibration
    wanted = cal.pulse_width_us(next_input)
    pulse = cal.saturate_us(wanted).astype(np.float32)
    clipped = np.count_nonzero((next_input < 0) | (wanted > cal.max_pulse_us) | (wanted < cal.min_pulse_us))
    if not ctl.run_to_run:
        previous_spectrum = scan_spectrum
    return pulse, clipped / next_input.size, (layer, cal.input_um(pulse), previous_spectrum)


def designs():
    return {"no_silc": no_silc_design(1.0, 0.03, 0.01), **PRESETS}


def run_both(design, config, reference, layers=6, seed=0):
    ctl = build_controller(design, config, reference)
    rng = np.random.default_rng(seed)
    substrate = rng.normal(0, 5, config.shape).astype(np.float32)
    ctl.start(substrate)
    state = (0, ctl.input_um.copy(), ctl.grid.forward(substrate.astype(float)))
    saturated = []
    for layer in range(1, layers + 1):
        # scans far from the reference: many pixels clip at both limits
        scan = (150.0 * layer * (1 + 0.4 * rng.normal(size=config.shape))).astype(np.float32)
        pulse, info = ctl.update(scan)
        old_pulse, old_saturated, state = numpy_update(ctl, state, scan)
        assert_same(pulse, old_pulse)
        assert_same(ctl.input_um, state[1])
        assert info.saturated_fraction == old_saturated
        saturated.append(info.saturated_fraction)
    return saturated


@pytest.mark.parametrize("name", list(designs()))
def test_every_linear_law_equals_the_numpy_update(name):
    config = PrinterConfig(rows=SHAPE[0], cols=SHAPE[1])
    saturated = run_both(designs()[name], config, flat_film(SHAPE))
    assert 0 < max(saturated) < 1               # the comparison covers clipped and unclipped pixels


def test_layer_dependent_reference_run_to_run_and_other_calibrations_equal_the_numpy_update():
    config = PrinterConfig(rows=SHAPE[0], cols=SHAPE[1])
    stop = np.full(SHAPE, np.inf)
    stop[:, :10] = 2                              # a staircase: the left band stops after layer 2
    staircase = ScheduledReference(np.full(SHAPE, 150.0), np.ones(SHAPE, bool), stop_layer=stop)
    assert staircase.layer_dependent
    run_both(PRESETS["test4"], config, staircase, seed=1)
    run_both(PRESETS["test2"], config.with_(run_to_run=True), flat_film(SHAPE), seed=2)
    # alpha = 1.5 with other limits and volume: compiled calibration; alpha = 2: numpy's
    for calibration in (PulseCalibration(min_pulse_us=200.0, max_pulse_us=2500.0, reference_volume_fl=2.0),
                        PulseCalibration(exponent=2.0, max_pulse_us=3000.0)):
        run_both(PRESETS["test6"], config.with_(calibration=calibration), flat_film(SHAPE), seed=3)


def test_compiled_calibration_equals_pulse_calibration_bit_for_bit():
    cal = PulseCalibration(min_pulse_us=50.0, max_pulse_us=3000.0, reference_volume_fl=1.7)
    rng = np.random.default_rng(4)
    f = np.concatenate([rng.normal(1.0, 0.8, 20000), [0.0, -0.0, -1e-300, 1e-300, 1e300, -1e300, 1.0,
                                                     np.sqrt(50.0 / 1000) * np.cbrt(1.7)]]).reshape(8, -1)
    pulse, applied, copy = np.empty(f.shape, np.float32), np.empty(f.shape), np.empty(f.shape)
    clipped = update_kernels.wire_pulse(f, cal.reference_pulse_us, float(np.cbrt(cal.reference_volume_fl)),
                                        cal.min_pulse_us, cal.max_pulse_us, pulse, applied, copy)
    with np.errstate(over="ignore"):       # 1e300 µm squared: an infinite pulse width, clipped
        wanted = cal.pulse_width_us(f)
    expected = cal.saturate_us(wanted).astype(np.float32)
    assert np.array_equal(pulse.view(np.uint32), expected.view(np.uint32))
    assert np.array_equal(applied.view(np.uint64), cal.input_um(expected).view(np.uint64))
    assert np.array_equal(copy, applied)
    assert clipped == np.count_nonzero((f < 0) | (wanted > cal.max_pulse_us) | (wanted < cal.min_pulse_us))


def test_apply_to_scan_equals_apply_on_random_filters():
    rng = np.random.default_rng(5)
    shape = (16, 9)

    def spectrum():
        return rng.normal(size=shape) + 1j * rng.normal(size=shape)

    f, s, p, i, t, r = (spectrum() for _ in range(6))
    zeros = np.zeros(shape, complex)
    for filters in ((rng.normal(size=shape), spectrum(), spectrum(), spectrum()),     # SILC-MPC-like
                    (rng.normal(size=shape), spectrum(), spectrum(), zeros),          # HO-SILC-like
                    (rng.normal(size=shape), zeros, spectrum(), zeros),               # NO-SILC-like
                    (spectrum(), spectrum(), spectrum(), spectrum())):                # complex L_f: numpy path
        law = SpectralLaw("x", *filters)
        for scale in (1, 7):
            expected = law.apply(f, scale * t - s, i - (s - p), r)
            assert_same(law.apply_to_scan(f, s, p, i, t, r, scale), expected)


def test_a_scan_with_nan_is_refused_and_leaves_the_state_unchanged():
    config = PrinterConfig(rows=SHAPE[0], cols=SHAPE[1])
    ctl = build_controller(PRESETS["test2"], config, flat_film(SHAPE))
    ctl.start(np.zeros(SHAPE, np.float32))
    before = ctl.state()
    bad = np.full(SHAPE, 150.0, np.float32)
    bad[3, 4] = np.nan
    with pytest.raises(ValueError, match="NaN/Inf"):
        ctl.update(bad)
    after = ctl.state()
    assert after["layer"] == before["layer"] == 0
    assert np.array_equal(after["input_um"], before["input_um"])
    assert np.array_equal(after["previous_scan_nm"], before["previous_scan_nm"])
