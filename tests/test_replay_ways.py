"""The three ways a ROS user replays a cell bag, run exactly as docs/ros_cell.md writes them.

1. scans → a fresh controller (it takes the job from the substrate scan's identity label),
2. maps → a fresh printer (it takes the job from the layer-1 map's label),
3. the whole job → a fresh printer and controller (every input of the cell: job commands, maps, scans).

Each command line is asserted to appear verbatim in the docs and then run (``shlex.split``, from
the repository root). What the fresh nodes publish is collected by an in-process node and
compared with the bag, bit for bit.
"""
from __future__ import annotations

import shlex
import subprocess
import time
from typing import Any

import numpy as np
import pytest

from cell_processes import REPO
from silc_ros.ros import interface as ri
from silc_ros.ros.bag_record import read_cell_bag

BAG = "bags/test4_seed0"
CONTROLLER = ".venv/bin/controller_node --ros-args -p preset:=test4"
PRINTER = ".venv/bin/printer_node --ros-args -p seed:=0"
PLAY_SCANS = f".venv/bin/msg-tools play {BAG} --topics /topography_scan --wait-for-subscribers 1"
PLAY_MAPS = f".venv/bin/msg-tools play {BAG} --topics /pulse_width_map --wait-for-subscribers 1"
PLAY_ALL = f".venv/bin/msg-tools play {BAG} --topics /job_command /pulse_width_map /topography_scan " \
           "--wait-for-subscribers 1"
# the whole bag: the fresh nodes live in /replay (their outputs), their inputs are the bag's topics
REPLAY_PRINTER = ".venv/bin/printer_node --ros-args -r __ns:=/replay -r pulse_width_map:=/pulse_width_map " \
                 "-r job_command:=/job_command -p seed:=0"
REPLAY_CONTROLLER = ".venv/bin/controller_node --ros-args -r __ns:=/replay -r topography_scan:=/topography_scan " \
                    "-r job_command:=/job_command -p preset:=test4"
DOCS = (REPO / "docs" / "ros_cell.md").read_text()


