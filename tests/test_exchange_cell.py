"""A real cell job on the file exchange (``silc-cell --backend exchange``) with the virtual lab, on real processes.

The virtual lab (``silc-virtual-lab``, a process of its own) plays the printer PC and the AFM and
writes Gwyddion files. The job completes; every layer is printed once by the lab and its scan
published once by the printer; the bag holds every layer and replays. Faults: SIGKILL of the
printer node, of the virtual lab and of the whole cell (then ``--resume``) mid-job, and a scan
file that arrives half-written and is completed later, lose nothing and print nothing twice;
the half-written file is one ERROR diagnostic naming it.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from cell_processes import REPO
from fault_helpers import CellRun, bag_missing, cell_args, error_statuses, wait_until

pytestmark = pytest.mark.dds

LAYERS = 5
AFM = ("--afm-pixels", "128", "--field-scale", "1.6", "--poll-s", "0.05")


class Lab:
    """``silc-virtual-lab`` in a subprocess (its output lines kept), restartable after a kill."""

    def __init__(self, env: dict, exchange, seed: int, *extra: str) -> None:
        self.env, self.args = env, [sys.executable, "-m", "silc_ros.cli.virtual_lab", "--exchange-dir", str(exchange),
                                    "--seed", str(seed), "--grid", "24x24", *AFM, *extra]
        self.lines: list[str] = []
        self.start()

    def start(self) -> None:
        self.proc = subprocess.Popen(self.args, cwd=REPO, env=self.env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, start_new_session=True)
        threading.Thread(target=lambda p=self.proc: [self.lines.append(ln) for ln in iter(p.stdout.readline, "")],
                         daemon=True).start()

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)

    def scanned(self) -> int:
        return sum("scanned job" in line for line in self.lines)


def lab_log(exchange) -> list[int]:
    files = list((exchange / "virtual_lab").glob("*.npz"))
    assert len(files) == 1, files
    with np.load(files[0], allow_pickle=False) as data:
        return data["print_log"].reshape(-1, 3)[:, 0].tolist()


def published_once(bag) -> dict[int, int]:
    """Layers the printer announced as scanned (not re-published), with their counts."""
    from fault_helpers import _cell_messages, _signed_statuses
    counts: dict[int, int] = {}
    for key, topic, msg in _cell_messages(bag):
        if topic == "/diagnostics":
            for status in _signed_statuses(msg, key):
                if status.name == "printer/layer" and status.values.get("republished") == "false":
                    counts[int(status.values["layer"])] = counts.get(int(status.values["layer"]), 0) + 1
    return counts


def assert_exchange_job(bag, exchange, layers: int) -> None:
    from silc_ros.cell.exchange import ExchangeLayout, read_sent_map
    from silc_ros.cli.cell import merged_record
    assert lab_log(exchange) == list(range(1, layers + 1))              # the lab printed every layer once
    assert not bag_missing(bag, layers), bag_missing(bag, layers)
    counts = published_once(bag)      # announced as scanned at most once (a restarted printer re-publishes)
    assert set(counts) <= set(range(1, layers + 1)) and all(n == 1 for n in counts.values()), counts
    record = merged_record(bag, "")
    job = next((exchange / "outbox").iterdir()).name
    for n in range(1, layers + 1):                                      # what was handed over is what was sent
        _, handed = read_sent_map(ExchangeLayout(exchange), job, n)
        np.testing.assert_array_equal(np.asarray(handed, np.float32), record.maps[n])


def test_exchange_job_with_the_virtual_lab_completes_and_replays(ros_env, tmp_path, capsys):
    bag, exchange = tmp_path / "bag", tmp_path / "exchange"
    lab = Lab(ros_env, exchange, 3)
    try:
        run = CellRun(ros_env, *cell_args(bag, LAYERS, 3, "--backend", "exchange", "--exchange-dir", str(exchange)))
        code = run.wait(timeout=150)
    finally:
        lab.kill()
    assert code == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}\nlab:\n{''.join(lab.lines)}"
    assert_exchange_job(bag, exchange, LAYERS)
    assert error_statuses(bag) == [], error_statuses(bag)
    assert len(list((exchange / "inbox").glob("*/layer_*/layer_*.gwy"))) == LAYERS + 1
    replay = subprocess.run([sys.executable, "-m", "silc_ros.cli.cell", "replay", str(bag), "--node", "controller"],
                            cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0, replay.stdout + replay.stderr
    # the printer of this bag was the (virtual) lab: no fresh printer_node reprints its scans; one line says so
    from silc_ros.cli.replay import main as replay_main
    capsys.readouterr()
    assert replay_main([str(bag), "--node", "printer"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "printed by a real printer (backend exchange" in err[0] and str(exchange) in err[0], err


def test_kills_and_a_half_written_scan_lose_nothing_and_print_nothing_twice(ros_env, tmp_path):
    """Layer 1's scan arrives half-written (with DONE) and is completed 3 s later (the printer is up: it is
    the first layer); then SIGKILL of the printer node after layer 2, of the virtual lab after layer 3, of the
    whole cell after layer 4 (then --resume)."""
    bag, exchange = tmp_path / "bag", tmp_path / "exchange"
    lab = Lab(ros_env, exchange, 5, "--half-written", "1", "--half-written-s", "3")
    done: list[str] = []

    def on_line(run: CellRun, line: str) -> None:
        seen = run.layers_seen[-1] if run.layers_seen else 0
        if seen >= 2 and "printer" not in done:
            done.append("printer")
            os.kill(run.pids["printer"], signal.SIGKILL)
        elif seen >= 3 and "lab" not in done:
            done.append("lab")
            lab.kill()
            lab.start()
        elif seen >= 4 and "cell" not in done:
            done.append("cell")
            threading.Thread(target=run.kill, daemon=True).start()

    # a restarted printer took 16 s to be back under load: more re-publication requests than the 3 of the default
    args = cell_args(bag, LAYERS, 5, "--backend", "exchange", "--exchange-dir", str(exchange), "--max-retries", "8")
    try:
        run = CellRun(ros_env, *args, on_line=on_line)
        run.wait(timeout=150)
        assert done == ["printer", "lab", "cell"], f"{done}\n{run.stdout}\n{run.stderr}"
        assert "printer_node killed by SIGKILL; restarting it" in run.stderr
        wait_until(lambda: lab.proc.poll() is None, 5, "the restarted lab")
        resumed = CellRun(ros_env, "--resume", str(bag), "--no-report")
        code = resumed.wait(timeout=150)
    finally:
        lab.kill()
    assert code == 0, f"stdout:\n{resumed.stdout}\nstderr:\n{resumed.stderr}\nlab:\n{''.join(lab.lines)}"
    assert_exchange_job(bag, exchange, LAYERS)
    errors = error_statuses(bag)
    assert len(errors) == 1 and "layer_0001.gwy" in errors[0] and "printer/exchange" in errors[0], errors
