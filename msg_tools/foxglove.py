"""``msg-tools foxglove``: serve a running ROS graph over the Foxglove WebSocket protocol (``foxglove-sdk``).

What a Foxglove client sees (generic: any ROS graph, nothing of silc_ros):

* every topic as ``foxglove_bridge`` advertises it: channel ``<topic>``,
  ``encoding: cdr``, ``schemaName: pkg/msg/Type``, ``schemaEncoding: ros2msg``
  and the full ``.msg`` text as schema (the one rosbag2 stores); payloads are
  the serialized CDR bytes, forwarded without decoding;
* derived channels for viewers:

  - ``<topic>/grid`` (``foxglove.Grid``, protobuf) for every numeric
    ``std_msgs/*MultiArray`` and ``sensor_msgs/Image`` that is a grid (two axes
    of size > 1 after dropping leading unit axes, see :mod:`msg_tools.grids`):
    one float32 field ``value`` (``value_<unit>`` with ``--unit TOPIC=UNIT``),
    row 0 at the grid's origin, ``--cell-size`` metres per cell;
  - ``<topic>/values`` (JSON) for a ``diagnostic_msgs/DiagnosticArray``: one
    object per message, ``{<status>: {"name", "hardware_id", "level",
    "message", "values": {key: number}}}`` keyed by the status name made an
    identifier (``supervisor/metrics`` → ``supervisor_metrics``), numeric values
    parsed, so Foxglove's Plot panel draws them
    (``/diagnostics/values.supervisor_metrics.values.layer_error``).

Large payloads never starve small topics: messages of at least
``--large-bytes`` are handed to a worker thread through a latest-only mailbox
per topic and forwarded at most ``--max-large-rate`` times a second (the
newest always arrives), while small messages (commands, diagnostics) are
forwarded at once from the DDS callback. The server binds to 127.0.0.1
unless ``--host`` says otherwise.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from .arrays import MULTIARRAY_DTYPES
from .graph import HIDDEN_TOPICS, offered_qos_profiles, topic_types
from .grids import ArrayMessage, decode_array_message
from .typesupport import full_message_definition, get_message_class, normalize_type_name

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
LARGE_BYTES = 16 * 1024
MAX_LARGE_RATE_HZ = 30.0
CELL_SIZE_M = 0.01
FRAME_ID = "heightmap"
GRID_SUFFIX, VALUES_SUFFIX = "/grid", "/values"
RESCAN_PERIOD_S = 0.5
QOS_DEPTH = 100   # as the recorder: a burst (a retransmission after a flood) is buffered, not overwritten
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
IMAGE = "sensor_msgs/msg/Image"
#: JSON schema of the ``<topic>/values`` channels: status key → status.
VALUES_SCHEMA = {
    "title": "msg_tools/DiagnosticValues",
    "type": "object",
    "additionalProperties": {
        "type": "object",
        "properties": {
            "name": {"type": "string"}, "hardware_id": {"type": "string"}, "level": {"type": "integer"},
            "message": {"type": "string"},
            "values": {"type": "object", "additionalProperties": {"type": "number"}},
        },
    },
}


def grid_topic(topic: str) -> str:
    """The ``foxglove.Grid`` channel derived from an array or image topic."""
    return topic.rstrip("/") + GRID_SUFFIX


def values_topic(topic: str) -> str:
    """The JSON channel of plottable values derived from a DiagnosticArray topic."""
    return topic.rstrip("/") + VALUES_SUFFIX


def status_key(status_name: str) -> str:
    """A status name as a message-path identifier: ``supervisor/metrics`` → ``supervisor_metrics``."""
    key = re.sub(r"[^A-Za-z0-9_]", "_", status_name) or "_"
    return key if not key[0].isdigit() else "_" + key


def is_array_type(type_name: str) -> bool:
    """Numeric MultiArray or Image: gets a derived grid channel."""
    package, _, name = normalize_type_name(type_name).partition("/msg/")
    return (package == "std_msgs" and name in MULTIARRAY_DTYPES) or normalize_type_name(type_name) == IMAGE


def field_name(unit: str | None) -> str:
    """The Grid field: ``value`` or ``value_<unit>``."""
    return f"value_{unit}" if unit else "value"


def grid_of(message: ArrayMessage, *, unit: str | None = None, cell_size_m: float = CELL_SIZE_M,
            frame_id: str = FRAME_ID, stamp_ns: int = 0) -> Any:
    """``foxglove.messages.Grid`` of a grid message (float32 cells, row-major), or None if it is not a grid."""
    import numpy as np
    from foxglove.messages import Grid, PackedElementField, PackedElementFieldNumericType, Timestamp, Vector2

    grid = message.heightmap
    if grid is None:
        return None
    rows, cols = grid.shape
    data = np.ascontiguousarray(grid, dtype="<f4").tobytes()
    return Grid(timestamp=Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000), frame_id=frame_id,
                column_count=cols, cell_size=Vector2(x=cell_size_m, y=cell_size_m), row_stride=4 * cols,
                cell_stride=4, fields=[PackedElementField(name=field_name(unit), offset=0,
                                                          type=PackedElementFieldNumericType.Float32)],
                data=data)


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def diagnostic_values(msg: Any) -> dict[str, dict]:
    """The ``<topic>/values`` object of a DiagnosticArray: numeric values parsed, others dropped.

    A status name repeated in one message keeps its last status.
    """
    out = {}
    for status in msg.status:
        level = status.level
        values = {kv.key: v for kv in status.values if (v := _number(kv.value)) is not None}
        out[status_key(status.name)] = {
            "name": status.name, "hardware_id": status.hardware_id,
            "level": int(level[0] if isinstance(level, (bytes, bytearray)) else level),
            "message": status.message, "values": values}
    return out


@dataclass(frozen=True)
class BridgeOptions:
    """Parsed ``foxglove`` arguments."""

    topics: tuple[str, ...] = ()
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    units: dict[str, str] = field(default_factory=dict)
    include_hidden: bool = False
    large_bytes: int = LARGE_BYTES
    max_large_rate_hz: float = MAX_LARGE_RATE_HZ
    cell_size_m: float = CELL_SIZE_M
    frame_id: str = FRAME_ID

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"--port must be 0..65535, got {self.port}")
        if self.large_bytes < 1 or not (self.max_large_rate_hz > 0 and math.isfinite(self.max_large_rate_hz)):
            raise ValueError("--large-bytes and --max-large-rate must be positive")
        if not (self.cell_size_m > 0 and math.isfinite(self.cell_size_m)):
            raise ValueError(f"--cell-size must be positive, got {self.cell_size_m}")


class _Topic:
    """The channels of one ROS topic and, for large payloads, its latest-only mailbox."""

    def __init__(self, name: str, type_name: str, raw: Any, grid: Any = None, values: Any = None) -> None:
        self.name, self.type_name, self.raw, self.grid, self.values = name, type_name, raw, grid, values
        self.msg_class = get_message_class(type_name)
        self.channels = [c for c in (raw, grid, values) if c is not None]
        self.pending: tuple[bytes, int] | None = None
        self.next_due = 0.0

    def has_sinks(self) -> bool:
        """Whether any client listens to the topic or one of its derived channels."""
        return any(channel.has_sinks() for channel in self.channels)


class FoxgloveBridge:
    """Subscribes raw to ROS topics and logs them on foxglove-sdk channels of its own context."""

    def __init__(self, node: Any, options: BridgeOptions, context: Any) -> None:
        self.node, self.options, self.context = node, options, context
        self.topics: dict[str, _Topic | None] = {}
        self._subscriptions: list[Any] = []
        self._lock = threading.Condition()
        self._stopped = False
        self.forwarded = 0
        self.coalesced = 0
        self._worker = threading.Thread(target=self._drain, name="foxglove-large", daemon=True)
        self._worker.start()

    # -- graph -------------------------------------------------------------------------------------------
    def scan(self) -> None:
        """Advertise and subscribe every wanted topic now visible in the graph."""
        wanted = set(self.options.topics)
        for topic, types in topic_types(self.node).items():
            if topic in self.topics or not types:
                continue
            if wanted and topic not in wanted:
                continue
            if not wanted and topic in HIDDEN_TOPICS and not self.options.include_hidden:
                continue
            self.subscribe(topic, types[0])

    def subscribe(self, topic: str, type_name: str) -> None:
        from foxglove import Channel, Schema
        from foxglove.channels import GridChannel

        from .qos import adapted_qos

        type_name = normalize_type_name(type_name)
        try:
            schema = Schema(name=type_name, encoding="ros2msg", data=full_message_definition(type_name).encode())
            raw = Channel(topic, message_encoding="cdr", schema=schema, context=self.context)
            grid = values = None
            if is_array_type(type_name):
                unit = self.options.units.get(topic)
                grid = GridChannel(grid_topic(topic), context=self.context,
                                   metadata={"source_topic": topic, "field": field_name(unit), "unit": unit or ""})
            elif type_name == DIAGNOSTIC_ARRAY:
                values = Channel(values_topic(topic), message_encoding="json", context=self.context,
                                 schema=Schema(name=VALUES_SCHEMA["title"], encoding="jsonschema",
                                               data=json.dumps(VALUES_SCHEMA).encode()),
                                 metadata={"source_topic": topic})
            entry = _Topic(topic, type_name, raw, grid, values)
        except (ValueError, OSError) as exc:
            print(f"foxglove: skipping {topic}: {exc}", file=sys.stderr, flush=True)
            self.topics[topic] = None
            return
        self.topics[topic] = entry
        qos = adapted_qos(offered_qos_profiles(self.node, topic), depth=QOS_DEPTH)
        self._subscriptions.append(self.node.create_subscription(
            entry.msg_class, topic, lambda data, _info=None, e=entry: self.on_message(e, data), qos, raw=True))
        extra = f" + {grid_topic(topic)} [foxglove.Grid]" if grid is not None else \
            f" + {values_topic(topic)} [json]" if values is not None else ""
        print(f"foxglove: advertised {topic} [{type_name}]{extra}", flush=True)

    # -- messages ----------------------------------------------------------------------------------------
    def on_message(self, entry: _Topic, data: bytes) -> None:
        """DDS callback: small payloads at once, large ones into the topic's latest-only mailbox."""
        if not entry.has_sinks():              # no viewer subscribed to this topic or its derived channel
            return
        now = time.time_ns()
        if len(data) < self.options.large_bytes:
            self.forward(entry, data, now)
            return
        with self._lock:
            if entry.pending is not None:
                self.coalesced += 1
            entry.pending = (bytes(data), now)
            self._lock.notify()

    def forward(self, entry: _Topic, data: bytes, log_time_ns: int) -> None:
        """Log the raw CDR payload and its derived messages."""
        if entry.raw.has_sinks():
            entry.raw.log(data, log_time=log_time_ns)
            self.forwarded += 1
        if entry.grid is not None and entry.grid.has_sinks():
            self._log_grid(entry, data, log_time_ns)
        elif entry.values is not None and entry.values.has_sinks():
            self._log_values(entry, data, log_time_ns)

    def _log_grid(self, entry: _Topic, data: bytes, log_time_ns: int) -> None:
        from rclpy.serialization import deserialize_message

        try:
            message = decode_array_message(deserialize_message(data, entry.msg_class))
        except (TypeError, ValueError) as exc:
            print(f"foxglove: {entry.name}: {exc}", file=sys.stderr, flush=True)
            return
        grid = grid_of(message, unit=self.options.units.get(entry.name), cell_size_m=self.options.cell_size_m,
                       frame_id=self.options.frame_id, stamp_ns=log_time_ns)
        if grid is not None:
            entry.grid.log(grid, log_time=log_time_ns)

    def _log_values(self, entry: _Topic, data: bytes, log_time_ns: int) -> None:
        from rclpy.serialization import deserialize_message

        values = diagnostic_values(deserialize_message(data, entry.msg_class))
        entry.values.log(json.dumps(values).encode(), log_time=log_time_ns)

    def _drain(self) -> None:
        """Worker: forward the newest large payload of each topic, at most ``max_large_rate_hz`` per topic."""
        period = 1.0 / self.options.max_large_rate_hz
        while True:
            with self._lock:
                while True:
                    if self._stopped:
                        return
                    now = time.monotonic()
                    due = [e for e in list(self.topics.values()) if e is not None and e.pending is not None]
                    ready = [e for e in due if e.next_due <= now]
                    if ready:
                        batch = []
                        for entry in ready:
                            batch.append((entry, *entry.pending))
                            entry.pending, entry.next_due = None, now + period
                        break
                    wait = min((e.next_due - now for e in due), default=None)
                    self._lock.wait(timeout=wait)
            for entry, data, log_time_ns in batch:
                self.forward(entry, data, log_time_ns)

    def close(self) -> None:
        """Stop the worker (pending large payloads are dropped)."""
        with self._lock:
            self._stopped = True
            self._lock.notify()
        self._worker.join(timeout=5)


