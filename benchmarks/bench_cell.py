"""Benchmark of the ROS cell at 100² … 1024²: where one layer's time goes, and whole jobs end to end.

    python benchmarks/bench_cell.py [--grids 100x100,256x256,512x512,1024x1024] [--layers 25]
                                    [--rounds 5] [--messages 400] [--no-cell]

Targets (issue 16 §2): a 25-layer ``silc-cell --grid 1024x1024`` job at <= 1.0 s per layer end to
end, resident memory <= 600 MB per node, no message lost or truncated, the bag readable by rosbags;
at 100 × 100 the whole job <= 15 s and the graph overhead per layer <= 20 ms.

1. **Stages of one layer**, in process, medians of ``--rounds`` (each stage as often as the cell does
   it per layer, with the cell's own functions):

   * print: ``EjetPrinter.print_layer`` (LPV deposition); scan: ``EjetPrinter.scan``;
     update: ``LayerController.update``; metrics: the supervisor's ``compute_layer_metrics``;
   * conversions: numpy → message (``grid_to_msg`` of scan and map, ``scan_image``), message → CDR
     (``rclpy.serialization``, once per published message) and CDR → message → numpy at every
     reader (scan: controller and supervisor; map: printer and supervisor; image: supervisor);
   * tags and digests: the HMAC of every signed scan and map (made once, checked by every reader)
     and the supervisor's scan / image digests;
   * DDS transfer: one map-sized ``Float32MultiArray`` from one process to another over the cell's
     DDS profile, half the round trip of a ping-pong (the echo re-publishes the raw CDR), times the
     two hops on the layer's critical path (scan to the controller, map to the printer);
   * state write: the durable state of printer, controller and supervisor after the layer
     (atomic file, fsync);
   * record: the recorder writing the layer's scan, image and map CDR into an MCAP bag and flushing
     it (compressed as ``silc-cell --bag-compression auto`` does: zstd up to 512², none above).

2. **Cell jobs**: ``silc-cell --test 4 --layers L --seed 0 --grid G`` per grid, one after the other.
   Wall time of the job (process start to exit, report off), wall per layer, the layer period (scan
   ``n`` to scan ``n + 1`` at the recorder, median and max), peak resident memory (VmHWM) and CPU
   seconds per layer of every node (polled from ``/proc``), bag size, and the check of the bag with
   the independent ``rosbags`` reader: every scan (layers 0..L), map and image (1..L) present
   once, with every value (no message lost or truncated).

3. Recording throughput: ``--messages`` 100 × 100 float32 maps as fast as reliable delivery allows
   into ``msg-tools record`` (messages/s and MB/s that landed in the bag); ``--messages 0`` skips it.

Each graph runs on its own ROS_DOMAIN_ID with the cell's DDS profile (loopback).
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from msg_tools.dds import apply_loopback_profile  # noqa: E402

GRIDS = ((100, 100), (256, 256), (512, 512), (1024, 1024))
NODES = ("printer", "controller", "supervisor", "recorder")
TARGET_LAYER_S_1024, TARGET_RSS_MB = 1.0, 600.0
PING_ROUNDS = 15


def _env() -> dict[str, str]:
    env = dict(os.environ)
    apply_loopback_profile(env)
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randrange(1, 200))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    env.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench-cell-log-"))
    return env


def _median_ms(call: Callable[[], Any], rounds: int) -> float:
    times = []
    for _ in range(rounds):
        begin = time.perf_counter()
        call()
        times.append(time.perf_counter() - begin)
    return 1e3 * statistics.median(times)


# -- 1. stages ------------------------------------------------------------------------------------
def stage_times(shape: tuple[int, int], rounds: int, tmp: Path, ping_ms: float) -> dict[str, float]:
    """Milliseconds per layer of every stage at ``shape`` (see the module docstring)."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Image
    from std_msgs.msg import Float32MultiArray

    from msg_tools.bag_writer import BagWriter
    from silc_ros.cell.auth import CellKey, new_token
    from silc_ros.cell.durable_state import FileStore
    from silc_ros.cell.messages import scan_image_digest
    from silc_ros.cli.cell import bag_compression
    from silc_ros.laws.presets import preset
    from silc_ros.loop.simulator import build_controller
    from silc_ros.model.metrics import compute_layer_metrics
    from silc_ros.model.plant import EjetPrinter, PrinterConfig
    from silc_ros.model.references import flat_film
    from silc_ros.ros import interface as ri

    config = PrinterConfig(rows=shape[0], cols=shape[1])
    reference = flat_film(config.shape)
    key = CellKey.from_hex(new_token())
    printer = EjetPrinter(config)
    controller = build_controller(preset("test4"), config, reference)
    pulse = controller.start(printer.scan())
    previous = printer.scan()
    t: dict[str, float] = {}
    t["print"] = _median_ms(lambda: printer.print_layer(pulse), rounds)
    t["scan"] = _median_ms(printer.scan, rounds)
    scan = printer.scan()
    t["update"] = _median_ms(lambda: controller.update(scan), rounds)
    pulse, _ = controller.update(scan)
    t["metrics"] = _median_ms(lambda: compute_layer_metrics(reference, 2, previous, scan, 0.0, 1.0), rounds)

    def to_messages() -> tuple:
        return (ri.grid_to_msg(scan, "job-bench", 3, key), ri.scan_image(scan),
                ri.grid_to_msg(pulse, "job-bench", 3, key))

    def to_messages_unsigned() -> tuple:
        return ri.grid_to_msg(scan, "job-bench", 3), ri.scan_image(scan), ri.grid_to_msg(pulse, "job-bench", 3)
    scan_msg, image_msg, map_msg = to_messages()
    cdr = [serialize_message(m) for m in (scan_msg, image_msg, map_msg)]
    readers = ((cdr[0], Float32MultiArray, 2), (cdr[2], Float32MultiArray, 2), (cdr[1], Image, 1))

    def decode() -> None:
        for raw, kind, count in readers:
            for _ in range(count):
                msg = deserialize_message(raw, kind)
                if kind is Float32MultiArray:
                    ri.msg_to_grid(msg)
    t["conversions"] = _median_ms(lambda: (to_messages_unsigned(), [serialize_message(m) for m in
                                                                    (scan_msg, image_msg, map_msg)], decode()),
                                  rounds)
    grids = [ri.msg_to_grid(deserialize_message(cdr[i], Float32MultiArray)) for i in (0, 2)]

    def tags() -> None:
        key.grid_tag("job-bench", 3, scan)
        key.grid_tag("job-bench", 3, pulse)
        for grid in grids:          # every signed grid is checked by its two readers
            key.grid_ok(grid)
            key.grid_ok(grid)
        scan_image_digest(scan)
        ri.image_digest(image_msg)
    t["tags and digests"] = _median_ms(tags, rounds)
    t["DDS transfer"] = 2 * ping_ms
    stores = [FileStore(tmp / "state", role) for role in ("printer", "controller", "supervisor")]
    printer_state = {"job_id": "job-bench", "layer": 3, "topography_nm": printer.topography_nm,
                     "model_uncertainty": 0.1, "mean_increment_nm": 150.0, "config_json": "{}" * 400,
                     "print_log": np.zeros((3, 3), np.int64)}
    cstate = controller.state()
    controller_state = {"job_id": "job-bench", "layer": 3, "input_um": cstate["input_um"],
                        "previous_scan_nm": cstate["previous_scan_nm"], "map_layer": 4, "map_us": pulse,
                        "last_update_json": "{}", "config_json": "{}" * 400}
    supervisor_state = {"job_id": "job-bench", "layer": 3, "previous_scan_nm": scan, "metrics_json": "[]" * 200,
                        "error_reports_json": "[]", "seq": 5, "total_retries": 0, "done": False,
                        "config_json": "{}"}

    def save() -> None:
        for store, st in zip(stores, (printer_state, controller_state, supervisor_state)):
            store.save("job-bench", st)
    t["state write"] = _median_ms(save, rounds)
    writer = BagWriter(tmp / "stage_bag", compression=bag_compression("auto", shape), force=True)
    for name, kind in (("/s", "std_msgs/msg/Float32MultiArray"), ("/i", "sensor_msgs/msg/Image"),
                       ("/m", "std_msgs/msg/Float32MultiArray")):
        writer.add_topic(name, kind, [])

    def record() -> None:
        for name, raw in zip(("/s", "/i", "/m"), cdr):
            writer.write(name, raw, time.time_ns())
        writer.flush()
    t["record"] = _median_ms(record, rounds)
    writer.close()
    return t


