"""A standalone node without a job follows the job of the data played to it (no DDS: the protocols).

The controller takes the job of a substrate scan, the printer of a layer-1 map, from the identity
label; a later layer of a job they do not have is refused once with one line that says what is
missing. A node managed by a supervisor (``follow_*`` false) keeps the old rule.
"""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from silc_ros.cell.controller_job import ControllerJob
from silc_ros.cell.events import Diag, Log, MapOut, ScanOut
from silc_ros.cell.messages import DIAG_CONTROLLER_INPUT, DIAG_PRINTER_INPUT, GridMessage, JobCommand
from silc_ros.cell.printer_job import PrinterJob
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import design_law, preprint_pulse_width_us, simulate
from silc_ros.model.plant import PrinterConfig
from silc_ros.model.references import flat_film

CONFIG = PrinterConfig(rows=10, cols=10, seed=5)
LAYERS = 6
SIM = simulate(preset("test4"), CONFIG, LAYERS, keep_maps=True)
SCANS = [SIM.initial_scan_nm] + SIM.scans_nm


def controller(follow: bool) -> ControllerJob:
    design = preset("test4")
    return ControllerJob(design, CONFIG, flat_film(CONFIG.shape), preprint_pulse_width_us(CONFIG),
                         design_law(design, CONFIG), fingerprint="f", follow_scans=follow)


def maps_of(outputs):
    return [(o.job_id, o.layer, o.array) for o in outputs if isinstance(o, MapOut)]


def refusals(outputs, name):
    return [o for o in outputs if isinstance(o, Diag) and o.name == name]


def test_a_following_controller_recomputes_the_maps_from_the_scans_alone():
    job = controller(follow=True)
    out = job.on_scan(GridMessage("job-a", 0, SCANS[0]), 0.0)
    assert job.job_id == "job-a"
    assert any(isinstance(o, Log) and "followed from its substrate scan" in o.text for o in out)
    replayed = maps_of(out)
    for layer in range(1, LAYERS + 1):
        replayed += maps_of(job.on_scan(GridMessage("job-a", layer, SCANS[layer]), 0.0))
    # every recorded map comes back, and the layer count being unknown, one more after the last scan
    assert [layer for _, layer, _ in replayed] == list(range(1, LAYERS + 2))
    for (_, layer, array), expected in zip(replayed, SIM.pulse_widths_us):
        np.testing.assert_array_equal(array, expected, err_msg=f"map {layer}")
    # the job command, when it comes, sets the layer count: no map beyond it
    job.on_command(JobCommand("grant", "job-a", LAYERS - 1, 1), 0.0)
    assert maps_of(job.on_scan(GridMessage("job-a", LAYERS, SCANS[LAYERS]), 0.0)) == []


def test_a_following_controller_says_once_what_is_missing_for_a_scan_after_the_substrate():
    job = controller(follow=True)
    first = job.on_scan(GridMessage("job-b", 3, SCANS[3]), 0.0)
    [refusal] = refusals(first, DIAG_CONTROLLER_INPUT)
    text = refusal.message
    assert "substrate scan (layer 0)" in text and "-p job_id:=job-b" in text and "job_command" in text
    assert job.job_id is None and maps_of(first) == []
    again = job.on_scan(GridMessage("job-b", 4, SCANS[4]), 0.0)
    assert refusals(again, DIAG_CONTROLLER_INPUT) == [] and maps_of(again) == []    # said once per job


def test_a_managed_controller_does_not_follow_scans():
    job = controller(follow=False)
    out = job.on_scan(GridMessage("job-c", 0, SCANS[0]), 0.0)
    assert job.job_id is None and maps_of(out) == []          # kept until its job command
    out = job.on_command(JobCommand("start", "job-c", LAYERS), 0.0)
    assert [layer for _, layer, _ in maps_of(out)] == [1]


def test_a_following_printer_reprints_the_job_from_its_maps_alone():
    job = PrinterJob(CONFIG, follow_maps=True)
    scans = []
    for layer in range(1, LAYERS + 1):
        out = job.on_map(GridMessage("job-d", layer, SIM.pulse_widths_us[layer - 1]), 0.0)
        scans += [(o.layer, o.array) for o in out if isinstance(o, ScanOut)]
    assert [layer for layer, _ in scans] == list(range(LAYERS + 1))      # the substrate first
    for layer, array in scans:
        np.testing.assert_array_equal(array, SCANS[layer], err_msg=f"scan {layer}")


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 30), st.booleans())
def test_a_printer_follows_only_a_layer_1_map(layer, follow):
    job = PrinterJob(CONFIG, follow_maps=follow)
    out = job.on_map(GridMessage("job-e", layer, SIM.pulse_widths_us[0]), 0.0)
    assert job.job_id is None and not any(isinstance(o, ScanOut) for o in out)
    [refusal] = refusals(out, DIAG_PRINTER_INPUT)
    assert ("layer-1 map" in refusal.message) == follow
