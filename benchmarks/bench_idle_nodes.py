"""CPU that each node of the cell takes while it waits (% of one core), against a bare rclpy node.

Every process runs alone on a ROS domain of its own, from the repository given (this one by default), with
the project's loopback DDS profile. After a settling time (start-up, the printer's and controller's numba
load) the CPU time of the process (``utime + stime`` of ``/proc/PID/stat``) is sampled over a window:

* ``bare rclpy node``: ``rclpy.spin`` of a node with nothing in it (the floor of an idle process);
* ``bare node, 10 Hz timer``: the same with one no-op timer (what one timer wake-up costs rclpy's executor);
* ``printer_node`` / ``controller_node``: configured and active, no job (they announce ``<role>/ready``);
* ``supervisor_node``: a job waiting for its printer and controller (discovery);
* ``msg-tools record``: recording the cell's topics with a status topic, nothing published.

Run: ``.venv/bin/python benchmarks/bench_idle_nodes.py [--window 10] [--settle 6] [--repo PATH]``
(``--repo`` measures another checkout, e.g. an older commit's ``git worktree``, for a before/after).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TICKS = os.sysconf("SC_CLK_TCK")

BARE = ("import rclpy, sys\nrclpy.init(); n = rclpy.create_node('bare')\n"
        "if len(sys.argv) > 1: n.create_timer(1.0 / float(sys.argv[1]), lambda: None)\n"
        "try:\n    rclpy.spin(n)\nexcept BaseException:\n    pass\n")


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def measure(name: str, argv: list[str], repo: Path, domain: int, settle_s: float, window_s: float,
            workdir: Path) -> tuple[str, float, float]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=str(repo))
    proc = subprocess.Popen(argv, cwd=workdir, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(settle_s)
        if proc.poll() is not None:
            raise SystemExit(f"bench_idle_nodes: {name} exited with {proc.returncode} while settling")
        start, t0 = cpu_s(proc.pid), time.monotonic()
        time.sleep(window_s)
        used, elapsed = cpu_s(proc.pid) - start, time.monotonic() - t0
        return name, start, 100.0 * used / elapsed
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=10.0, help="seconds of CPU sampling per process")
    parser.add_argument("--settle", type=float, default=6.0, help="seconds after the start before sampling")
    parser.add_argument("--repo", type=Path, default=REPO, help="the checkout whose nodes are measured")
    args = parser.parse_args()
    repo = args.repo.resolve()
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="bench-idle-") as tmp:
        work = Path(tmp)
        cases = [
            ("bare rclpy node", [py, "-c", BARE]),
            ("bare node, 10 Hz timer", [py, "-c", BARE, "10"]),
            ("printer_node (active, no job)", [py, "-m", "silc_ros.ros.printer_node"]),
            ("controller_node (active, no job)", [py, "-m", "silc_ros.ros.controller_node"]),
            ("supervisor_node (job in discovery)", [py, "-m", "silc_ros.ros.supervisor_node", "--ros-args",
                                                    "-p", "layers:=3"]),
            ("msg-tools record (status topic)", [py, "-m", "msg_tools.cli", "record", "-o", str(work / "bag"),
                                                "--status-topic", "/recorder_status", "/topography_scan",
                                                "/pulse_width_map", "/diagnostics"]),
        ]
        print(f"idle CPU of each process, % of one core ({args.window:g} s window after {args.settle:g} s; "
              f"repo {repo})")
        print(f"| {'process':<36} | {'CPU at start (s)':>16} | {'idle CPU (%)':>12} |")
        print(f"|{'-' * 38}|{'-' * 18}|{'-' * 14}|")
        for k, (name, argv) in enumerate(cases):
            name, start, percent = measure(name, argv, repo, 150 + k, args.settle, args.window, work)
            print(f"| {name:<36} | {start:16.2f} | {percent:12.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