def run_bridge(options: BridgeOptions) -> int:
    """Serve until SIGINT/SIGTERM; returns the process exit code."""
    import foxglove

    from .runtime import ros_node, spin_until

    context = foxglove.Context()
    try:
        server = foxglove.start_server(name="msg-tools foxglove", host=options.host, port=options.port,
                                       context=context)
    except Exception as exc:  # noqa: BLE001 - the SDK reports bind errors as RuntimeError
        print(f"foxglove: cannot serve on {options.host}:{options.port}: {exc}", file=sys.stderr)
        return 1
    try:
        with ros_node("msg_tools_foxglove") as (node, flag):
            bridge = FoxgloveBridge(node, options, context)
            what = " ".join(options.topics) if options.topics else "all topics"
            print(f"foxglove: serving {what} on ws://{options.host}:{server.port} (Foxglove: Open connection → "
                  f"Foxglove WebSocket)", flush=True)
            if options.host not in ("127.0.0.1", "localhost", "::1"):
                print(f"foxglove: WARNING: {options.host} is not loopback; anyone who reaches it sees every "
                      f"topic", file=sys.stderr, flush=True)
            try:
                bridge.scan()
                node.create_timer(RESCAN_PERIOD_S, bridge.scan)
                spin_until(node, flag)
            finally:
                bridge.close()
            print(f"foxglove: forwarded {bridge.forwarded} messages on {sum(1 for t in bridge.topics.values() if t)} "
                  f"topics ({bridge.coalesced} large ones superseded before they were sent)", flush=True)
    finally:
        server.stop()
    return 0


