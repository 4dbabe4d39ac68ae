"""The Foxglove bridge live: real DDS, a real cell, a real WebSocket client speaking the Foxglove protocol.

The client is ``websockets`` with the subprotocol the SDK speaks (``foxglove.sdk.v1``): it reads
``serverInfo``/``advertise``, subscribes, and decodes the binary ``Message Data`` frames (opcode 1,
subscription id, timestamp, payload). Payloads are decoded as a Foxglove client does, from the
advertised schemas: CDR with the ``ros2msg`` text (``mcap_ros2``'s decoder) and with
``rclpy.serialization``; grids from their protobuf ``FileDescriptorSet``; values as JSON.
"""
from __future__ import annotations

import asyncio
import base64
import ipaddress
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from picture_helpers import decode_grid

from cell_processes import REPO, cell_cmd, descendants
from msg_tools_helpers import procs  # noqa: F401  (fixture)

SUBPROTOCOL = "foxglove.sdk.v1"
URL = re.compile(r"ws://127\.0\.0\.1:(\d+)")
UNKNOWN = re.compile(r"Unknown channel ID: (\d+)")
CELL_TYPES = {"/job_command": "std_msgs/msg/String", "/pulse_width_map": "std_msgs/msg/Float32MultiArray",
              "/topography_scan": "std_msgs/msg/Float32MultiArray", "/topography_image": "sensor_msgs/msg/Image",
              "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
LAYERS = 8


@dataclass
class Capture:
    """What one WebSocket client saw."""

    server_info: dict = field(default_factory=dict)
    channels: dict[str, dict] = field(default_factory=dict)              # topic -> advertised channel
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)   # topic -> (log time, payload)
    subscribed: threading.Event = field(default_factory=threading.Event)

    def payloads(self, topic: str) -> list[bytes]:
        return [p for _, p in self.messages.get(topic, [])]


async def _watch(url: str, capture: Capture, want: set[str] | None, stop: threading.Event, timeout: float) -> None:
    import websockets

    by_id: dict[int, str] = {}
    deadline = time.monotonic() + timeout
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.5)
            except asyncio.TimeoutError:
                continue
            except websockets.ConnectionClosed:
                return
            if isinstance(frame, str):
                message = json.loads(frame)
                if message["op"] == "serverInfo":
                    capture.server_info = message
                elif message["op"] == "status" and (unknown := UNKNOWN.search(message["message"])):
                    # foxglove-sdk 0.30.3 can reject a subscribe sent right after the advertise
                    # ("Unknown channel ID"); a client retries
                    await asyncio.sleep(0.1)
                    channel_id = int(unknown.group(1))
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": channel_id, "channelId": channel_id}]}))
                elif message["op"] == "advertise":
                    new = [c for c in message["channels"] if want is None or c["topic"] in want]
                    for channel in new:
                        capture.channels[channel["topic"]] = channel
                        by_id[channel["id"]] = channel["topic"]
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in new]}))
                    if want is not None and want <= set(capture.channels):
                        capture.subscribed.set()
            elif frame[0] == 1:                                   # Message Data
                subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                capture.messages.setdefault(by_id[subscription], []).append((log_time, bytes(frame[13:])))


def watch(url: str, want: set[str] | None = None, stop: threading.Event | None = None,
          timeout: float = 150.0) -> Capture:
    """Connect, subscribe to every advertised channel (or those in ``want``) and collect until closed/stopped."""
    capture = Capture()
    asyncio.run(_watch(url, capture, want, stop or threading.Event(), timeout))
    return capture


def watch_in_thread(url: str, want: set[str], stop: threading.Event) -> tuple[Capture, threading.Thread]:
    """:func:`watch` in a thread: the capture fills while the test publishes; ``stop`` ends it."""
    capture = Capture()
    thread = threading.Thread(target=lambda: asyncio.run(_watch(url, capture, want, stop, 150.0)), daemon=True)
    thread.start()
    return capture, thread


