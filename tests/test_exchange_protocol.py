"""The file exchange with a real printer and AFM, as plain Python on real files (no DDS).

The printer protocol over the exchange directory (ExchangePrinterJob), the virtual lab on the
other side (VirtualLab), and the supervisor's view of a printer that waits for its scan.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from silc_ros.cell.durable_state import FileStore
from silc_ros.cell.events import Diag, ScanOut
from silc_ros.cell.exchange import (
    DONE,
    MANIFEST,
    MAP_CSV,
    MAP_NPY,
    READY,
    ExchangeLayout,
    Manifest,
    ManifestError,
    ScanMeta,
    read_sent_map,
    send_layer,
)
from silc_ros.cell.exchange_job import HEARTBEAT_S, ExchangePrinterJob
from silc_ros.cell.exchange_lab import AfmModel, VirtualLab
from silc_ros.cell.messages import DIAG_PRINTER_EXCHANGE, DIAG_PRINTER_LAYER, ERROR, GridMessage, JobCommand, Status
from silc_ros.cell.supervisor_job import SupervisorJob, SupervisorOptions
from silc_ros.cli.virtual_lab import instrument_writer
from silc_ros.model.plant import PrinterConfig
from silc_ros.ros.afm_scans import AfmPipeline

CONFIG = PrinterConfig(rows=24, cols=24)
# every artefact, rotation up to ±2°, shift up to ±3 µm; a wide field: a 24 x 24 grid has little substrate around
AFM = AfmModel(pixels=160, field_scale=1.6)
JOB = "job-x"
FORMAT = "gwy"      # the virtual lab writes real instrument files (msg_tools.afm writers)


def command(kind: str, grant: int, seq: int, layers: int = 3) -> JobCommand:
    return JobCommand(kind, JOB, layers, grant, seq, 150.0, False)


def the_map(value: float = 700.0) -> np.ndarray:
    return np.full(CONFIG.shape, value, np.float32)


def make(tmp_path, timeout: float = 30.0, fmt: str = FORMAT, qa: bool = False
         ) -> tuple[ExchangePrinterJob, VirtualLab, ExchangeLayout]:
    layout = ExchangeLayout(tmp_path / "exchange")
    job = ExchangePrinterJob(CONFIG, layout=layout, pipeline=AfmPipeline(), scan_timeout_s=timeout,
                             store=FileStore(tmp_path / "state", "printer"), pid=11,
                             run_qa=(lambda work: work()) if qa else None)
    return job, VirtualLab(CONFIG, layout, instrument_writer, fmt, AFM, pid=22), layout


def scans(out) -> list[ScanOut]:
    return [o for o in out if isinstance(o, ScanOut)]


def errors(out) -> list[Diag]:
    return [o for o in out if isinstance(o, Diag) and o.level >= ERROR]


def run(job, t0: float, t1: float, dt: float = 0.1) -> list:
    out, t = [], t0
    while t < t1:
        out += job.tick(t)
        t += dt
    return out


def test_outbox_layer_is_complete_when_ready_and_its_map_checks(tmp_path):
    layout = ExchangeLayout(tmp_path)
    pulse = np.random.default_rng(0).uniform(500, 900, CONFIG.shape)
    manifest = Manifest(job_id=JOB, layer=1, kind="map", rows=24, cols=24, pitch_um=1.0, origin_um=(0.0, 0.0),
                        min_pulse_us=100.0, max_pulse_us=1500.0, sha256="0" * 64)
    where = send_layer(layout, manifest, pulse)
    assert sorted(p.name for p in where.iterdir()) == sorted([MAP_NPY, MAP_CSV, MANIFEST, READY])
    data = json.loads((where / MANIFEST).read_text())
    assert data["sha256"] == hashlib.sha256((where / MAP_NPY).read_bytes()).hexdigest()
    assert (data["rows"], data["cols"], data["units"]) == (24, 24, "us")
    np.testing.assert_allclose(np.loadtxt(where / MAP_CSV, delimiter=","), pulse, rtol=1e-8)   # row 0 first
    got_manifest, got = read_sent_map(layout, JOB, 1)
    np.testing.assert_array_equal(got, pulse)
    assert got_manifest.sha256 == data["sha256"]
    (where / MAP_NPY).write_bytes((where / MAP_NPY).read_bytes()[:-8] + b"\0" * 8)   # tampered
    with pytest.raises(ManifestError, match="sha256"):
        read_sent_map(layout, JOB, 1)


@pytest.mark.parametrize("fmt", ["gwy", "top", "spm", "npy"])
def test_a_job_sends_each_map_once_and_takes_each_scan_once(tmp_path, fmt):
    job, lab, layout = make(tmp_path, fmt=fmt, qa=fmt == "gwy")      # QA pictures cost CPU: one format
    out = job.on_command(command("start", 0, 1), 0.0)
    assert (layout.outbox(JOB, 0) / READY).is_file() and not scans(out)    # the substrate is scanned first
    out = run(job, 0.0, 1.0)
    assert not scans(out) and any(isinstance(o, Diag) and o.name == DIAG_PRINTER_EXCHANGE
                                  and o.values["state"] == "waiting" for o in out)
    assert lab.step() == [f"scanned job {JOB} layer 0"]
    out = run(job, 1.0, 1.5)
    assert [s.layer for s in scans(out)] == [0]
    for n in (1, 2, 3):
        job.on_command(command("grant", n, n + 1), float(n))
        out = job.on_map(GridMessage(JOB, n, the_map()), float(n))
        assert (layout.outbox(JOB, n) / READY).is_file() and not scans(out)
        again = job.on_map(GridMessage(JOB, n, the_map()), float(n))          # a re-offered map is not resent
        assert "handed over already" in again[0].text and not errors(again)
        assert lab.step() == [f"printed job {JOB} layer {n}", f"scanned job {JOB} layer {n}"]
        out = run(job, n + 0.1, n + 0.6)
        assert [s.layer for s in scans(out)] == [n]
        layer_diag = [o for o in out if isinstance(o, Diag) and o.name == DIAG_PRINTER_LAYER][0]
        assert {"background_rms_nm", "rotation_deg", "shift_dy_um", "correlation"} <= set(layer_diag.values)
        assert fmt != "gwy" or layout.qa_picture(JOB, n).stat().st_size > 10_000          # the QA picture
        truth = np.load(lab.truth_path(JOB, n))
        inside = (slice(3, -3), slice(3, -3))
        assert np.sqrt(np.mean((scans(out)[0].array - truth)[inside] ** 2)) < 2.0
        assert not scans(run(job, n + 0.6, n + 0.9))                          # taken once
    assert [row[0] for row in job.print_log] == [0, 1, 2, 3]
    assert [row[0] for row in lab.print_log(JOB)] == [1, 2, 3]


def test_a_half_written_scan_is_one_error_and_is_taken_once_completed(tmp_path):
    job, lab, layout = make(tmp_path)
    job.on_command(command("start", 0, 1), 0.0)
    lab.step()
    run(job, 0.0, 0.5)
    job.on_command(command("grant", 1, 2), 1.0)
    job.on_map(GridMessage(JOB, 1, the_map()), 1.0)
    lab.step()
    scan = layout.inbox(JOB, 1) / f"layer_0001.{FORMAT}"
    whole = scan.read_bytes()
    (layout.inbox(JOB, 1) / DONE).unlink()
    scan.write_bytes(whole[:len(whole) // 2])                                 # arriving, no DONE yet
    out = run(job, 1.0, 3.0)
    assert not errors(out) and not scans(out)
    assert [o.values["state"] for o in out if isinstance(o, Diag)][-1] == "arriving"
    (layout.inbox(JOB, 1) / DONE).write_text(f"layer_0001.{FORMAT}\n")      # DONE too early: truncated
    out = run(job, 3.0, 6.0)
    bad = errors(out)
    assert len(bad) == 1 and f"layer_0001.{FORMAT}" in bad[0].message and bad[0].values["state"] == "bad_file"
    assert not scans(out)
    assert [o.level for o in out if isinstance(o, Diag)][-1] == 1             # heartbeat WARN: still waiting
    scan.write_bytes(whole)                                                   # completed later
    out = run(job, 6.0, 7.0)
    assert [s.layer for s in scans(out)] == [1] and not errors(out)


def test_a_scan_not_there_in_time_is_one_error_and_the_wait_goes_on(tmp_path):
    job, lab, layout = make(tmp_path, timeout=2.0)
    job.on_command(command("start", 0, 1), 0.0)
    out = run(job, 0.0, 6.0)
    late = errors(out)
    assert len(late) == 1 and "not complete after 2 s" in late[0].message and str(layout.inbox(JOB, 0)) in \
        late[0].message
    lab.step()
    assert [s.layer for s in scans(run(job, 6.0, 7.0))] == [0]


def test_an_unreadable_scan_json_names_the_file(tmp_path):
    job, lab, layout = make(tmp_path)
    job.on_command(command("start", 0, 1), 0.0)
    lab.step()
    (layout.inbox(JOB, 0) / "scan.json").write_text('{"flip": "diagonal"}')
    out = run(job, 0.0, 3.0)
    assert len(errors(out)) == 1 and "scan.json" in errors(out)[0].message and "flip" in errors(out)[0].message
    (layout.inbox(JOB, 0) / "scan.json").write_text(ScanMeta().to_json())
    assert [s.layer for s in scans(run(job, 3.0, 4.0))] == [0]


@pytest.mark.parametrize("where", ["after_send", "after_scan_arrived", "after_accept"])
def test_a_restarted_printer_neither_resends_nor_loses_a_scan(tmp_path, where):
    job, lab, layout = make(tmp_path)
    job.on_command(command("start", 0, 1), 0.0)
    lab.step()
    run(job, 0.0, 0.5)
    job.on_command(command("grant", 1, 2), 1.0)
    job.on_map(GridMessage(JOB, 1, the_map()), 1.0)
    ready = (layout.outbox(JOB, 1) / READY).stat().st_mtime_ns
    if where != "after_send":
        lab.step()
    if where == "after_accept":
        assert [s.layer for s in scans(run(job, 1.0, 1.5))] == [1]
    restarted, _, _ = make(tmp_path)                 # the same state and exchange directory
    out = restarted.on_command(command("start", 1, 3), 10.0)
    assert (layout.outbox(JOB, 1) / READY).stat().st_mtime_ns == ready
    out += restarted.on_map(GridMessage(JOB, 1, the_map()), 10.0)   # the controller re-offers map 1
    assert (layout.outbox(JOB, 1) / READY).stat().st_mtime_ns == ready
    if where == "after_send":
        lab.step()
    out += run(restarted, 10.0, 11.0, 0.1) + restarted.tick(16.0)
    layers = [s.layer for s in scans(out)]
    if where == "after_accept":
        assert restarted.printed == 1 and set(layers) == {1}     # re-published, not taken again
        assert all(s.republished for s in scans(out))
    else:
        assert layers.count(1) == 1 and not scans(out)[-1].republished
    assert [row[0] for row in restarted.print_log] == [0, 1]
    assert [row[0] for row in lab.print_log(JOB)] == [1]


def test_the_supervisor_waits_for_a_printer_that_waits_for_its_scan():
    options = SupervisorOptions(job_id=JOB, layers=3, layer_timeout_s=2.0, max_retries=1, settle_s=0.0)
    sup = SupervisorJob(options, 0.0)
    sup.phase, sup.deadline, sup.layer = "running", 2.0, 0
    out = []
    for k in range(60):                                  # 30 s of a scan that is not there yet, reported each 0.5 s
        t = k * 0.5
        state = "waiting" if t < 20 else "bad_file"
        out += sup.on_statuses([Status(0, DIAG_PRINTER_EXCHANGE, f"waiting ({state})", "/",
                                       {"job": JOB, "layer": "0", "state": state, "reason": "scan.gwy: truncated",
                                        "waited_s": str(t)})], t)
        out += sup.tick(t + 0.25)
    assert sup.phase == "running" and not [o for o in out if getattr(o, "command", None)]
    status = sup.status(30.0)
    assert "waiting for the substrate scan" in status["printer"] and "until a good file arrives" in status["printer"]
    out = []
    silent = options.layer_timeout_s * (options.max_retries + 1) + 1     # the printer falls silent
    for k in range(int(silent / 0.5) + 1):
        out += sup.tick(30.0 + k * 0.5)
    assert sup.phase == "failed"


def test_heartbeat_period_is_what_the_supervisor_assumes():
    assert HEARTBEAT_S < SupervisorOptions(job_id=JOB).layer_timeout_s
