"""Helpers of the fault-injection tests: run ``silc-cell`` while killing its processes, audit the result.

A :class:`CellRun` reads the cell's output line by line (the pids it prints for
every process it starts and the supervisor's progress lines), so a test can
SIGKILL one process at a chosen layer. Everything started is killed at the end
(the cell and every process of its process tree, each in its own session).
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from cell_processes import REPO, cell_cmd, descendants

GRID = (24, 24)
STARTED = re.compile(r"^silc-cell: started (\w+)_node \(pid (\d+)\)")
PROGRESS = re.compile(r"^\[supervisor\] layer\s+(\d+)/(\d+)")
RECORDER = re.compile(r"^record: recording")


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


class CellRun:
    """``silc-cell`` in a subprocess; ``on_line(run, line)`` sees every stdout line as it comes.

    ``prefix``: a command that execs the cell's (e.g. ``ip netns exec NS``: its pid is then the cell's).
    """

    def __init__(self, env: dict, *args: str, on_line: Callable[["CellRun", str], None] | None = None,
                 prefix: tuple[str, ...] = ()) -> None:
        self.pids: dict[str, int] = {}
        self.layers_seen: list[int] = []
        self.out: list[str] = []
        self.err: list[str] = []
        self.on_line = on_line
        self.proc = subprocess.Popen([*prefix, *cell_cmd(*args)], cwd=REPO, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.tree: set[int] = {self.proc.pid}
        self._threads = [threading.Thread(target=self._read, args=(self.proc.stdout, self.out, True), daemon=True),
                         threading.Thread(target=self._read, args=(self.proc.stderr, self.err, False), daemon=True)]
        for t in self._threads:
            t.start()

    def _read(self, stream, store: list[str], parse: bool) -> None:
        for line in iter(stream.readline, ""):
            store.append(line)
            if not parse:
                continue
            self.tree |= descendants(self.proc.pid)
            if m := STARTED.match(line):
                self.pids[m[1]] = int(m[2])
            elif m := PROGRESS.match(line):
                self.layers_seen.append(int(m[1]))
            if self.on_line is not None:
                self.on_line(self, line)

    def recorder_pid(self) -> int:
        for pid in descendants(self.proc.pid):
            if "msg_tools.cli record" in cmdline(pid):
                return pid
        raise AssertionError("no recorder process under the cell")

    def wait(self, timeout: float = 120.0) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            self.kill()

    def kill(self) -> None:
        """SIGKILL the cell and everything it started (each child runs in its own session)."""
        self.tree |= descendants(self.proc.pid)
        for pid in self.tree:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        for t in self._threads:
            t.join(timeout=5)

    @property
    def stdout(self) -> str:
        return "".join(self.out)

    @property
    def stderr(self) -> str:
        return "".join(self.err)


#: Seconds a layer may take before the supervisor asks for re-publication (3 requests, then it aborts).
#: A node SIGKILLed and restarted must be back within about 4 of these; under two pytest workers on
#: 2 cores a restart took longer than 4 x 2 s (test_faults_kill twice, the campaign kill test once), so
#: every test that kills or resumes a node uses 4 s.
LAYER_TIMEOUT_S = 4


def next_fault(plan: list[tuple[int, str]], fired: list[tuple[int, str]], layers_seen: list[int]) -> str | None:
    """The node of ``plan`` (``(layer, node)`` by layer) to fault now, or ``None``: the next entry's layer is
    reported, and the job has reported a layer since the last fault (``fired``: ``(layer seen, node)``), so
    the node faulted last is back."""
    if len(fired) == len(plan) or not layers_seen:
        return None
    layer, node = plan[len(fired)]
    moved_on = not fired or layers_seen[-1] > fired[-1][0]
    return node if moved_on and layers_seen[-1] >= layer else None


def cell_args(bag: Path, layers: int, seed: int, *extra: str) -> list[str]:
    return ["--test", "4", "--layers", str(layers), "--seed", str(seed), "--bag", str(bag), "--grid",
            f"{GRID[0]}x{GRID[1]}", "--layer-timeout", str(LAYER_TIMEOUT_S), "--no-report", *extra]


def print_log(bag: Path) -> np.ndarray:
    """The printer's durable print log of the job in ``bag``: rows (layer, pid, time ns)."""
    files = list((bag / "cell" / "state").glob("*.printer.npz"))
    assert len(files) == 1, files
    with np.load(files[0], allow_pickle=False) as data:
        return data["print_log"].reshape(-1, 3)


def _cell_messages(bag: Path):
    """``(key, topic, msg)`` of every message of the job's bag (all parts), read with rosbags; ``key`` is the
    part's run key (``None`` for an unsigned run)."""
    from cell_bags import read_with_rosbags
    from silc_ros.cli.cell import bag_parts
    from silc_ros.ros.bag_record import part_key
    for part in bag_parts(bag):
        if not (part / "metadata.yaml").exists():
            continue
        key = part_key(bag, part)
        for topic, _type, msg in read_with_rosbags(part):
            yield key, topic, msg


def _signed_grid(msg, key) -> tuple[int, np.ndarray] | None:
    """``(layer, array)`` of a map or scan signed with the run's key (``None``: malformed or foreign)."""
    from cell_bags import rosbags_grid
    from silc_ros.cell.messages import GridMessage, parse_label
    try:
        job, layer, auth = parse_label(msg.layout.dim[0].label)
        _job, _layer, array = rosbags_grid(msg)
    except (ValueError, IndexError, KeyError, AssertionError):
        return None
    return (layer, array) if key is None or key.grid_ok(GridMessage(job, layer, array, auth)) else None


