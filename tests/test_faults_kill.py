"""Fault injection: SIGKILL each node of a real cell job at a random layer; the cell restarts it.

The job completes, every layer is printed exactly once (the printer's durable
print log and its per-layer diagnostics in the bag), and every recorded map and
scan, the final topography scan included, equals an uninterrupted ``simulate``
run with the same seed bit for bit. Normal recovery publishes no ERROR
diagnostic (a restarted controller's re-offered map is WARN at most).
"""
from __future__ import annotations

import os
import random
import signal

import pytest

from fault_helpers import CellRun, assert_job_equals_simulation, cell_args, error_statuses

LAYERS = 10
FAULT_SEED = int(os.environ.get("SILC_FAULT_SEED", "2026"))


@pytest.mark.parametrize("target", ["printer", "controller", "supervisor"])
def test_sigkill_node_mid_job_is_restarted_and_job_equals_uninterrupted(target, ros_env, tmp_path):
    rng = random.Random(f"{FAULT_SEED}-{target}")
    kill_at, seed = rng.randint(2, LAYERS - 3), rng.randint(0, 99)
    print(f"fault seed {FAULT_SEED}: SIGKILL {target}_node once layer {kill_at} is reported (printer seed {seed})")
    bag = tmp_path / "bag"
    killed: list[int] = []

    def on_line(run: CellRun, line: str) -> None:
        if not killed and run.layers_seen and run.layers_seen[-1] >= kill_at:
            os.kill(run.pids[target], signal.SIGKILL)
            killed.append(run.layers_seen[-1])

    run = CellRun(ros_env, *cell_args(bag, LAYERS, seed, "--pace", "0.15"), on_line=on_line)
    code = run.wait(timeout=150)
    assert killed, f"the job ended before the kill:\n{run.stdout}\n{run.stderr}"
    assert code == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    assert f"{target}_node killed by SIGKILL; restarting it" in run.stderr
    assert "restarted " + target in run.stdout
    counts = assert_job_equals_simulation(bag, LAYERS, seed)
    # normal recovery (a restart, its re-offered map or scan, a duplicate) is no fault: no ERROR diagnostic
    assert error_statuses(bag) == [], error_statuses(bag)
    print(f"{target}: killed after layer {killed[0]}; {counts}")
    if target == "printer":
        assert counts["printer_pids"] == 2      # layers before and after the kill came from two processes
