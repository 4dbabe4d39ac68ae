"""Property-based tests: arbitrary input never crashes the core, never prints a refused map."""
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import build_controller
from silc_ros.model.plant import EjetPrinter, PrinterConfig
from silc_ros.model.references import flat_film

CONFIG = PrinterConfig(rows=8, cols=8)

values = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                   st.floats(min_value=0, max_value=4000, width=32))
arrays = st.one_of(
    hnp.arrays(dtype=st.sampled_from([np.float32, np.float64]),
               shape=st.sampled_from([(8, 8), (8, 7), (64,), (2, 8, 8)]),
               elements=values),
    hnp.arrays(dtype=st.sampled_from([np.int64, np.uint8, np.bool_]), shape=st.sampled_from([(8, 8), (4, 4)])),
    hnp.arrays(dtype=np.complex128, shape=(8, 8)),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pulse=arrays)
def test_printer_prints_valid_maps_and_refuses_the_rest_unchanged(pulse):
    printer = EjetPrinter(CONFIG)
    before = printer.topography_nm.copy()
    numeric = np.issubdtype(pulse.dtype, np.integer) or np.issubdtype(pulse.dtype, np.floating)
    valid = (pulse.shape == (8, 8) and numeric and np.all(np.isfinite(pulse.astype(float)))
             and pulse.min() >= 0 and pulse.max() <= CONFIG.calibration.max_pulse_us)
    try:
        printer.print_layer(pulse)
    except ValueError:
        assert not valid
        assert printer.layer == 0 and np.array_equal(printer.topography_nm, before)
    else:
        assert valid and printer.layer == 1 and np.all(np.isfinite(printer.topography_nm))


@settings(max_examples=100, deadline=None)
@given(scan=hnp.arrays(np.float32, st.sampled_from([(8, 8), (8, 9)]),
                       elements=st.floats(allow_nan=True, allow_infinity=True, width=32)),
       name=st.sampled_from(["test1", "test3", "test4", "test6"]))
def test_controller_answers_a_bounded_map_or_refuses(scan, name):
    controller = build_controller(preset(name), CONFIG, flat_film(CONFIG.shape))
    controller.start(np.zeros(CONFIG.shape, np.float32))
    try:
        pulse, info = controller.update(scan)
    except ValueError:
        assert scan.shape != (8, 8) or not np.all(np.isfinite(scan))
        assert controller.layer == 0
    else:
        assert pulse.dtype == np.float32 and pulse.shape == (8, 8)
        assert np.all(np.isfinite(pulse)) and pulse.min() >= 0 and pulse.max() <= CONFIG.calibration.max_pulse_us
        assert 0.0 <= info.saturated_fraction <= 1.0