def _signed_statuses(msg, key):
    """The statuses of a rosbags ``DiagnosticArray`` signed with the run's key, as :class:`Status`."""
    from silc_ros.cell.messages import Status
    for s in msg.status:
        status = Status(int(s.level), s.name, s.message, s.hardware_id, {kv.key: kv.value for kv in s.values})
        if key is None or key.status_ok(status):
            yield status


def assert_job_equals_simulation(bag: Path, layers: int, seed: int) -> dict:
    """Every layer printed exactly once; recorded maps and scans equal ``simulate`` bit for bit.

    Returns counts for the fault table (scans per layer, duplicates, printers that printed).
    """
    from silc_ros.cli.cell import merged_record
    from silc_ros.laws.presets import preset
    from silc_ros.loop.simulator import simulate
    from silc_ros.model.plant import PrinterConfig
    from silc_ros.ros import interface as ri

    log = print_log(bag)
    assert sorted(log[:, 0].tolist()) == list(range(1, layers + 1)), f"print log layers {log[:, 0].tolist()}"
    record = merged_record(bag, "")
    assert sorted(record.scans) == list(range(0, layers + 1)), sorted(record.scans)
    assert sorted(record.maps) == list(range(1, layers + 1)), sorted(record.maps)
    sim = simulate(preset("test4"), PrinterConfig(rows=GRID[0], cols=GRID[1], seed=seed), layers, keep_maps=True)
    for layer in range(1, layers + 1):
        np.testing.assert_array_equal(record.maps[layer], sim.pulse_widths_us[layer - 1], err_msg=f"map {layer}")
        np.testing.assert_array_equal(record.scans[layer], sim.scans_nm[layer - 1], err_msg=f"scan {layer}")
    # the independent reader: every genuine scan of a layer (re-publications included) is the same array, and
    # the bag holds every layer's map, scan, image and printer diagnostic (messages not signed with the run's
    # key, i.e. from other participants, are left out)
    scans: dict[int, list[np.ndarray]] = {}
    printed: dict[int, int] = {}
    for key, topic, msg in _cell_messages(bag):
        if topic == "/topography_scan":
            if (grid := _signed_grid(msg, key)) is not None:
                scans.setdefault(grid[0], []).append(grid[1])
        elif topic == "/diagnostics":
            for status in _signed_statuses(msg, key):
                values = status.values
                if status.name == ri.DIAG_PRINTER_LAYER and values.get("republished") == "false":
                    printed[int(values["layer"])] = printed.get(int(values["layer"]), 0) + 1
    for layer, arrays in scans.items():
        for array in arrays[1:]:
            np.testing.assert_array_equal(array, arrays[0], err_msg=f"re-published scan {layer}")
    missing = bag_missing(bag, layers)
    assert not missing, f"missing from the bag: {missing}"
    assert all(n == 1 for n in printed.values()), f"layers announced as printed more than once: {printed}"
    return {"printed_twice": int(sum(n > 1 for n in printed.values())),
            "lost": layers - len(set(log[:, 0].tolist())),
            "republished_scans": sum(len(a) - 1 for a in scans.values()),
            "printer_pids": len(set(log[:, 1].tolist())),
            "final_scan_equal": bool(np.array_equal(record.scans[layers], sim.scans_nm[-1]))}


def bag_missing(bag: Path, layers: int, namespace: str = "") -> list[str]:
    """What the job's bag lacks (read with rosbags, the cell's signed messages only): for every layer its scan
    and image (0..layers), its map and the printer's diagnostic (1..layers); the cell in ROS ``namespace``."""
    from silc_ros.cell.messages import image_fields_digest, scan_image_digest
    from silc_ros.ros import interface as ri

    scan_topic, map_topic, image_topic = (ri.topic_path(namespace, t) for t in
                                          (ri.TOPOGRAPHY_SCAN, ri.PULSE_WIDTH_MAP, ri.TOPOGRAPHY_IMAGE))

    held: set[tuple[str, int]] = set()
    images: set[str] = set()
    scans: dict[int, np.ndarray] = {}
    for key, topic, msg in _cell_messages(bag):
        if topic in (scan_topic, map_topic):
            if (grid := _signed_grid(msg, key)) is not None:
                held.add((topic, grid[0]))
                if topic == scan_topic:
                    scans.setdefault(*grid)
        elif topic == image_topic:
            images.add(image_fields_digest(msg.encoding, msg.height, msg.width, msg.step, msg.header.frame_id,
                                           msg.is_bigendian, bytes(msg.data)))
        elif topic == "/diagnostics":
            held.update(("printer", status.integer("layer")) for status in _signed_statuses(msg, key)
                        if status.name == "printer/layer")
    return [f"scan {n}" for n in range(layers + 1) if (scan_topic, n) not in held] \
        + [f"image {n}" for n in range(layers + 1) if n not in scans or scan_image_digest(scans[n]) not in images] \
        + [f"map {n}" for n in range(1, layers + 1) if (map_topic, n) not in held] \
        + [f"printer diagnostic {n}" for n in range(1, layers + 1) if ("printer", n) not in held]


def error_statuses(bag: Path) -> list[str]:
    """Every ERROR status the cell itself published in the job's bag (all parts), as ``name: message``."""
    from silc_ros.cell.messages import ERROR
    return [f"{status.name}: {status.message}" for key, topic, msg in _cell_messages(bag) if topic == "/diagnostics"
            for status in _signed_statuses(msg, key) if status.level >= ERROR]


def wait_until(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)
