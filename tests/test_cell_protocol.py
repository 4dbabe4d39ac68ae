"""Rules of the job protocol, without DDS: what printer, controller and supervisor decide for each event.

These were DDS tests (bad maps and scans, duplicates, restarts, retries, aborts);
the rules now live in ``silc_ros.cell`` and are tested here in milliseconds.
The wiring is covered by the few end-to-end DDS tests that remain.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cell_processes import REPO
from memory_cell import MemoryCell
from silc_ros.cell.controller_job import ControllerJob
from silc_ros.cell.durable_state import FileStore, MemoryStore
from silc_ros.cell.events import CommandOut, Diag, Finished, Log, MapOut, Say, ScanOut, SummaryOut
from silc_ros.cell.messages import DIAG_CONTROLLER_INPUT, DIAG_PRINTER_INPUT, ERROR, OK, WARN, GridMessage, JobCommand
from silc_ros.cell.printer_job import PrinterJob
from silc_ros.cell.supervisor_job import GraphView, SupervisorJob, SupervisorOptions
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import design_law, preprint_pulse_width_us
from silc_ros.model.plant import EjetPrinter, PrinterConfig
from silc_ros.model.references import flat_film
from silc_ros.ros.controller_node import bag_history

JOB, SHAPE = "job-rules", (12, 12)
GOOD = np.full(SHAPE, 600.0, dtype=np.float32)


def only(outputs, kind):
    return [o for o in outputs if isinstance(o, kind)]


def errors(outputs, name):
    return [d for d in only(outputs, Diag) if d.name == name and d.level >= ERROR]


def printer(store=None, layers=5, granted=5) -> PrinterJob:
    job = PrinterJob(PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], seed=7), store=store, pid=11)
    job.on_command(JobCommand("start", JOB, layers, granted), 0.0)
    return job


# -- printer -------------------------------------------------------------------------------------
def test_printer_refuses_bad_maps_then_prints_the_next_good_one():
    job = printer()
    reference = EjetPrinter(PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], seed=7))
    bad = {"NaN": np.nan, "Inf": np.inf, "negative": -1.0, "over limit": 4000.5}
    cases = [("wrong size", GridMessage(JOB, 1, np.full((12, 11), 600.0, np.float32))),
             ("wrong job", GridMessage("job-other", 1, GOOD)), ("future layer", GridMessage(JOB, 3, GOOD)),
             ("layer 0", GridMessage(JOB, 0, GOOD)), ("beyond the job", GridMessage(JOB, 6, GOOD))]
    for name, value in bad.items():
        arr = GOOD.copy()
        arr[3, 4] = value
        cases.append((name, GridMessage(JOB, 1, arr)))
    for name, grid in cases:
        out = job.on_map(grid, 1.0)
        (status,) = errors(out, DIAG_PRINTER_INPUT)
        assert status.values["printed_layers"] == 0 and status.message.startswith("refused"), (name, status)
        assert not only(out, ScanOut), name
    assert job.on_bad_map("job=x;layer=1", "layout has 2 dimensions", 1.0)[0].level == "error"
    out = job.on_map(GridMessage(JOB, 1, GOOD), 2.0)
    reference.print_layer(GOOD)
    (scan,) = only(out, ScanOut)
    np.testing.assert_array_equal(scan.array, reference.scan())
    assert (scan.layer, scan.republished) == (1, False)


def test_printer_duplicate_republishes_without_an_error_and_stale_is_refused():
    job = printer()
    first = only(job.on_map(GridMessage(JOB, 1, GOOD), 0.0), ScanOut)[0]
    out = job.on_map(GridMessage(JOB, 1, GOOD * 1.1), 0.0)          # a re-offered map: normal recovery
    assert not errors(out, DIAG_PRINTER_INPUT)
    assert [d.level for d in only(out, Diag) if d.name == DIAG_PRINTER_INPUT] == [WARN]
    (again,) = only(out, ScanOut)
    np.testing.assert_array_equal(again.array, first.array)
    assert again.republished and job.printed == 1
    job.on_map(GridMessage(JOB, 2, GOOD), 0.0)
    out = job.on_map(GridMessage(JOB, 1, GOOD), 0.0)
    assert "stale" in only(out, Diag)[0].message and job.printed == 2 and not only(out, ScanOut)


def test_printer_waits_for_the_grant():
    job = printer(granted=0)
    assert not only(job.on_map(GridMessage(JOB, 1, GOOD), 0.0), ScanOut)
    assert job.pending is not None and job.printed == 0
    out = job.on_command(JobCommand("grant", JOB, 5, 1, 2), 0.0)
    assert [s.layer for s in only(out, ScanOut)] == [1] and job.printed == 1


def test_printer_restart_restores_and_reoffers_without_reprinting(tmp_path):
    store = FileStore(tmp_path, "printer")
    job = printer(store)
    for layer in (1, 2, 3):
        job.on_map(GridMessage(JOB, layer, GOOD), 0.0)
    stored_scan = job.last_scan.copy()
    again = PrinterJob(PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], seed=7), store=store, pid=12)
    out = again.on_command(JobCommand("grant", JOB, 5, 3, 9), 10.0)
    assert not only(out, ScanOut), "a restored printer waits until the controller can hear it"
    assert "resumed from durable state after layer 3" in only(out, Log)[0].text
    assert not again.tick(10.1, matched=False)
    (scan,) = only(again.tick(10.2, matched=True), ScanOut)
    np.testing.assert_array_equal(scan.array, stored_scan)
    assert only(again.on_map(GridMessage(JOB, 3, GOOD), 11.0), ScanOut)[0].republished
    assert again.printed == 3
    again.on_command(JobCommand("grant", JOB, 5, 4, 10), 11.0)
    again.on_map(GridMessage(JOB, 4, GOOD), 11.0)
    log = store.load(JOB)["print_log"]
    assert log[:, 0].tolist() == [1, 2, 3, 4] and log[:, 1].tolist() == [11, 11, 11, 12]


def test_printer_refuses_a_state_of_another_configuration():
    store = MemoryStore("printer")
    printer(store).on_map(GridMessage(JOB, 1, GOOD), 0.0)
    other = PrinterJob(PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], seed=8), store=store)
    out = other.on_command(JobCommand("start", JOB, 5, 1), 0.0)
    assert "another configuration" in errors(out, DIAG_PRINTER_INPUT)[0].message and other.job_id is None


def test_inactive_printer_accepts_nothing():
    job = printer()
    job.accepting = False
    out = job.on_map(GridMessage(JOB, 1, GOOD), 0.0)
    assert job.printed == 0 and not only(out, Diag) and "inactive" in only(out, Log)[0].text


@settings(max_examples=60, deadline=None)
@given(values=arrays(np.float32, SHAPE, elements=st.one_of(st.floats(-1e5, 1e5, width=32),
                                                          st.sampled_from([np.nan, np.inf, -np.inf]))),
       layer=st.integers(0, 8), job=st.sampled_from([JOB, "job-x"]))
def test_printer_prints_only_valid_next_layers(values, layer, job):
    p = printer()
    ok = job == JOB and layer == 1 and np.all(np.isfinite(values)) and values.min() >= 0 and values.max() <= 4000
    out = p.on_map(GridMessage(job, layer, values), 0.0)
    assert p.printed == (1 if ok else 0)
    assert bool(only(out, ScanOut)) == ok and bool(errors(out, DIAG_PRINTER_INPUT)) == (not ok)


# -- controller ----------------------------------------------------------------------------------
def controller(store=None, history=None) -> ControllerJob:
    config = PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], seed=7)
    design = preset("test4")
    return ControllerJob(design, config, flat_film(SHAPE), preprint_pulse_width_us(config),
                         design_law(design, config), fingerprint="rules", store=store, history=history)


def test_controller_refuses_bad_scans_and_learns_once():
    ctl = controller()
    scan = np.zeros(SHAPE, np.float32)
    early = ctl.on_scan(GridMessage(JOB, 0, scan), 0.0)           # before the job command: kept, no WARN
    assert not only(early, Diag) and only(early, Log)[0].level == "info"
    out = ctl.on_command(JobCommand("start", JOB, 3), 0.0)
    (first,) = only(out, MapOut)
    assert first.layer == 1
    nan = scan.copy()
    nan[0, 0] = np.nan
    for grid in (GridMessage(JOB, 1, nan), GridMessage(JOB, 1, np.zeros((4, 4), np.float32)),
                 GridMessage(JOB, 1, np.full(SHAPE, 2e6, np.float32)), GridMessage(JOB, 3, scan)):
        out = ctl.on_scan(grid, 1.0)
        assert errors(out, DIAG_CONTROLLER_INPUT) and not only(out, MapOut), grid
    out = ctl.on_scan(GridMessage(JOB, 1, scan + 140), 2.0)
    (map2,) = only(out, MapOut)
    again = ctl.on_scan(GridMessage(JOB, 1, scan + 999), 3.0)       # duplicate: the map already computed
    np.testing.assert_array_equal(only(again, MapOut)[0].array, map2.array)
    assert not only(again, Log) or only(again, Log)[0].level == "debug"
    out = ctl.on_scan(GridMessage(JOB, 0, scan), 4.0)
    assert [d.level for d in only(out, Diag)] == [WARN] and "stale" in only(out, Diag)[0].message


@settings(max_examples=60, deadline=None)
@given(values=arrays(np.float32, SHAPE, elements=st.one_of(st.floats(-2e6, 2e6, width=32),
                                                          st.sampled_from([np.nan, np.inf, -np.inf]))),
       layer=st.integers(0, 4), job=st.sampled_from([JOB, "job-x"]))
def test_controller_learns_only_from_plausible_next_scans(values, layer, job):
    ctl = controller()
    ctl.on_command(JobCommand("start", JOB, 5), 0.0)
    ctl.on_scan(GridMessage(JOB, 0, np.zeros(SHAPE, np.float32)), 0.0)
    plausible = np.all(np.isfinite(values)) and np.abs(values).max() <= 1e6
    out = ctl.on_scan(GridMessage(job, layer, values), 1.0)
    learned = job == JOB and layer == 1 and plausible
    assert ctl.controller.layer == (1 if learned else 0)
    maps = only(out, MapOut)
    assert [m.layer for m in maps] == ([2] if learned else [1] if job == JOB and layer == 0 and plausible else [])


def test_controller_restore_reoffers_its_last_map(tmp_path):
    store = FileStore(tmp_path, "controller")
    ctl = controller(store)
    ctl.on_command(JobCommand("start", JOB, 5), 0.0)
    ctl.on_scan(GridMessage(JOB, 0, np.zeros(SHAPE, np.float32)), 0.0)
    last = only(ctl.on_scan(GridMessage(JOB, 1, np.full(SHAPE, 130, np.float32)), 0.0), MapOut)[0]
    again = controller(store)
    assert not only(again.on_command(JobCommand("grant", JOB, 5, 1), 10.0), MapOut)
    assert not again.tick(10.5)
    (offered,) = only(again.tick(11.1, matched=True), MapOut)
    np.testing.assert_array_equal(offered.array, last.array)
    assert offered.layer == 2


def test_controller_with_a_corrupt_checkpoint_and_no_history_refuses(tmp_path):
    store = FileStore(tmp_path, "controller")
    (tmp_path / f"{JOB}.controller.npz").write_bytes(b"not a zip")
    out = controller(store).on_command(JobCommand("start", JOB, 5), 0.0)
    assert "unreadable" in errors(out, DIAG_CONTROLLER_INPUT)[0].message


@pytest.mark.parametrize("loss", ["deleted", "corrupt"])
def test_lost_checkpoint_is_rebuilt_from_a_real_cell_bag(loss, tmp_path):
    """A real bag of a real cell run (bags/test4_seed0): rebuild, then continue with the recorded maps."""
    bag = tmp_path / "job"
    shutil.copytree(REPO / "bags" / "test4_seed0", bag)
    from silc_ros.ros.bag_record import read_cell_bag
    full = read_cell_bag(bag)
    cut = 12                                # the bag as it was when the controller lost its checkpoint
    history = bag_history(str(bag), "/")
    record = history(full.job_id)
    assert record is not None and max(record.scans) == 25
    truncated = type(record)({k: v for k, v in record.scans.items() if k <= cut},
                             {k: v for k, v in record.maps.items() if k <= cut})
    store = FileStore(tmp_path / "state", "controller")
    if loss == "corrupt":
        (tmp_path / "state").mkdir()
        (tmp_path / "state" / f"{full.job_id}.controller.npz").write_bytes(b"\x00" * 100)
    config = PrinterConfig(rows=full.printer_config["rows"], cols=full.printer_config["cols"], seed=full.seed)
    design = preset("test4")
    ctl = ControllerJob(design, config, flat_film(config.shape), preprint_pulse_width_us(config),
                        design_law(design, config), fingerprint="bag", store=store,
                        history=lambda job: truncated if job == full.job_id else None)
    out = ctl.on_command(JobCommand("start", full.job_id, 25), 0.0)
    assert ctl.controller.layer == cut and "rebuilt" in " ".join(log.text for log in only(out, Log))
    assert (loss == "corrupt") == any(log.level == "warn" for log in only(out, Log))
    np.testing.assert_array_equal(ctl.last_map[1], full.maps[cut + 1])
    for layer in range(cut + 1, 25):                 # the job goes on: every map as in the uninterrupted run
        (pulse,) = only(ctl.on_scan(GridMessage(full.job_id, layer, full.scans[layer]), 1.0), MapOut)
        np.testing.assert_array_equal(pulse.array, full.maps[layer + 1], err_msg=f"map {layer + 1}")
    assert store.load(full.job_id) is not None


# -- supervisor ----------------------------------------------------------------------------------
def test_supervisor_aborts_when_nothing_answers():
    sup = SupervisorJob(SupervisorOptions(job_id=JOB, layers=3, discovery_timeout_s=2.0), 0.0)
    out = sup.tick(1.0) + sup.tick(2.5)
    (finished,) = only(out, Finished)
    assert finished.exit_code == 1 and "were not all found within 2 s" in sup.failure
    assert only(out, SummaryOut)[0].outcome == "failed"


def test_supervisor_retries_then_aborts_naming_what_is_missing():
    cell = MemoryCell(layers=3, layer_timeout_s=1.0, max_retries=2)
    cell.printer.config = cell.printer.config.with_(calibration=cell.config.calibration.__class__(max_pulse_us=100.0))
    cell.run(60)
    said = " ".join(s.text for s in cell.said)
    assert cell.finished.exit_code == 1
    assert "retry 1/2" in said and "retry 2/2" in said
    assert "no scan, printer diagnostic, controller diagnostic of layer 1" in cell.supervisor.failure
    assert "refused map" in said                     # the printer's ERROR diagnostics are reported


def test_pause_resume_and_abort():
    cell = MemoryCell(layers=4, pace_s=1.0)
    cell.advance(1.5)
    ok, text, out = cell.supervisor.pause(cell.now)
    cell.route("supervisor", out)
    assert ok and "pausing" in text and "no further grant until resume" in text
    cell.advance(30.0)                                # no timeout, no grant while paused
    paused_at = cell.supervisor.layer
    assert cell.finished is None and 1 <= len(cell.print_log()) == paused_at - 1 < 4
    assert cell.supervisor.status(cell.now)["state"] == "paused"
    ok, _text, out = cell.supervisor.resume(cell.now)
    cell.route("supervisor", out)
    cell.run(60)
    assert cell.finished.exit_code == 0 and cell.print_log() == [1, 2, 3, 4]
    sim = cell.simulation()
    for layer in range(1, 5):
        np.testing.assert_array_equal(cell.scans_out[layer][0], sim.scans_nm[layer - 1])
    aborting = MemoryCell(layers=4, pace_s=1.0)
    aborting.advance(1.5)
    ok, text, out = aborting.supervisor.abort(aborting.now)
    assert ok and "--resume" in text and only(out, SummaryOut)[0].outcome == "aborted"
    assert [c.command.command for c in only(out, CommandOut)] == ["stop"]
    assert not aborting.supervisor.abort(aborting.now)[0]
    state = aborting.stores["supervisor"].load("job-mem")
    assert state is not None and not state["done"], "an aborted job stays resumable"


def test_pace_spaces_the_grants():
    cell = MemoryCell(layers=3, pace_s=2.0)
    cell.run(60)
    grants = [s for s in cell.said if s.text.startswith("layer ")]
    assert cell.finished.exit_code == 0 and len(grants) == 3
    assert cell.now >= 4.0


def test_supervisor_drives_the_lifecycle_of_managed_nodes():
    sup = SupervisorJob(SupervisorOptions(job_id=JOB, layers=1, managed=("printer_node", "controller_node")), 0.0)
    out = sup.on_node_state("printer_node", "unconfigured", 0.1)
    assert [(t.node, t.transition) for t in out] == [("printer_node", "configure")]
    assert not sup.on_node_state("printer_node", "unconfigured", 0.2)       # one request in flight
    sup.on_transition_result("printer_node", "configure", True, 0.3)
    assert [t.transition for t in sup.on_node_state("printer_node", "inactive", 0.4)] == ["activate"]
    out = sup.on_transition_result("controller_node", "configure", False, 0.5, "unknown preset")
    assert only(out, Finished)[0].exit_code == 2          # a configuration error: resuming cannot help
    assert "controller_node failed the lifecycle transition 'configure': unknown preset" in sup.failure
    assert only(out, Say)[0].stderr


def test_supervisor_ignores_implausible_and_foreign_scans():
    cell = MemoryCell(layers=2)
    cell.advance(0.05)
    sup = cell.supervisor
    nan = np.zeros((12, 12), np.float32)
    nan[0, 0] = np.nan
    assert "NaN" in sup.on_scan(GridMessage("job-mem", 0, nan), 0.1)[0].text
    assert "expected 12x12" in sup.on_scan(GridMessage("job-mem", 0, np.zeros((50, 50), np.float32)), 0.1)[0].text
    assert sup.on_scan(GridMessage("job-other", 0, np.zeros((12, 12), np.float32)), 0.1) == []
    assert not sup.scans
    cell.run(60)
    assert cell.finished.exit_code == 0
    assert all(np.isfinite([m.layer_error for m in sup.metrics]))


def test_graph_view_defaults_keep_a_vanished_node_named():
    sup = SupervisorJob(SupervisorOptions(job_id=JOB, layers=1), 0.0)
    assert "printer_node vanished (no topography_scan publisher)" in sup._vanished(5.0, GraphView(scan_writers=0))
    assert OK == 0


def test_a_flood_of_refusals_is_throttled():
    from silc_ros.cell.events import Throttle
    job, throttle = printer(), Throttle(period_s=1.0, burst=10)
    passed = []
    for i in range(100):                           # 100 foreign maps in half a second
        passed += throttle.filter(job.on_map(GridMessage("job-other", 1, GOOD), 0.005 * i), 0.005 * i)
    assert len(only(passed, Log)) + len(only(passed, Diag)) == 10
    later = throttle.filter(job.on_map(GridMessage("job-other", 1, GOOD), 1.5), 1.5)
    assert "(95 more refusals held back)" in only(later, Log)[0].text
    assert throttle.filter([ScanOut(JOB, 1, GOOD)], 1.6)          # anything else passes unchanged


class SlowPrinter(MemoryCell):
    """A printer that takes ``print_s[layer]`` seconds per layer (each map reaches it that much later)."""

    def __init__(self, print_s: dict[int, float], **kwargs) -> None:
        super().__init__(**kwargs)
        self.print_s, self.held = print_s, set()

    def deliver(self, envelope) -> None:
        kind, content = envelope.payload if isinstance(envelope.payload, tuple) else ("command", envelope.payload)
        if envelope.dest == "printer" and kind == "map" and id(envelope.payload) not in self.held:
            self.held.add(id(envelope.payload))
            self.post("printer", envelope.payload, self.print_s.get(content.layer, 0.0), envelope.key)
            return
        super().deliver(envelope)


def test_the_wait_before_a_republication_request_follows_the_jobs_own_layer_period():
    """Layers of 0.6 s, then one of 1.6 s: longer than the 1 s ``layer_timeout_s`` but within 3 x the longest
    layer so far, so no request (a loaded machine slows every layer down); one of 4 s is past that: a request
    every 3 x 0.6 s until it is in."""
    slow = SlowPrinter({1: 0.6, 2: 0.6, 3: 1.6, 4: 0.6}, layers=5, layer_timeout_s=1.0, max_retries=2)
    slow.run(120)
    assert slow.finished.exit_code == 0 and slow.print_log() == [1, 2, 3, 4, 5]
    assert slow.supervisor.total_retries == 0, [s.text for s in slow.said if "still missing" in s.text]
    assert 3 * 0.6 <= slow.supervisor.layer_wait_s() < 3 * 1.6 + 0.5
    stalled = SlowPrinter({1: 0.6, 2: 0.6, 3: 4.0, 4: 0.6}, layers=5, layer_timeout_s=1.0, max_retries=2)
    stalled.run(120)
    assert stalled.finished.exit_code == 0 and stalled.print_log() == [1, 2, 3, 4, 5]
    asked = [s.text for s in stalled.said if "still missing" in s.text]
    assert len(asked) == 2 and all(text.startswith("layer 3: still missing") and "after 1.8 s" in text
                                   for text in asked), asked


def test_the_printers_job_diagnostic_is_recorded_or_asked_for_again():
    """The recorder misses the printer's one ``printer/job`` diagnostic (its configuration, which replays and
    reports read from the bag): layer 0 does not complete; the re-publication request brings it again."""
    cell = MemoryCell(layers=2, layer_timeout_s=1.0)
    dropped = []

    def drop_first_job_diag(envelope) -> str:
        kind, content = envelope.payload if isinstance(envelope.payload, tuple) else ("command", envelope.payload)
        if envelope.dest == "recorder" and kind == "diagnostics" and content.name == "printer/job" and not dropped:
            dropped.append(envelope)
            return "drop"
        return "deliver"
    cell.advance(30.0, drop_first_job_diag)
    cell.run(60)
    assert dropped and cell.finished.exit_code == 0 and cell.print_log() == [1, 2]
    asked = [s.text for s in cell.said if "still missing" in s.text]
    assert asked and "layer 0: still missing recorded printer job diagnostic 0" in asked[0], asked
    assert ("printer_job", 0) in cell.bag_identities()



def _controller_on_part_of_the_reference_bag(tmp_path, scans_upto: int, maps_upto: int):
    """A fresh controller (no checkpoint) whose bag holds the scans ``0..scans_upto`` and the maps
    ``1..maps_upto`` of the reference job (bags/test4_seed0); returns it and the whole job."""
    bag = tmp_path / "job"
    shutil.copytree(REPO / "bags" / "test4_seed0", bag)
    from silc_ros.ros.bag_record import read_cell_bag
    full = read_cell_bag(bag)
    record = bag_history(str(bag), "/")(full.job_id)
    part = type(record)({k: v for k, v in record.scans.items() if k <= scans_upto},
                        {k: v for k, v in record.maps.items() if k <= maps_upto})
    config = PrinterConfig(rows=full.printer_config["rows"], cols=full.printer_config["cols"], seed=full.seed)
    design = preset("test4")
    ctl = ControllerJob(design, config, flat_film(config.shape), preprint_pulse_width_us(config),
                        design_law(design, config), fingerprint="bag", store=FileStore(tmp_path / "state", "c"),
                        history=lambda job: part if job == full.job_id else None)
    ctl.on_command(JobCommand("start", full.job_id, 25), 0.0)
    return ctl, full


def test_a_slow_start_that_reads_scan_0_from_the_bag_publishes_map_1_once(tmp_path):
    """A controller slow to start finds the job's substrate scan already recorded (no map yet): it rebuilds from
    it, but offers no map until the scan itself arrives, which it then answers once (before the fix the restore
    timer published map 1 and the late scan published it again: a duplicate map of layer 1 in the bag)."""
    ctl, full = _controller_on_part_of_the_reference_bag(tmp_path, scans_upto=0, maps_upto=0)
    assert not only(ctl.tick(30.0, matched=True), MapOut)          # nothing offered, however long the scan takes
    (map1,) = only(ctl.on_scan(GridMessage(full.job_id, 0, full.scans[0]), 31.0), MapOut)
    np.testing.assert_array_equal(map1.array, full.maps[1])
    assert not only(ctl.tick(60.0, matched=True), MapOut)


def test_a_rebuilt_state_whose_last_map_is_recorded_offers_it_again(tmp_path):
    """The other side of the rule: a rebuilt map the bag holds was published, and is offered after the restore."""
    ctl, full = _controller_on_part_of_the_reference_bag(tmp_path, scans_upto=4, maps_upto=5)
    (offered,) = only(ctl.tick(30.0, matched=True), MapOut)
    np.testing.assert_array_equal(offered.array, full.maps[5])