def inet_sockets(pid: int) -> list[tuple[str, str, int, str]]:
    """``(protocol, local address, port, state)`` of every IPv4/IPv6 TCP/UDP socket of ``pid``."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/net/{proto}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] not in inodes:
                continue
            address, port = fields[1].split(":")
            raw = bytes.fromhex(address)
            # /proc/net prints each 32-bit word in host (little-endian) order
            packed = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            family = socket.AF_INET6 if proto.endswith("6") else socket.AF_INET
            found.append((proto, socket.inet_ntop(family, packed), int(port, 16), fields[3]))
    return found


def is_loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    return ip.is_loopback or (ip.version == 6 and ip.ipv4_mapped is not None and ip.ipv4_mapped.is_loopback)


def _read_lines(stream, lines: list[str], seen: threading.Event) -> None:
    for line in iter(stream.readline, ""):
        lines.append(line)
        if URL.search(line):
            seen.set()


def _cdr_decoder(channel: dict):
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=1, name=channel["schemaName"], encoding=channel["schemaEncoding"],
                    data=channel["schema"].encode())
    return DecoderFactory().decoder_for("cdr", schema)


def test_cell_served_live_to_a_foxglove_client(ros_env, tmp_path):
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float32MultiArray

    from silc_ros.ros import interface as ri
    from silc_ros.ros.bag_record import read_cell_bag

    bag, summary = tmp_path / "bag", tmp_path / "summary.json"
    proc = subprocess.Popen(cell_cmd("--test", "4", "--layers", str(LAYERS), "--grid", "24x24", "--pace", "0.3",
                                     "--bag", str(bag), "--summary-json", str(summary), "--foxglove", "0"),
                            cwd=REPO, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    lines: list[str] = []
    serving = threading.Event()
    threading.Thread(target=_read_lines, args=(proc.stdout, lines, serving), daemon=True).start()
    try:
        assert serving.wait(90), "".join(lines)
        port = int(URL.search(next(line for line in lines if URL.search(line))).group(1))
        bridges = [pid for pid in descendants(proc.pid) - {proc.pid}
                   if b"foxglove" in Path(f"/proc/{pid}/cmdline").read_bytes()]
        assert len(bridges) == 1
        sockets = inet_sockets(bridges[0])
        capture = watch(f"ws://127.0.0.1:{port}")           # until the cell stops the bridge
        assert proc.wait(timeout=120) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    # nothing off loopback; the server listens on 127.0.0.1:port
    assert sockets and all(is_loopback(address) for _, address, _, _ in sockets), sockets
    assert ("tcp", "127.0.0.1", port, "0A") in sockets                    # 0A = LISTEN
    assert capture.server_info["name"] == "msg-tools foxglove"
    # every cell topic as foxglove_bridge advertises it, plus the derived channels
    for topic, type_name in CELL_TYPES.items():
        channel = capture.channels[topic]
        assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == \
            ("cdr", type_name, "ros2msg")
    for topic in ("/topography_scan/grid", "/topography_image/grid", "/pulse_width_map/grid"):
        assert (capture.channels[topic]["encoding"], capture.channels[topic]["schemaName"]) == \
            ("protobuf", "foxglove.Grid")
    assert capture.channels["/diagnostics/values"]["encoding"] == "json"
    # scans: CDR decoded from the advertised schema and by rclpy, equal to the recorded bag
    record = read_cell_bag(bag)
    decode = _cdr_decoder(capture.channels["/topography_scan"])
    scans = {}
    for log_time, payload in capture.messages["/topography_scan"]:
        grid = ri.msg_to_grid(deserialize_message(payload, Float32MultiArray))
        # the identity label, signed by the cell (";auth=<tag>" after job and layer)
        assert decode(payload).layout.dim[0].label.split(";")[:2] == [f"job={grid.job_id}", f"layer={grid.layer}"]
        scans[log_time] = grid
        np.testing.assert_array_equal(grid.array, record.scans[grid.layer])
    assert {g.layer for g in scans.values()} == set(range(LAYERS + 1))
    # the heightmap channel: the same scans as foxglove.Grid cells in nm
    schema = base64.b64decode(capture.channels["/topography_scan/grid"]["schema"])
    grids = capture.messages["/topography_scan/grid"]
    assert len(grids) >= LAYERS
    for log_time, payload in grids:
        cells, message = decode_grid(schema, payload)
        assert [f.name for f in message.fields] == ["value_nm"]
        np.testing.assert_array_equal(cells, scans[log_time].array)
    # metrics: plottable values equal to the supervisor's (and to the recorded job's)
    expected = {m["layer"]: m for m in json.loads(summary.read_text())["metrics"]}
    plotted = {}
    for _, payload in capture.messages["/diagnostics/values"]:
        status = json.loads(payload).get("supervisor_metrics")
        if status:
            plotted[int(status["values"]["layer"])] = status["values"]
    assert sorted(plotted) == list(range(1, LAYERS + 1))
    for layer, values in plotted.items():
        for key in ("layer_error", "total_error", "roughness_nm", "model_uncertainty"):
            assert values[key] == expected[layer][key]
    # the cell's layout: every channel it shows was advertised; root namespace = the shipped layout
    layout = (bag / "cell" / "foxglove_layout.json").read_text()
    assert json.loads(layout) == json.loads((REPO / "config" / "foxglove_layout.json").read_text())
    shown = {path.split(".")[0] for path in re.findall(r'"(/[^"]+)"', layout)}
    assert shown and shown <= set(capture.channels), shown - set(capture.channels)


def _bridge(procs, env, *args: str) -> tuple[subprocess.Popen, int]:  # noqa: F811
    proc = procs.start([sys.executable, "-m", "msg_tools.cli", "foxglove", "--port", "0", *args], env)
    return proc, int(URL.search(procs.wait_for_line(proc, "foxglove: serving", timeout=60)).group(1))


def test_large_payloads_do_not_starve_small_topics(procs, ros_domain, ros_env):  # noqa: F811
    """A 64 KiB array flooded at 100 Hz beside a small topic at 50 Hz: every small message arrives, in order;
    the large topic is sent latest-only at <= --max-large-rate, and its newest message arrives.

    (64 KiB, not MiB: larger samples at this rate overflow Fast DDS's default 512 KiB shared-memory
    segment of the publisher, which then loses small samples too until the next heartbeat; that is
    the DDS transport's limit, not the bridge's.)"""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float32MultiArray, String

    from msg_tools.arrays import numpy_to_float32_multiarray
    from msg_tools.dds import apply_loopback_profile

    rate, small_count = 20.0, 150
    WARM_UP = serialize_message(String(data="warm-up"))  # noqa: N806
    proc, port = _bridge(procs, ros_env, "/big", "/small", "--max-large-rate", str(rate))
    apply_loopback_profile()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("flood", context=context)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    big, small = node.create_publisher(Float32MultiArray, "/big", qos), node.create_publisher(String, "/small", qos)
    stop = threading.Event()
    capture, thread = watch_in_thread(f"ws://127.0.0.1:{port}", {"/big", "/small", "/big/grid"}, stop)
    payload = np.zeros((128, 128), np.float32)
    try:
        assert capture.subscribed.wait(60), "the bridge did not advertise /big and /small"
        # warm up until both topics reach the client (DDS matching and the WebSocket subscription done)
        deadline = time.monotonic() + 60
        while not (capture.messages.get("/small") and capture.messages.get("/big")):
            assert time.monotonic() < deadline, f"nothing forwarded: {procs.stop(proc)}"
            small.publish(String(data="warm-up"))
            payload[:] = -1.0
            big.publish(numpy_to_float32_multiarray(payload, ["rows", "cols"]))
            time.sleep(0.1)
        started = time.monotonic()
        sent_big = 0
        for i in range(small_count):
            small.publish(String(data=str(i)))
            for _ in range(2):
                payload[:] = sent_big
                big.publish(numpy_to_float32_multiarray(payload, ["rows", "cols"]))
                sent_big += 1
            time.sleep(max(0.0, started + (i + 1) / 50.0 - time.monotonic()))
        elapsed = time.monotonic() - started
        deadline = time.monotonic() + 60
        while sum(p != WARM_UP for p in capture.payloads("/small")) < small_count and time.monotonic() < deadline:
            time.sleep(0.1)

        def newest_arrived(topic: str) -> bool:    # the mailbox forwards its last (newest) message too
            payloads = capture.payloads(topic)
            if not payloads:
                return False
            if topic == "/big":
                return deserialize_message(payloads[-1], Float32MultiArray).data[0] == sent_big - 1
            cells, _ = decode_grid(base64.b64decode(capture.channels["/big/grid"]["schema"]), payloads[-1])
            return bool(np.all(cells == sent_big - 1))
        while not (newest_arrived("/big") and newest_arrived("/big/grid")) and time.monotonic() < deadline + 60:
            time.sleep(0.1)
    finally:
        stop.set()
        thread.join(timeout=30)
        node.destroy_node()
        rclpy.shutdown(context=context)
    received = [deserialize_message(p, String).data for p in capture.payloads("/small")]
    assert [text for text in received if text != "warm-up"] == [str(i) for i in range(small_count)]
    bigs = [m for p in capture.payloads("/big") if (m := deserialize_message(p, Float32MultiArray)).data[0] >= 0]
    assert 1 <= len(bigs) <= int(elapsed * rate) + 3 < sent_big
    assert bigs[-1].data[0] == sent_big - 1                  # the newest always arrives
    cells, _ = decode_grid(base64.b64decode(capture.channels["/big/grid"]["schema"]),
                           capture.payloads("/big/grid")[-1])
    assert cells.shape == (128, 128) and np.all(cells == sent_big - 1)
    code, out, _ = procs.stop(proc)
    assert code == 0
    summary = next(line for line in out.splitlines() if "forwarded" in line)
    assert int(re.search(r"\((\d+) large ones superseded", summary).group(1)) > 0, summary


def test_bridge_refuses_clearly(procs, ros_env):  # noqa: F811
    bad = subprocess.run([sys.executable, "-m", "msg_tools.cli", "foxglove", "--port", "70000"], env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--port must be 0..65535" in bad.stderr and "Traceback" not in bad.stderr
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        busy = subprocess.run([sys.executable, "-m", "msg_tools.cli", "foxglove", "--port",
                               str(taken.getsockname()[1])], env=ros_env, capture_output=True, text=True, timeout=60)
    assert busy.returncode == 1 and busy.stderr.startswith("foxglove: cannot serve on 127.0.0.1:")
    assert len(busy.stderr.strip().splitlines()) == 1
