"""Benchmark of the ROS cell: job wall time, per-layer graph overhead, recording throughput.

    python benchmarks/bench_cell.py [--runs 3] [--grid 100x100] [--layers 25] [--messages 400]

1. ``silc-cell --test 4`` end to end (process starts, discovery, 25 layers, bag
   finalised, PNG report), wall time per run (target <= 15 s).
2. Per-layer graph overhead: the period between consecutive scans in the bag
   (recorder receive times) minus the core work of one layer measured in process
   (print + scan + controller update, as ``simulate`` does it): what DDS, the
   message conversions, the durable-state writes and the supervisor's gate add
   (target <= 20 ms at 100x100).
3. Recording throughput: a publisher sends ``--messages`` 100x100 float32 maps
   as fast as reliable delivery allows to ``msg-tools record``; messages/s and
   MB/s of what landed in the bag.
Each graph runs on its own ROS_DOMAIN_ID, DDS on loopback.
"""
from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from msg_tools.dds import apply_loopback_profile  # noqa: E402


def _env() -> dict[str, str]:
    env = dict(os.environ)
    apply_loopback_profile(env)
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randrange(1, 200))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    env.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench-cell-log-"))
    return env


def core_layer_ms(rows: int, cols: int, layers: int) -> float:
    """In-process time of one layer of the core loop (printer + scan + controller update)."""
    from silc_ros.laws.presets import preset
    from silc_ros.loop.simulator import simulate
    from silc_ros.model.plant import PrinterConfig
    simulate(preset("test4"), PrinterConfig(rows=rows, cols=cols), 2)
    begin = time.perf_counter()
    simulate(preset("test4"), PrinterConfig(rows=rows, cols=cols), layers)
    return 1e3 * (time.perf_counter() - begin) / layers


def cell_run(tmp: Path, index: int, grid: str, layers: int) -> dict:
    from msg_tools.bag_reader import read_bag
    from silc_ros.ros.bag_record import read_cell_bag
    bag = tmp / f"cell{index}"
    begin = time.perf_counter()
    subprocess.run([sys.executable, "-m", "silc_ros.cli.cell", "--test", "4", "--layers", str(layers), "--seed", "0",
                    "--grid", grid, "--bag", str(bag), "--force"], env=_env(), cwd=REPO, check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - begin
    times = {}
    from msg_tools.bag_reader import deserialize
    from silc_ros.ros import interface as ri
    for message in read_bag(bag, topics=["/topography_scan"]):
        times.setdefault(ri.msg_to_grid(deserialize(message)).layer, message.log_time_ns)
    periods = np.diff([times[k] for k in sorted(times)]) / 1e6
    record = read_cell_bag(bag)
    update = np.array([record.update_ms[k] for k in sorted(record.update_ms)])
    return {"wall_s": wall, "period_ms": float(np.median(periods)), "update_ms": float(np.median(update)),
            "bag_mb": sum(f.stat().st_size for f in bag.iterdir()) / 1e6}


def recording_throughput(tmp: Path, count: int, shape: tuple[int, int]) -> dict:
    env = _env()
    bag = tmp / "throughput"
    rec = subprocess.Popen([sys.executable, "-m", "msg_tools.cli", "record", "-o", str(bag), "/bench/map"],
                           env=env, cwd=REPO, stdout=subprocess.DEVNULL, start_new_session=True)
    code = (
        "import sys, time, numpy as np\n"
        "from msg_tools.dds import apply_loopback_profile; apply_loopback_profile()\n"
        "import rclpy\nfrom rclpy.duration import Duration\n"
        "from std_msgs.msg import Float32MultiArray\n"
        "from silc_ros import ros_interface as ri\n"
        "rclpy.init(); node = rclpy.create_node('bench_pub')\n"
        "pub = node.create_publisher(Float32MultiArray, '/bench/map', ri.data_qos())\n"
        "deadline = time.time() + 30\n"
        "while pub.get_subscription_count() < 1 and time.time() < deadline: time.sleep(0.05)\n"
        "time.sleep(0.5)\n"
        f"arr = np.random.default_rng(0).random({shape}).astype(np.float32)\n"
        f"for i in range({count}):\n"
        "    pub.publish(ri.grid_to_msg(arr, 'bench', i))\n"
        "    if i % 8 == 7: pub.wait_for_all_acked(Duration(seconds=5))\n"
        "pub.wait_for_all_acked(Duration(seconds=10))\n"
        "node.destroy_node(); rclpy.shutdown()\n")
    try:
        subprocess.run([sys.executable, "-c", code], env=env, cwd=REPO, check=True, timeout=300)
        time.sleep(1.0)
    finally:
        if rec.poll() is None:
            os.killpg(rec.pid, signal.SIGINT)
        rec.wait(timeout=30)
    from msg_tools.bag_reader import read_bag
    stamps = [m.log_time_ns for m in read_bag(bag)]
    span = (max(stamps) - min(stamps)) / 1e9
    payload = shape[0] * shape[1] * 4
    return {"messages": len(stamps), "msg_per_s": (len(stamps) - 1) / span,
            "mb_per_s": (len(stamps) - 1) * payload / span / 1e6}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--grid", default="100x100")
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--messages", type=int, default=400)
    args = parser.parse_args()
    rows, cols = (int(v) for v in args.grid.split("x"))
    core = core_layer_ms(rows, cols, args.layers)
    with tempfile.TemporaryDirectory(prefix="bench-cell-") as tmp:
        runs = [cell_run(Path(tmp), i, args.grid, args.layers) for i in range(args.runs)]
        throughput = recording_throughput(Path(tmp), args.messages, (rows, cols))
    walls = [r["wall_s"] for r in runs]
    period = statistics.median(r["period_ms"] for r in runs)
    update = statistics.median(r["update_ms"] for r in runs)
    rows_out = [
        ("cell job wall time (median of runs)", f"{statistics.median(walls):.2f} s",
         f"min {min(walls):.2f} s, max {max(walls):.2f} s; target <= 15 s"),
        ("layer period in the cell (median)", f"{period:.2f} ms", "scan n -> scan n+1 at the recorder"),
        ("controller update_ms (median)", f"{update:.2f} ms", "reported by controller_node"),
        ("core layer in process", f"{core:.2f} ms", "print + scan + update, as simulate does it"),
        ("graph overhead per layer", f"{period - core:.2f} ms", "period - core layer; target <= 20 ms"),
        ("bag size", f"{statistics.median(r['bag_mb'] for r in runs):.2f} MB", f"{args.layers} layers, zstd"),
        ("recording throughput", f"{throughput['msg_per_s']:.0f} msg/s",
         f"{throughput['mb_per_s']:.1f} MB/s of {rows}x{cols} float32 maps, {throughput['messages']} recorded"),
    ]
    print(f"\nsilc_ros cell benchmark ({args.grid}, {args.layers} layers, {args.runs} runs, {os.cpu_count()} cores)")
    width = max(len(r[0]) for r in rows_out)
    for name, value, note in rows_out:
        print(f"  {name:<{width}}  {value:>12}  {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
