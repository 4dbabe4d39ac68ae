"""Job control from a second terminal over real DDS: ``silc-cell ctl status|pause|resume|pace|abort``."""
from __future__ import annotations

import json
import subprocess
import time

from cell_processes import REPO, cell_cmd, ctl_while_running
from fault_helpers import CellRun, assert_job_equals_simulation, cell_args, wait_until

LAYERS = 8


def test_status_pause_pace_resume_leave_one_bag_and_the_same_part(ros_env, tmp_path):
    bag, seed = tmp_path / "bag", 11
    run = CellRun(ros_env, *cell_args(bag, LAYERS, seed, "--pace", "1.5"))   # ~12 s of printing
    wait_until(lambda: len(run.layers_seen) >= 1, 120, "layer 1")
    ctl = lambda env, *args: ctl_while_running(env, lambda: run.proc.poll() is None, *args)
    paused = ctl(ros_env, "pause")
    assert paused.returncode == 0 and "pausing " in paused.stdout, paused
    status = ctl(ros_env, "status")
    assert status.returncode == 0 and "state: paused" in status.stdout and "printer_node active" \
        in status.stdout, status
    held = len(run.layers_seen)
    time.sleep(3.0)                                   # longer than the 2 s layer timeout: no retry, no grant
    assert len(run.layers_seen) <= held + 1 and run.proc.poll() is None
    assert "still missing" not in "".join(run.err)
    pace = ctl(ros_env, "pace", "0.05")
    assert pace.returncode == 0 and "pace_s = 0.05 s" in pace.stdout, pace
    again = ctl(ros_env, "pause")
    assert again.returncode == 0 and "already paused" in again.stdout
    resumed = ctl(ros_env, "resume")
    assert resumed.returncode == 0 and "resumed at layer" in resumed.stdout, resumed
    assert run.wait(120) == 0, run.stderr
    assert not (bag / "resume_1").exists()            # one continuous bag
    assert_job_equals_simulation(bag, LAYERS, seed)
    refused = subprocess.run(cell_cmd("ctl", "resume", "--timeout", "3"), cwd=REPO, env=ros_env, capture_output=True,
                             text=True, timeout=600)
    assert refused.returncode == 2 and "no supervisor answered" in refused.stderr   # the cell is gone


def test_abort_ends_cleanly_and_the_job_resumes(ros_env, tmp_path):
    bag, seed = tmp_path / "bag", 12
    run = CellRun(ros_env, *cell_args(bag, LAYERS, seed, "--pace", "4"))   # the abort comes long before the end
    wait_until(lambda: len(run.layers_seen) >= 1, 120, "layer 1")
    ctl = lambda env, *args: ctl_while_running(env, lambda: run.proc.poll() is None, *args)
    status = ctl(ros_env, "status")
    assert status.returncode == 0 and "state: running" in status.stdout, status
    aborted = ctl(ros_env, "abort")
    assert aborted.returncode == 0 and "--resume" in aborted.stdout, aborted
    assert run.wait(120) == 1
    assert f"continue it with: silc-cell --resume {bag}" in run.stdout
    summary = json.loads((bag / "cell" / "summary.json").read_text())
    assert summary["outcome"] == "aborted" and 1 <= summary["completed_layers"] < LAYERS
    resumed = subprocess.run(cell_cmd("--resume", str(bag), "--pace", "0"), cwd=REPO, env=ros_env,
                             capture_output=True, text=True, timeout=180)   # a run option given again wins
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert_job_equals_simulation(bag, LAYERS, seed)
