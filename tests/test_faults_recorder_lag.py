"""A lagging recorder never costs the bag a message: in one job, the recorder is frozen (SIGSTOP) for 3 s around
a SIGKILL of each node in turn (printer, controller, supervisor, in a seeded order), at a different layer each;
the job ends done only with every layer's map, scan, image and printer diagnostic in the bag (read back with
rosbags), maps and scans equal to ``simulate`` bit for bit.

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

from fault_helpers import CellRun, assert_job_equals_simulation, cell_args, error_statuses, next_fault

LAYERS = 9
FREEZE_S = 3.0
TARGETS = ("printer", "controller", "supervisor")
FAULT_SEED = int(os.environ.get("SILC_FAULT_SEED", "2026"))


def test_recorder_frozen_around_each_node_kill_loses_no_message(ros_env, tmp_path):
    rng = random.Random(f"{FAULT_SEED}-lag")
    plan = list(zip(sorted(rng.sample(range(1, LAYERS - 3), len(TARGETS))), rng.sample(TARGETS, len(TARGETS))))
    seed = rng.randint(0, 99)
    print(f"fault seed {FAULT_SEED}: recorder frozen {FREEZE_S} s around a SIGKILL of "
          + ", ".join(f"{node}_node after layer {layer}" for layer, node in plan) + f" (printer seed {seed})")
    bag = tmp_path / "bag"
    fired: list[tuple[int, str]] = []
    episode: list[threading.Thread] = []

    def fault(run: CellRun, target: str) -> None:
        recorder = run.recorder_pid()
        os.kill(recorder, signal.SIGSTOP)
        try:
            time.sleep(0.5)
            os.kill(run.pids[target], signal.SIGKILL)
            time.sleep(FREEZE_S - 0.5)
        finally:
            os.kill(recorder, signal.SIGCONT)

    def on_line(run: CellRun, line: str) -> None:
        # the next episode once the last one is over (its freeze lifted) and the next is due
        if episode and episode[-1].is_alive():
            return
        if (node := next_fault(plan, fired, run.layers_seen)) is not None:
            fired.append((run.layers_seen[-1], node))
            episode.append(threading.Thread(target=fault, args=(run, node), daemon=True))
            episode[-1].start()

    run = CellRun(ros_env, *cell_args(bag, LAYERS, seed, "--pace", "0.1", "--max-retries", "5"), on_line=on_line)
    code = run.wait(timeout=240)
    assert len(fired) == len(plan), f"the job ended after the faults {fired} of {plan}:\n{run.stdout}\n{run.stderr}"
    assert code == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    for node in TARGETS:
        assert f"{node}_node killed by SIGKILL; restarting it" in run.stderr, (node, run.stderr)
    counts = assert_job_equals_simulation(bag, LAYERS, seed)     # every layer's messages are in the bag
    assert error_statuses(bag) == [], error_statuses(bag)          # recovery, not a fault
    retries = run.stderr.count("asking for re-publication")
    print(f"killed {fired} with the recorder frozen; {retries} re-publication requests; {counts}")
