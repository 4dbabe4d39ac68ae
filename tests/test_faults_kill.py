"""Fault injection: SIGKILL each node of a real cell job once, each at its own random layer; the cell restarts it.

One job, three kills (printer, controller, supervisor, in a seeded random order at seeded random layers,
each after the node killed before it is back and the job has moved on). The job completes, every layer
is printed exactly once (the printer's durable print log and its per-layer diagnostics in the bag), and
every recorded map and scan, the final topography scan included, equals an uninterrupted ``simulate``
run with the same seed bit for bit. Normal recovery publishes no ERROR diagnostic (a restarted
controller's re-offered map is WARN at most).
"""
from __future__ import annotations

import os
import random
import re
import signal

from fault_helpers import CellRun, assert_job_equals_simulation, cell_args, error_statuses, next_fault

LAYERS = 10
TARGETS = ("printer", "controller", "supervisor")
FAULT_SEED = int(os.environ.get("SILC_FAULT_SEED", "2026"))


def test_sigkill_of_each_node_mid_job_is_restarted_and_job_equals_uninterrupted(ros_env, tmp_path):
    rng = random.Random(f"{FAULT_SEED}-kill")
    order = rng.sample(TARGETS, len(TARGETS))
    plan = list(zip(sorted(rng.sample(range(2, LAYERS - 2), len(TARGETS))), order))   # (layer, node), by layer
    seed = rng.randint(0, 99)
    print(f"fault seed {FAULT_SEED}: SIGKILL " + ", ".join(f"{node}_node at layer {layer}" for layer, node in plan)
          + f" (printer seed {seed})")
    bag = tmp_path / "bag"
    killed: list[tuple[int, str]] = []

    def on_line(run: CellRun, line: str) -> None:
        if (node := next_fault(plan, killed, run.layers_seen)) is not None:
            os.kill(run.pids[node], signal.SIGKILL)
            killed.append((run.layers_seen[-1], node))

    run = CellRun(ros_env, *cell_args(bag, LAYERS, seed, "--pace", "0.15"), on_line=on_line)
    code = run.wait(timeout=240)
    assert len(killed) == len(plan), f"the job ended after the kills {killed} of {plan}:\n{run.stdout}\n{run.stderr}"
    assert code == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    restarted = re.search(r"; restarted ([^;]+);", run.stdout)
    assert restarted, run.stdout
    for node in TARGETS:
        assert f"{node}_node killed by SIGKILL; restarting it" in run.stderr, (node, run.stderr)
        assert f"{node} 1x" in restarted[1].split(", "), (node, restarted[1])
    counts = assert_job_equals_simulation(bag, LAYERS, seed)
    # normal recovery (a restart, its re-offered map or scan, a duplicate) is no fault: no ERROR diagnostic
    assert error_statuses(bag) == [], error_statuses(bag)
    print(f"killed {killed}; {counts}")
    assert counts["printer_pids"] == 2      # layers before and after the printer's kill came from two processes