ECHO = """
import sys, time
sys.path.insert(0, {repo!r})
from msg_tools.dds import apply_loopback_profile; apply_loopback_profile()
import rclpy
from std_msgs.msg import Float32MultiArray
from silc_ros.ros import interface as ri
rclpy.init(); node = rclpy.create_node("bench_echo")
pub = node.create_publisher(Float32MultiArray, "/bench/pong", ri.data_qos())
node.create_subscription(Float32MultiArray, "/bench/ping", pub.publish, ri.data_qos(), raw=True)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""


def ping_ms(shapes: list[tuple[int, int]]) -> dict[tuple[int, int], float]:
    """One-way time (ms) of one map-sized message between two processes: ping-pong round trip / 2 (median)."""
    import rclpy
    from std_msgs.msg import Float32MultiArray

    from silc_ros.ros import interface as ri
    env = _env()
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "FASTDDS_DEFAULT_PROFILES_FILE",
                                            "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                            "RMW_IMPLEMENTATION")})
    echo = subprocess.Popen([sys.executable, "-c", ECHO.format(repo=str(REPO))], env=env, start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_ping", context=context)
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    got: list[float] = []
    pub = node.create_publisher(Float32MultiArray, "/bench/ping", ri.data_qos())
    node.create_subscription(Float32MultiArray, "/bench/pong", lambda _m: got.append(time.perf_counter()),
                             ri.data_qos())
    out = {}
    try:
        deadline = time.monotonic() + 60
        while (pub.get_subscription_count() < 1 or node.count_publishers("/bench/pong") < 1) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        for _ in range(10):
            executor.spin_once(timeout_sec=0.05)
        for shape in shapes:
            arr = np.random.default_rng(0).random(shape).astype(np.float32)
            trips = []
            for i in range(PING_ROUNDS + 2):
                msg = ri.grid_to_msg(arr, "job-bench", i)
                got.clear()
                begin = time.perf_counter()
                pub.publish(msg)
                limit = time.monotonic() + 10
                while not got and time.monotonic() < limit:
                    executor.spin_once(timeout_sec=0.5)
                if got and i >= 2:
                    trips.append(got[0] - begin)
            out[shape] = 1e3 * statistics.median(trips) / 2 if trips else float("nan")
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        os.killpg(echo.pid, signal.SIGINT)
        echo.wait(timeout=20)
    return out


# -- 2. cell jobs ---------------------------------------------------------------------------------
def _role(cmdline: str) -> str | None:
    for name in ("printer", "controller", "supervisor"):
        if f"silc_ros.ros.{name}_node" in cmdline:
            return name
    return "recorder" if "msg_tools.cli record" in cmdline else None


class NodeWatch(threading.Thread):
    """Polls the children of a ``silc-cell`` process: VmHWM (MB) and CPU seconds per role (last seen)."""

    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.pid, self.stop = pid, threading.Event()
        self.rss_mb: dict[str, float] = {}
        self.cpu_s: dict[str, float] = {}
        self.tick = os.sysconf("SC_CLK_TCK")

    def run(self) -> None:
        while not self.stop.is_set():
            for entry in os.listdir("/proc"):
                if not entry.isdigit():
                    continue
                try:
                    stat = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
                    if int(stat[1]) != self.pid:
                        continue
                    role = _role(Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode())
                    status = Path(f"/proc/{entry}/status").read_text()
                except (OSError, ValueError, IndexError):
                    continue
                if role is None:
                    continue
                hwm = next((int(line.split()[1]) for line in status.splitlines() if line.startswith("VmHWM")), 0)
                self.rss_mb[role] = max(self.rss_mb.get(role, 0.0), hwm / 1024)
                cpu = (int(stat[11]) + int(stat[12])) / self.tick
                self.cpu_s[role] = max(self.cpu_s.get(role, 0.0), cpu)
            self.stop.wait(0.1)


def check_bag(bag: Path, shape: tuple[int, int], layers: int) -> str:
    """What the bag lacks or has wrong, read with rosbags ("" when every scan, map and image is complete)."""
    from rosbags.highlevel import AnyReader
    seen: dict[tuple[str, int], int] = {}
    problems = []
    images = 0
    with AnyReader([bag]) as reader:
        for connection, _stamp, raw in reader.messages():
            topic = connection.topic
            if topic not in ("/topography_scan", "/pulse_width_map", "/topography_image"):
                continue
            msg = reader.deserialize(raw, connection.msgtype)
            if topic == "/topography_image":
                images += 1
                if (msg.height, msg.width, len(msg.data)) != (shape[0], shape[1], 4 * shape[0] * shape[1]):
                    problems.append(f"an image of {msg.height}x{msg.width}, {len(msg.data)} bytes")
                continue
            fields = dict(item.split("=", 1) for item in msg.layout.dim[0].label.split(";"))
            layer = int(fields["layer"])
            seen[(topic, layer)] = seen.get((topic, layer), 0) + 1
            if len(msg.data) != shape[0] * shape[1] or not np.all(np.isfinite(msg.data)):
                problems.append(f"{topic} layer {layer}: {len(msg.data)} values")
    missing = [f"scan {n}" for n in range(layers + 1) if ("/topography_scan", n) not in seen]
    missing += [f"map {n}" for n in range(1, layers + 1) if ("/pulse_width_map", n) not in seen]
    if missing:
        problems.append("missing " + ", ".join(missing))
    if images < layers + 1:
        problems.append(f"{images} images for {layers + 1} scans")
    return "; ".join(problems)


def cell_run(tmp: Path, shape: tuple[int, int], layers: int) -> dict:
    """One ``silc-cell`` job at ``shape``: wall, periods, per-node memory and CPU, bag check."""
    from msg_tools.bag_reader import deserialize, read_bag
    from silc_ros.ros import interface as ri
    bag = tmp / f"cell{shape[0]}x{shape[1]}"
    begin = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "silc_ros.cli.cell", "--test", "4", "--layers", str(layers),
                             "--seed", "0", "--grid", f"{shape[0]}x{shape[1]}", "--bag", str(bag), "--force",
                             "--no-report"], env=_env(), cwd=REPO, stdout=subprocess.DEVNULL)
    watch = NodeWatch(proc.pid)
    watch.start()
    code = proc.wait()
    wall = time.perf_counter() - begin
    watch.stop.set()
    watch.join()
    if code != 0:
        raise RuntimeError(f"silc-cell at {shape} exited with {code}")
    times: dict[int, int] = {}
    for message in read_bag(bag, topics=["/topography_scan"]):
        times.setdefault(ri.msg_to_grid(deserialize(message)).layer, message.log_time_ns)
    periods = np.diff([times[k] for k in sorted(times)]) / 1e6
    return {"wall_s": wall, "period_ms": float(np.median(periods)), "max_period_ms": float(np.max(periods)),
            "rss_mb": watch.rss_mb, "cpu_s": watch.cpu_s, "problems": check_bag(bag, shape, layers),
            "bag_mb": sum(f.stat().st_size for f in bag.rglob("*.mcap")) / 1e6}


# -- 3. recording throughput ----------------------------------------------------------------------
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
        "from silc_ros.ros import interface as ri\n"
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


# -- output ---------------------------------------------------------------------------------------
def _grid_name(shape: tuple[int, int]) -> str:
    return f"{shape[0]}²" if shape[0] == shape[1] else f"{shape[0]}x{shape[1]}"


def print_table(title: str, header: list[str], rows: list[list[str]]) -> None:
    print(f"\n{title}\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for row in rows:
        print("| " + " | ".join(row) + " |")


def parse_grids(text: str) -> list[tuple[int, int]]:
    out = []
    for item in text.split(","):
        rows, _, cols = item.strip().partition("x")
        out.append((int(rows), int(cols or rows)))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="examples:\n  python benchmarks/bench_cell.py\n"
                                            "  python benchmarks/bench_cell.py --grids 1024x1024 --layers 5 "
                                            "--messages 0\n  python benchmarks/bench_cell.py --no-cell --rounds 9")
    parser.add_argument("--grids", type=parse_grids, default=list(GRIDS), help="comma-separated ROWSxCOLS")
    parser.add_argument("--layers", type=int, default=25, help="layers of each cell job (default 25)")
    parser.add_argument("--rounds", type=int, default=5, help="rounds per stage (medians; default 5)")
    parser.add_argument("--messages", type=int, default=400, help="recording throughput messages (0: skip)")
    parser.add_argument("--no-cell", action="store_true", help="stages only, no cell job")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args()
    grids = args.grids
    load = os.getloadavg()[0]
    print(f"silc_ros cell benchmark: grids {', '.join(_grid_name(g) for g in grids)}; {args.layers} layers; "
          f"{os.cpu_count()} CPUs, load average {load:.1f} at start")
    results: dict[str, Any] = {"load_start": load}
    with tempfile.TemporaryDirectory(prefix="bench-cell-") as tmp:
        pings = ping_ms(grids)
        stages = {g: stage_times(g, args.rounds, Path(tmp), pings[g]) for g in grids}
        names = list(next(iter(stages.values())))
        rows = [[name] + [f"{stages[g][name]:.1f}" for g in grids] for name in names]
        rows.append(["**sum of stages**"] + [f"**{sum(stages[g].values()):.0f}**" for g in grids])
        cells = {}
        if not args.no_cell:
            cells = {g: cell_run(Path(tmp), g, args.layers) for g in grids}
            rows.append(["**layer period in the cell** (median)"] + [f"**{cells[g]['period_ms']:.0f}**" for g in grids])
        print_table("Stages of one layer (ms; in process, medians; DDS: two one-way hops)",
                    ["stage"] + [_grid_name(g) for g in grids], rows)
        results["stages_ms"] = {_grid_name(g): stages[g] for g in grids}
        if cells:
            crow = [["job wall time (s)"] + [f"{cells[g]['wall_s']:.1f}" for g in grids],
                    ["wall per layer (s)"] + [f"{cells[g]['wall_s'] / args.layers:.2f}" for g in grids],
                    ["layer period median / max (ms)"]
                    + [f"{cells[g]['period_ms']:.0f} / {cells[g]['max_period_ms']:.0f}" for g in grids]]
            for node in NODES:
                crow.append([f"{node}: peak RSS MB, CPU ms per layer"] + [
                    f"{cells[g]['rss_mb'].get(node, float('nan')):.0f}, "
                    f"{1e3 * cells[g]['cpu_s'].get(node, float('nan')) / args.layers:.0f}" for g in grids])
            crow.append(["bag size (MB)"] + [f"{cells[g]['bag_mb']:.1f}" for g in grids])
            crow.append(["bag check (rosbags)"] + [cells[g]["problems"] or "complete" for g in grids])
            print_table(f"Cell jobs (silc-cell --test 4 --layers {args.layers} --seed 0, report off)",
                        ["measure"] + [_grid_name(g) for g in grids], crow)
            results["cells"] = {_grid_name(g): cells[g] for g in grids}
            big = max(grids, key=lambda g: g[0] * g[1])
            c = cells[big]
            worst_rss = max(c["rss_mb"].values())
            print(f"\nAt {_grid_name(big)}: layer period {c['period_ms'] / 1e3:.2f} s (target <= "
                  f"{TARGET_LAYER_S_1024} s at 1024²), wall per layer {c['wall_s'] / args.layers:.2f} s, "
                  f"largest node peak RSS {worst_rss:.0f} MB (target <= {TARGET_RSS_MB:.0f} MB), bag "
                  f"{c['problems'] or 'complete'}")
        if args.messages > 0:
            thr = recording_throughput(Path(tmp), args.messages, (100, 100))
            results["throughput"] = thr
            print(f"\nRecording throughput: {thr['msg_per_s']:.0f} msg/s, {thr['mb_per_s']:.1f} MB/s of 100x100 "
                  f"float32 maps, {thr['messages']} of {args.messages} recorded")
    print(f"load average at end {os.getloadavg()[0]:.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