class Collector:
    """Every copy of every map / scan per layer, and the diagnostics with their stamps (ns)."""

    def __init__(self, topics: tuple[str, ...], diagnostics: str, hardware_id: str | None = None) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float32MultiArray

        from msg_tools.dds import apply_loopback_profile
        apply_loopback_profile()
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("replay_collector", context=self.context)
        self.grids: dict[str, dict[int, list[np.ndarray]]] = {topic: {} for topic in topics}
        self.statuses: list[tuple[int, Any]] = []
        self.hardware_id = hardware_id
        self.subscriptions = [self.node.create_subscription(Float32MultiArray, topic,
                                                            lambda m, t=topic: self._grid(t, m), ri.data_qos())
                              for topic in topics]
        self.node.create_subscription(DiagnosticArray, diagnostics, self._diagnostics, ri.data_qos())
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _grid(self, topic: str, msg: Any) -> None:
        grid = ri.msg_to_grid(msg)
        self.grids[topic].setdefault(grid.layer, []).append(grid.array.copy())

    def _diagnostics(self, msg: Any) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        self.statuses += [(stamp, status) for status in ri.statuses(msg)
                          if self.hardware_id is None or status.hardware_id == self.hardware_id]

    def wait_matched(self) -> None:
        """Until every grid subscription matched a publisher (the fresh node's), so nothing it says is missed."""
        self.spin_until(lambda: all(sub.get_publisher_count() >= 1 for sub in self.subscriptions), 60,
                        "the node's publishers")

    def spin_until(self, done, timeout_s: float, what) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            assert time.monotonic() < deadline, f"timed out waiting for {what() if callable(what) else what}"
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy
        self.executor.shutdown(timeout_sec=0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def collector(ros_domain):
    made = []

    def make(*topics: str, diagnostics: str = "/diagnostics", hardware_id: str | None = None) -> Collector:
        made.append(Collector(topics, diagnostics, hardware_id))
        return made[-1]
    yield make
    for c in made:
        c.close()


def start(procs: list, line: str, env: dict) -> subprocess.Popen:
    assert line in DOCS, f"docs/ros_cell.md no longer shows: {line}"
    proc = subprocess.Popen(shlex.split(line), cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    procs.append(proc)
    return proc


@pytest.fixture
def procs():
    started: list[subprocess.Popen] = []
    yield started
    for proc in started:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def node_output(nodes: list[subprocess.Popen]) -> str:
    """What the nodes printed so far (stopped first), for a failure message."""
    out = []
    for proc in nodes:
        proc.terminate()
        out.append(proc.communicate(timeout=20)[0])
    return "node output:\n" + "\n".join(out)


def play(procs: list, line: str, env: dict, collector: Collector) -> str:
    player = start(procs, line, env)
    collector.spin_until(lambda: player.poll() is not None, 120, "msg-tools play")
    out = player.stdout.read()
    assert player.returncode == 0, out
    return out


RECORD = read_cell_bag(REPO / BAG)


def test_scans_into_a_fresh_controller(procs, collector, ros_env):
    seen = collector(f"/{ri.PULSE_WIDTH_MAP}")
    controller = start(procs, CONTROLLER, ros_env)
    seen.wait_matched()
    out = play(procs, PLAY_SCANS, ros_env, seen)
    assert "published 26 messages" in out
    maps = seen.grids[f"/{ri.PULSE_WIDTH_MAP}"]
    seen.spin_until(lambda: len(maps) >= 26, 60, "maps 1..26")
    assert sorted(maps) == list(range(1, 27))    # the layer count is not in the scans: one map after the last
    for layer in range(1, 26):
        for array in maps[layer]:
            np.testing.assert_array_equal(array, RECORD.maps[layer], err_msg=f"map {layer}")
    assert controller.poll() is None


def test_maps_into_a_fresh_printer(procs, collector, ros_env):
    seen = collector(f"/{ri.TOPOGRAPHY_SCAN}")
    printer = start(procs, PRINTER, ros_env)
    seen.wait_matched()
    play(procs, PLAY_MAPS, ros_env, seen)
    scans = seen.grids[f"/{ri.TOPOGRAPHY_SCAN}"]
    seen.spin_until(lambda: len(scans) >= 26, 60, "scans 0..25")
    assert sorted(scans) == list(range(26))
    for layer in range(26):
        for array in scans[layer]:
            np.testing.assert_array_equal(array, RECORD.scans[layer], err_msg=f"scan {layer}")
    assert printer.poll() is None


def test_the_whole_bag_into_a_fresh_printer_and_controller(procs, collector, ros_env):
    """The job's inputs are played; the fresh printer takes the played job commands and maps, the fresh
    controller the played job commands and scans, and each publishes under /replay what it recorded.

    (Every topic, ``msg-tools play BAG``, cannot wait for subscribers: diagnostics, images and the
    reference have none. Then the nodes must discover the player within the ~2 s the bag records
    before the job's start; on a loaded machine they sometimes do not and miss the substrate scan,
    so it is documented, not tested.)
    """
    # diagnostics go to the absolute /diagnostics; the fresh nodes' statuses carry their namespace as hardware_id
    seen = collector("/replay/pulse_width_map", "/replay/topography_scan", hardware_id="/replay")
    nodes = [start(procs, REPLAY_PRINTER, ros_env), start(procs, REPLAY_CONTROLLER, ros_env)]
    seen.wait_matched()     # both nodes are up: their subscriptions to the bag's topics exist
    seen.spin_until(lambda: seen.node.count_subscribers("/job_command") >= len(nodes), 60, "subscribers")
    play(procs, PLAY_ALL, ros_env, seen)
    maps, scans = seen.grids["/replay/pulse_width_map"], seen.grids["/replay/topography_scan"]
    seen.spin_until(lambda: len(maps) >= 25 and len(scans) >= 26, 60,
                    lambda: f"maps 1..25 and scans 0..25; got maps {sorted(maps)}, scans {sorted(scans)}; the nodes "
                            f"said {[(s.name, s.message) for _, s in seen.statuses if s.level >= ri.WARN]}; "
                            f"{node_output(procs[:2])}")
    assert sorted(maps) == list(range(1, 26)) and sorted(scans) == list(range(26))
    for store, recorded, what in ((maps, RECORD.maps, "map"), (scans, RECORD.scans, "scan")):
        for layer, copies in store.items():
            for array in copies:
                np.testing.assert_array_equal(array, recorded[layer], err_msg=f"{what} {layer}")
    printed = {s.integer("layer"): s.number("model_uncertainty") for _, s in seen.statuses
               if s.name == ri.DIAG_PRINTER_LAYER}
    assert printed == RECORD.model_uncertainty
    assert not [s for _, s in seen.statuses if s.level >= ri.ERROR], "a node refused a played message"
    assert all(node.poll() is None for node in nodes)