def _unit(text: str) -> tuple[str, str]:
    topic, sep, unit = text.rpartition("=")
    if not sep or not topic or not unit:
        raise argparse.ArgumentTypeError(f"{text!r} is not TOPIC=UNIT (e.g. /topography_scan=nm)")
    return topic, unit


def add_parser(subparsers: Any) -> None:
    """Register ``foxglove``."""
    p = subparsers.add_parser(
        "foxglove", help="serve ROS topics to Foxglove over WebSocket (foxglove-sdk), like foxglove_bridge",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=("Serve every topic (or TOPIC ...) of the running ROS graph over the Foxglove\n"
                     "WebSocket protocol: CDR payloads with ros2msg schemas, as foxglove_bridge does,\n"
                     "plus <topic>/grid (foxglove.Grid) for numeric MultiArray/Image grids and\n"
                     "<topic>/values (JSON, plottable) for DiagnosticArray values.\n"
                     "Binds to 127.0.0.1 by default. Large payloads (>= --large-bytes) are sent\n"
                     "latest-only at <= --max-large-rate per topic, so they never starve small topics.\n"
                     "In Foxglove: Open connection -> Foxglove WebSocket -> ws://127.0.0.1:8765."),
        epilog=("examples:\n"
                "  msg-tools foxglove                                  # every topic on ws://127.0.0.1:8765\n"
                "  msg-tools foxglove /topography_scan /diagnostics --port 8766 --unit /topography_scan=nm\n"
                "  msg-tools foxglove --port 0                         # any free port (printed)"))
    p.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to serve (default: every topic)")
    p.add_argument("-a", "--all", action="store_true",
                   help="every topic (the default without TOPIC; graph rescanned every 0.5 s; /rosout and "
                        "/parameter_events skipped unless --include-hidden)")
    p.add_argument("--include-hidden", action="store_true", help="also serve /rosout and /parameter_events")
    p.add_argument("--host", default=DEFAULT_HOST, help="address to bind (default 127.0.0.1, loopback only)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="TCP port (default 8765; 0 = any free port)")
    p.add_argument("--unit", type=_unit, action="append", default=[], metavar="TOPIC=UNIT",
                   help="unit of an array topic's values, named in its grid field (value_<unit>), e.g. "
                        "/topography_scan=nm; repeatable")
    p.add_argument("--large-bytes", type=int, default=LARGE_BYTES, metavar="B",
                   help=f"payloads of at least B bytes are large (default {LARGE_BYTES})")
    p.add_argument("--max-large-rate", type=float, default=MAX_LARGE_RATE_HZ, metavar="HZ",
                   help=f"large messages forwarded per topic and second at most (default {MAX_LARGE_RATE_HZ:g})")
    p.add_argument("--cell-size", type=float, default=CELL_SIZE_M, metavar="M",
                   help=f"grid cell size in the 3-D view, metres (default {CELL_SIZE_M:g}: 100 cells = 1 m)")
    p.add_argument("--frame-id", default=FRAME_ID, help=f"frame of the grids (default {FRAME_ID})")

    def run(args: argparse.Namespace) -> int:
        if args.all and args.topics:
            p.error("give TOPIC ... or --all, not both")
        try:
            options = BridgeOptions(topics=tuple(args.topics), host=args.host, port=args.port,
                                    units=dict(args.unit), include_hidden=args.include_hidden,
                                    large_bytes=args.large_bytes, max_large_rate_hz=args.max_large_rate,
                                    cell_size_m=args.cell_size, frame_id=args.frame_id)
        except ValueError as exc:
            p.error(str(exc))
        return run_bridge(options)

    p.set_defaults(func=run)
