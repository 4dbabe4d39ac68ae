"""The launcher's own faults: ``silc-cell`` SIGKILLed takes its children with it; a node that exits with an
error (not by a signal) is restarted like a killed one; one cell per job directory (an OS lock), and a bag
whose recorder is alive is never reindexed.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

from cell_processes import REPO, cell_cmd, ctl_while_running, descendants
from fault_helpers import LAYER_TIMEOUT_S, CellRun, assert_job_equals_simulation, cell_args, wait_until
from msg_tools.bag_reader import find_mcap_file, has_footer
from msg_tools_helpers import cli_cmd

LAYERS = 8
#: The pace that holds a job between its layers while a test starts other cells against it (s).
HOLD_PACE_S = 60.0
#: How long the children of a SIGKILLed silc-cell may take to end before they count as orphans (s).
ORPHAN_WAIT_S = 60.0
FAULT_INJECT = REPO / "tests" / "fault_inject"


def alive(pid: int) -> bool:
    """Running (a zombie waiting for its reaper has ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_sigkill_of_silc_cell_ends_its_children_and_the_job_resumes(ros_env, tmp_path):
    bag = tmp_path / "bag"
    children: list[int] = []
    ended: list[float] = []

    def on_line(run: CellRun, line: str) -> None:
        if not children and run.layers_seen and run.layers_seen[-1] >= 3:
            children.extend(descendants(run.proc.pid) - {run.proc.pid})
            os.kill(run.proc.pid, signal.SIGKILL)
            killed_at = time.monotonic()
            # the kernel's SIGTERM (PR_SET_PDEATHSIG) ends them; the recorder first finalises its bag, which a
            # loaded machine can make slow: wait for them to end (an orphan never does), not for a time
            while any(alive(pid) for pid in children) and time.monotonic() - killed_at < ORPHAN_WAIT_S:
                time.sleep(0.01)
            ended.append(time.monotonic() - killed_at)

    run = CellRun(ros_env, *cell_args(bag, LAYERS, 5, "--pace", "0.3"), on_line=on_line)
    run.proc.wait(timeout=120)
    wait_until(lambda: bool(ended), ORPHAN_WAIT_S + 30, "the children to end")
    survivors = [pid for pid in children if alive(pid)]
    run.kill()
    assert len(children) == 4, children                       # recorder, printer, controller, supervisor
    assert not survivors, f"children alive {ended[0]:.2f} s after the SIGKILL: {survivors}"
    print(f"silc-cell SIGKILLed after layer 3: its 4 children ended {ended[0]:.2f} s later")
    # SIGTERM from the kernel (PR_SET_PDEATHSIG) lets the recorder finalise its bag; if it could not,
    # the bag is left reindexable and --resume reindexes it
    finalised = has_footer(find_mcap_file(bag))
    print(f"bag {'finalised' if finalised else 'left for reindexing'}")
    resumed = CellRun(ros_env, "--resume", str(bag), "--layer-timeout", str(LAYER_TIMEOUT_S))
    assert resumed.wait(timeout=120) == 0, f"stdout:\n{resumed.stdout}\nstderr:\n{resumed.stderr}"
    assert ("reindexed" in resumed.stdout) == (not finalised), resumed.stdout
    assert_job_equals_simulation(bag, LAYERS, 5)
    summary = json.loads((bag / "cell" / "summary.json").read_text())
    assert summary["outcome"] == "done" and summary["completed_layers"] == LAYERS


def test_nodes_exiting_with_an_error_are_restarted(ros_env, tmp_path):
    """The printer exits with code 1 after layer 2, the supervisor with code 70 after layer 4 (a crash, not
    a job outcome): each is restarted like a killed one, and the job equals ``simulate`` bit for bit."""
    bag, triggers = tmp_path / "bag", tmp_path / "exit"
    triggers.mkdir()
    faults = {"silc_ros.ros.printer_node": (1, 2), "silc_ros.ros.supervisor_node": (70, 4)}   # code, after layer
    env = dict(ros_env, PYTHONPATH=f"{FAULT_INJECT}{os.pathsep}{ros_env['PYTHONPATH']}",
               SILC_FAULT_EXIT_DIR=str(triggers),
               SILC_FAULT_EXIT=",".join(f"{module}={code}" for module, (code, _layer) in faults.items()))

    def on_line(run: CellRun, line: str) -> None:
        for module, (_code, layer) in faults.items():
            trigger, claimed = triggers / module, triggers / f"{module}.claimed"
            if run.layers_seen and run.layers_seen[-1] >= layer and not trigger.exists() and not claimed.exists():
                trigger.touch()

    run = CellRun(env, *cell_args(bag, 7, 6, "--pace", "0.15"), on_line=on_line)
    assert run.wait(timeout=150) == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    for module, (code, _layer) in faults.items():
        assert (triggers / f"{module}.claimed").exists(), f"{module}: the fault was never injected"
        node = module.rsplit(".", 1)[1]
        assert f"{node} exited with code {code}; restarting it" in run.stderr, run.stderr
    assert_job_equals_simulation(bag, 7, 6)


def test_one_cell_per_job_directory(ros_env, tmp_path):
    bag = tmp_path / "bag"
    second: list[subprocess.CompletedProcess] = []

    def on_line(run: CellRun, line: str) -> None:
        # once started, the job waits HOLD_PACE_S for each layer: the two starts below are refused while it
        # surely runs however slow they are to start; then the job is let go (ctl pace 0)
        if not second and "printer and controller found; starting" in line:
            for args in (["--resume", str(bag)], cell_args(bag, LAYERS, 8, "--force")):
                second.append(subprocess.run(cell_cmd(*args), cwd=REPO, env=ros_env, capture_output=True,
                                             text=True, timeout=60))
            let_go.append(ctl_while_running(ros_env, lambda: run.proc.poll() is None, "pace", "0"))

    let_go: list[subprocess.CompletedProcess] = []
    run = CellRun(ros_env, *cell_args(bag, LAYERS, 8, "--pace", str(HOLD_PACE_S)), on_line=on_line)
    assert run.wait(timeout=150 + LAYERS * HOLD_PACE_S) == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    assert let_go and let_go[0].returncode == 0, let_go[0].stdout + let_go[0].stderr if let_go else "no ctl pace"
    assert len(second) == 2
    for res in second:         # refused with one line naming the running cell, nothing touched
        assert res.returncode == 2, res.stdout + res.stderr
        assert res.stderr.strip() == f"silc-cell: job directory {bag} is in use by a running cell " \
                                     f"(pid {run.proc.pid}); wait for it to end or stop it first", res.stderr
    assert_job_equals_simulation(bag, LAYERS, 8)    # the first cell's job is intact
    # a part whose recorder is alive (a recorder left from elsewhere) is never reindexed
    part = bag / "resume_1"
    recorder = subprocess.Popen(cli_cmd("record", "-o", str(part), "/nothing"), cwd=REPO, env=ros_env,
                                stdout=subprocess.PIPE, text=True)
    try:
        assert "record: recording" in recorder.stdout.readline()
        res = subprocess.run(cell_cmd("--resume", str(bag)), cwd=REPO, env=ros_env, capture_output=True,
                             text=True, timeout=60)
        # the job is done, so --resume starts nothing and writes nothing (it says so) before it would look at
        # the part; a live recorder's part is never reindexed either way
        assert (res.returncode == 2 and "its recorder is still writing; nothing was reindexed" in res.stderr) or \
            (res.returncode == 0 and "is done; nothing to resume, nothing started" in res.stdout), \
            res.stdout + res.stderr
        assert not list(part.glob("*.orig")) and not has_footer(find_mcap_file(part))
    finally:
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=30)
    summary = json.loads((bag / "cell" / "summary.json").read_text())
    assert summary["outcome"] == "done"
