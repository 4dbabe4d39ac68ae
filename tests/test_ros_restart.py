"""Durable state: a printer SIGKILLed mid-job and restarted resumes without reprinting; supervisor failures."""
from __future__ import annotations

import json
import os
import signal

import numpy as np

from ros_cell_helpers import SMALL, node_cmd, probe, procs  # noqa: F401
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import simulate
from silc_ros.model.plant import PrinterConfig
from silc_ros.ros import interface as ri

JOB, LAYERS, KILL_AFTER = "job-restart", 8, 3


def test_printer_sigkill_restart_resumes_without_reprinting(procs, ros_domain, ros_env, tmp_path):  # noqa: F811
    state = tmp_path / "state"
    printer_cmd = node_cmd("printer_node", *SMALL, "-p", "seed:=5", "-p", f"state_dir:={state}")
    printer = procs.start(printer_cmd, ros_env)
    procs.start(node_cmd("controller_node", *SMALL, "-p", f"state_dir:={state}"), ros_env)
    with probe() as p:
        p.wait_ready("printer")
        p.wait_ready("controller")
        p.wait_matched(p.command_pub, 2)
        seq = iter(range(1, 1000))

        def grant_and_wait(layer: int, command: str = "grant") -> None:
            """Like the supervisor: grant, wait, ask for re-publication on a timeout (bounded)."""
            for _ in range(10):
                p.command(command, JOB, LAYERS, grant=layer, seq=next(seq))
                try:
                    p.spin_until(lambda: any(s.layer == layer for s in p.scans), 3, f"scan {layer}")
                    return
                except AssertionError:
                    command = "republish"
            raise AssertionError(f"no scan of layer {layer}")

        grant_and_wait(0, "start")
        for layer in range(1, KILL_AFTER + 1):
            grant_and_wait(layer)
        assert (state / f"{JOB}.printer.npz").exists()
        # the printed diagnostic follows the scan: let it arrive before the kill (else only its re-publication comes)
        p.spin_until(lambda: any(s.name == ri.DIAG_PRINTER_LAYER and s.integer("layer") == KILL_AFTER
                                 for s in p.statuses), 20, f"printer diagnostic of layer {KILL_AFTER}")
        os.killpg(printer.pid, signal.SIGKILL)
        printer.wait(timeout=10)
        # the new printer gets the job from the transient-local job commands and resumes from its state
        restarted = procs.start(printer_cmd, ros_env)
        p.spin_until(lambda: sum(s.layer == KILL_AFTER for s in p.scans) >= 2, 60, "re-published scan after restart")
        # its diagnostics writer may match this probe later than its scan writer: wait for one of them
        # (a printer idle in a job announces printer/ready)
        p.spin_until(lambda: any(s.name == ri.DIAG_PRINTER_READY and s.values.get("job") == JOB
                                 for s in p.statuses), 30, "restarted printer's diagnostics")
        for layer in range(KILL_AFTER + 1, LAYERS + 1):
            grant_and_wait(layer)
        p.spin_until(lambda: sum(s.name == ri.DIAG_PRINTER_LAYER and s.values["republished"] == "false"
                                 for s in p.statuses) >= LAYERS, 20, "printer diagnostics")
        printed = [s.integer("layer") for s in p.statuses
                   if s.name == ri.DIAG_PRINTER_LAYER and s.values["republished"] == "false"]
        assert sorted(printed) == list(range(1, LAYERS + 1)), f"layers printed: {printed}"
        resumed = [s for s in p.statuses if s.name == ri.DIAG_PRINTER_JOB and s.values["resumed"] == "true"]
        assert len(resumed) == 1 and resumed[0].integer("layer") == KILL_AFTER
        # the part equals an uninterrupted run with the same seed
        sim = simulate(preset("test4"), PrinterConfig(rows=24, cols=24, seed=5), LAYERS, keep_maps=True)
        first = {}
        for s in p.scans:
            first.setdefault(s.layer, s.array)
        for layer in range(1, LAYERS + 1):
            np.testing.assert_array_equal(first[layer], sim.scans_nm[layer - 1], err_msg=f"scan {layer}")
        for s in p.scans:   # re-published scans are the stored ones, bit for bit
            np.testing.assert_array_equal(s.array, first[s.layer])
    _code, _out, err = procs.stop(restarted)
    assert f"resumed from durable state after layer {KILL_AFTER}" in err


def test_supervisor_aborts_when_nothing_answers(procs, ros_env, tmp_path):  # noqa: F811
    summary = tmp_path / "summary.json"
    sup = procs.start(node_cmd("supervisor_node", "-p", "layers:=3", "-p", "discovery_timeout_s:=2.0",
                               "-p", f"summary_json:={summary}"), ros_env)
    code = sup.wait(timeout=60)
    _, _out, err = procs.stop(sup)
    assert code == 1
    assert "ABORT job" in err and "were not all found within 2 s" in err
    assert json.loads(summary.read_text())["outcome"] == "failed"


def test_supervisor_retries_then_aborts_on_refused_maps(procs, ros_env, tmp_path):  # noqa: F811
    # the printer's limit is below every pulse width the controller sends: every map is refused
    procs.start(node_cmd("printer_node", *SMALL, "-p", "max_pulse_us:=100.0"), ros_env)
    procs.start(node_cmd("controller_node", *SMALL), ros_env)
    sup = procs.start(node_cmd("supervisor_node", "-p", "layers:=3", "-p", "layer_timeout_s:=1.0",
                               "-p", "max_retries:=2"), ros_env)
    code = sup.wait(timeout=90)
    _, _out, err = procs.stop(sup)
    assert code == 1, err
    assert "retry 1/2" in err and "retry 2/2" in err
    assert "ABORT job" in err and "no scan, printer diagnostic, controller diagnostic of layer 1" in err
    assert "refused map" in err          # the printer's ERROR diagnostics are reported by the supervisor
