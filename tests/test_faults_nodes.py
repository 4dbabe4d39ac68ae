"""Node-level faults: a constrained controller SIGKILLed mid-job continues bit for bit (warm start included);
a supervisor whose printer vanished retries a bounded number of times, aborts clearly, and the job
continues when printer and supervisor come back with the same job id and state.
"""
from __future__ import annotations

import os
import signal

import numpy as np

from cell_probe import probe
from cell_processes import SMALL, node_cmd, procs  # noqa: F401
from silc_ros.laws.constrained_mpc import ConstrainedDesign
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import simulate
from silc_ros.model.plant import EjetPrinter, PrinterConfig
from silc_ros.ros import interface as ri

GRID = (24, 24)


def test_constrained_controller_sigkill_restart_is_bit_identical(procs, ros_domain, ros_env, tmp_path):  # noqa: F811
    job, layers, kill_after = "job-ctl-restart", 8, 3
    weights = preset("test4").weights
    design = ConstrainedDesign(weights=weights, label="constrained")
    sim = simulate(design, PrinterConfig(rows=GRID[0], cols=GRID[1], seed=4), layers, keep_maps=True)
    substrate = None
    substrate = EjetPrinter(PrinterConfig(rows=GRID[0], cols=GRID[1], seed=4)).scan()
    floats = lambda v: "[" + ",".join(repr(float(x)) for x in v) + "]"   # noqa: E731
    cmd = node_cmd("controller_node", *SMALL, "-p", "algorithm:=silc_mpc_constrained", "-p", "preset:=''",
                   "-p", f"q:={floats(weights.q)}", "-p", f"s:={floats(weights.s)}", "-p", f"r:={floats(weights.r)}",
                   "-p", f"terminal:={weights.terminal!r}", "-p", f"state_dir:={tmp_path / 'state'}",
                   "-p", f"job_id:={job}", "-p", f"layers:={layers}")
    controller = procs.start(cmd, ros_env)
    with probe() as p:
        p.wait_matched(p.scan_pub)

        def feed(layer: int, scan: np.ndarray) -> None:
            p.retry_until(lambda: p.scan_pub.publish(ri.grid_to_msg(scan, job, layer)),
                          lambda: any(m.layer == layer + 1 for m in p.maps), f"map {layer + 1}", period=0.5)

        feed(0, substrate)
        for layer in range(1, kill_after + 1):
            feed(layer, sim.scans_nm[layer - 1])
        os.kill(controller.pid, signal.SIGKILL)
        controller.wait(timeout=10)
        restarted = procs.start(cmd, ros_env)
        # unasked, the restored controller re-offers the map it computed last
        p.spin_until(lambda: sum(m.layer == kill_after + 1 for m in p.maps) >= 2, 60, "re-offered map")
        for layer in range(kill_after + 1, layers):
            feed(layer, sim.scans_nm[layer - 1])
        first = {}
        for m in p.maps:
            first.setdefault(m.layer, m.array)
            np.testing.assert_array_equal(m.array, first[m.layer])      # re-published maps are identical
        for layer in range(1, layers + 1):
            np.testing.assert_array_equal(first[layer], sim.pulse_widths_us[layer - 1], err_msg=f"map {layer}")
    _code, _out, err = procs.stop(restarted)
    assert f"restored its checkpoint after layer {kill_after}" in err


def test_supervisor_aborts_on_a_vanished_printer_then_the_job_continues(procs, ros_env, tmp_path):  # noqa: F811
    job, layers = "job-vanished", 8
    state = tmp_path / "state"
    printer_cmd = node_cmd("printer_node", *SMALL, "-p", "seed:=9", "-p", f"state_dir:={state}")
    sup_cmd = node_cmd("supervisor_node", *SMALL, "-p", f"layers:={layers}", "-p", f"job_id:={job}", "-p",
                       f"state_dir:={state}", "-p", "layer_timeout_s:=1.0", "-p", "max_retries:=2", "-p", "pace_s:=0.3")
    printer = procs.start(printer_cmd, ros_env)
    procs.start(node_cmd("controller_node", *SMALL, "-p", f"state_dir:={state}"), ros_env)
    sup = procs.start(sup_cmd, ros_env)
    procs.wait_for_line(sup, "[supervisor] layer   2/", timeout=60)
    os.kill(printer.pid, signal.SIGKILL)
    printer.wait(timeout=10)
    code = sup.wait(timeout=60)
    _, out, err = procs.stop(sup)
    assert code == 1, err
    assert "printer_node vanished (silent for" in err and "controller_node vanished" not in err
    assert "retry 1/2" in err and "retry 2/2" in err and f"ABORT job {job}" in err
    # printer and supervisor come back: the job continues after its last completed layer
    procs.start(printer_cmd, ros_env)
    sup = procs.start(sup_cmd, ros_env)
    code = sup.wait(timeout=90)
    _, out, err = procs.stop(sup)
    assert code == 0, out + err
    assert "resuming at layer" in out and f"job {job} done: {layers}/{layers} layers" in out
    with np.load(state / f"{job}.printer.npz", allow_pickle=False) as data:
        log = data["print_log"].reshape(-1, 3)
    assert sorted(log[:, 0].tolist()) == list(range(1, layers + 1))
    sim = simulate(preset("test4"), PrinterConfig(rows=GRID[0], cols=GRID[1], seed=9), layers, keep_maps=True)
    printer = EjetPrinter(PrinterConfig(rows=GRID[0], cols=GRID[1], seed=9))
    with np.load(state / f"{job}.printer.npz", allow_pickle=False) as data:
        printer.restore(int(data["layer"]), data["topography_nm"])
    np.testing.assert_array_equal(printer.scan(), sim.scans_nm[-1])     # the final topography, scanned
