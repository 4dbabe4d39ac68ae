"""Bags that survive faults: SIGINT/SIGTERM finalise the bag, a SIGKILLed recorder leaves a bag that
``msg-tools info`` calls incomplete and ``msg-tools reindex`` completes, ``silc-cell --resume`` continues
the job, and a bag directory is never silently overwritten.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess

import pytest

from cell_bags import read_with_rosbags
from cell_processes import REPO, cell_cmd
from fault_helpers import LAYER_TIMEOUT_S, CellRun, assert_job_equals_simulation, cell_args, print_log
from msg_tools.bag_reader import find_mcap_file, has_footer
from msg_tools_helpers import cli_cmd

LAYERS = 10


def _msg_tools(env, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(cli_cmd(*args), cwd=REPO, env=env, capture_output=True, text=True, timeout=60)


def _signal_at(layer: int, sig: int, target: str = "cell"):
    sent: list[int] = []

    def on_line(run: CellRun, line: str) -> None:
        if not sent and run.layers_seen and run.layers_seen[-1] >= layer:
            pid = run.proc.pid if target == "cell" else run.recorder_pid()
            os.kill(pid, sig)
            sent.append(run.layers_seen[-1])
    return on_line, sent


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_finalises_the_bag_and_resume_completes_the_job(sig, ros_env, tmp_path):
    bag = tmp_path / "bag"
    on_line, sent = _signal_at(3, sig)
    run = CellRun(ros_env, *cell_args(bag, LAYERS, 7, "--pace", "0.2"), on_line=on_line)
    code = run.wait(timeout=120)
    assert sent and code == 130, f"{code}\n{run.stdout}\n{run.stderr}"
    assert f"silc-cell --resume {bag}" in run.stdout
    assert has_footer(find_mcap_file(bag)), "the interrupted bag was not finalised"
    info = _msg_tools(ros_env, "info", str(bag))
    assert info.returncode == 0 and "Status:            complete" in info.stdout, info.stdout
    first_part = len(read_with_rosbags(bag))
    assert first_part > 0
    printed_before = sorted(print_log(bag)[:, 0].tolist())
    assert printed_before and len(printed_before) < LAYERS
    if sig == signal.SIGINT:
        return   # resuming is the same for both signals: do it once
    resumed = CellRun(ros_env, "--resume", str(bag), "--layer-timeout", str(LAYER_TIMEOUT_S))
    code = resumed.wait(timeout=120)
    assert code == 0, f"stdout:\n{resumed.stdout}\nstderr:\n{resumed.stderr}"
    assert f"resuming at layer {printed_before[-1] + 1}" in resumed.stdout or \
        f"resuming at layer {printed_before[-1]}" in resumed.stdout, resumed.stdout
    assert (bag / "resume_1" / "metadata.yaml").exists()
    assert_job_equals_simulation(bag, LAYERS, 7)
    summary = json.loads((bag / "cell" / "summary.json").read_text())
    assert summary["outcome"] == "done" and summary["completed_layers"] == LAYERS
    assert [m["layer"] for m in summary["metrics"]] == list(range(1, LAYERS + 1))


def test_recorder_sigkill_mid_job_reindex_and_resume(ros_env, tmp_path):
    bag = tmp_path / "bag"
    on_line, sent = _signal_at(6, signal.SIGKILL, target="recorder")
    run = CellRun(ros_env, *cell_args(bag, LAYERS, 11, "--pace", "0.3"), on_line=on_line)
    code = run.wait(timeout=120)
    assert sent and code == 1, f"{code}\n{run.stdout}\n{run.stderr}"
    assert "recorder exited early with code -9; stopping the job" in run.stderr
    mcap = find_mcap_file(bag)
    assert not has_footer(mcap)
    info = _msg_tools(ros_env, "info", str(bag))
    assert info.returncode == 0 and "INCOMPLETE" in info.stdout and "msg-tools reindex" in info.stdout, info.stdout
    fixed = _msg_tools(ros_env, "reindex", str(bag))
    assert fixed.returncode == 0 and "recovered" in fixed.stdout, fixed.stdout + fixed.stderr
    info = _msg_tools(ros_env, "info", str(bag))
    assert "Status:            complete" in info.stdout and "Warning" not in info.stdout, info.stdout
    recovered = read_with_rosbags(bag)          # readable by the independent reader, summary and all
    scans = sorted({m.layout.dim[0].label for t, _, m in recovered if t == "/topography_scan"})
    assert scans, "no scan survived in the complete chunks"
    print(f"recorder killed after layer {sent[0]}: {len(recovered)} messages, {len(scans)} scans recovered")
    resumed = CellRun(ros_env, "--resume", str(bag), "--layer-timeout", str(LAYER_TIMEOUT_S))
    assert resumed.wait(timeout=120) == 0, f"stdout:\n{resumed.stdout}\nstderr:\n{resumed.stderr}"
    log = print_log(bag)
    assert sorted(log[:, 0].tolist()) == list(range(1, LAYERS + 1))     # exactly once across both runs
    summary = json.loads((bag / "cell" / "summary.json").read_text())
    assert summary["completed_layers"] == LAYERS


def test_existing_bag_directory_is_never_overwritten(ros_env, tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "keep.txt").write_text("precious")
    res = subprocess.run(cell_cmd(*cell_args(bag, 2, 0)), cwd=REPO, env=ros_env, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and "exists and is not empty (use --force" in res.stderr
    assert (bag / "keep.txt").read_text() == "precious" and sorted(p.name for p in bag.iterdir()) == ["keep.txt"]
    missing = subprocess.run(cell_cmd("--resume", str(tmp_path / "nothing")), cwd=REPO, env=ros_env,
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "cannot resume" in missing.stderr
