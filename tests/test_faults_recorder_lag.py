"""A lagging recorder never costs the bag a message: the recorder is frozen (SIGSTOP) for 3 s around a SIGKILL
of each node in turn, at a different layer each; the job ends done only with every layer's map, scan, image
and printer diagnostic in the bag (read back with rosbags), maps and scans equal to ``simulate`` bit for bit.

Without the supervisor's check of what the recorder holds, a restarted printer publishes its re-offered
scan while the frozen recorder is not (yet) matched, and writers with keep-last history overwrite what the
frozen reader has not acknowledged: the job reported done with scans, images and printer diagnostics of
several layers missing from its bag (issue #12, defect 1).
"""
from __future__ import annotations

import os
import random
import signal
import threading
import time

import pytest

from fault_helpers import CellRun, assert_job_equals_simulation, cell_args, error_statuses

LAYERS = 6
FREEZE_S = 3.0
FAULT_SEED = int(os.environ.get("SILC_FAULT_SEED", "2026"))


@pytest.mark.parametrize("target", ["printer", "controller", "supervisor"])
def test_recorder_frozen_around_a_node_kill_loses_no_message(target, ros_env, tmp_path):
    targets = ["printer", "controller", "supervisor"]
    kill_at = random.Random(f"{FAULT_SEED}-lag").sample(range(1, LAYERS - 1), 3)[targets.index(target)]
    seed = random.Random(f"{FAULT_SEED}-lag-{target}").randint(0, 99)     # a different layer for each node
    print(f"fault seed {FAULT_SEED}: recorder frozen {FREEZE_S} s, SIGKILL {target}_node after layer {kill_at} "
          f"(printer seed {seed})")
    bag = tmp_path / "bag"
    fired: list[int] = []

    def fault(run: CellRun) -> None:
        recorder = run.recorder_pid()
        os.kill(recorder, signal.SIGSTOP)
        try:
            time.sleep(0.5)
            os.kill(run.pids[target], signal.SIGKILL)
            time.sleep(FREEZE_S - 0.5)
        finally:
            os.kill(recorder, signal.SIGCONT)

    def on_line(run: CellRun, line: str) -> None:
        if not fired and run.layers_seen and run.layers_seen[-1] >= kill_at:
            fired.append(run.layers_seen[-1])
            threading.Thread(target=fault, args=(run,), daemon=True).start()

    run = CellRun(ros_env, *cell_args(bag, LAYERS, seed, "--pace", "0.1", "--max-retries", "5"), on_line=on_line)
    code = run.wait(timeout=180)
    assert fired, f"the job ended before the fault:\n{run.stdout}\n{run.stderr}"
    assert code == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    assert f"{target}_node killed by SIGKILL; restarting it" in run.stderr
    counts = assert_job_equals_simulation(bag, LAYERS, seed)     # every layer's messages are in the bag
    assert error_statuses(bag) == [], error_statuses(bag)          # recovery, not a fault
    retries = run.stderr.count("asking for re-publication")
    print(f"{target}: killed after layer {fired[0]} with the recorder frozen; {retries} re-publication requests; "
          f"{counts}")
