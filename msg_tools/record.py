"""``msg-tools record``: subscribe raw (serialized) to topics and write a rosbag2 MCAP bag."""
from __future__ import annotations

import argparse
import hashlib
import hmac
import json
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

from .bag_writer import DEFAULT_CHUNK_SIZE, BagExistsError, BagWriter, hold_recording_lock
from .graph import HIDDEN_TOPICS, offered_qos_profiles, topic_types
from .qos import recording_qos
from .runtime import StopFlag, ros_node, spin_until
from .typesupport import get_message_class

RESCAN_PERIOD_S = 0.5
#: After the stop signal, keep taking what DDS already holds until nothing came for this long (s) ...
DRAIN_QUIET_S = 0.2
#: ... or at most this long (s).
DRAIN_LIMIT_S = 5.0


@dataclass
class RecordOptions:
    """Parsed ``record`` arguments."""

    output: str
    topics: list[str] = field(default_factory=list)
    all_topics: bool = False
    compression: str = "zstd"
    force: bool = False
    chunk_size: int = DEFAULT_CHUNK_SIZE
    include_hidden: bool = False
    max_bag_size: int = 0
    max_bag_duration_s: float = 0.0
    custom_data: dict[str, str] = field(default_factory=dict)
    status_topic: str = ""
    status_key_env: str = ""


def parse_custom_data(items: list[str]) -> dict[str, str]:
    """``["job_id=abc", ...]`` to ``{"job_id": "abc"}`` (``--custom-data KEY=VALUE``).

    Raises
    ------
    ValueError
        For an item without ``=`` or with an empty key.
    """
    data = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--custom-data {item!r} is not of the form KEY=VALUE")
        data[key.strip()] = value
    return data


STATUS_PERIOD_S = 0.0


def status_auth(key: bytes, fields: dict) -> str:
    """HMAC-SHA256 (hex, 32 digits) of a status' fields other than ``auth`` (canonical JSON)."""
    text = json.dumps({k: v for k, v in fields.items() if k != "auth"}, sort_keys=True, separators=(",", ":"))
    return hmac.new(key, text.encode(), hashlib.sha256).hexdigest()[:32]


class RecordStatus:
    """``--status-topic``: acknowledgements of what the recorder wrote, for a supervisor that must know.

    ``std_msgs/String`` JSON ``{"seq": k, "messages": total, "recorded": {topic: [[source_timestamp_ns,
    publication_sequence_number], ...]}}`` listing every sample written since the previous status
    (sent at once, or at most every :data:`STATUS_PERIOD_S` when that is positive). A sample has the
    same key in every reader, so a subscriber can tell which of the messages it received are in
    the bag. With ``--status-key-env VAR`` the status carries ``auth``, :func:`status_auth` with the
    key in ``$VAR``.
    """

    def __init__(self, node: Any, topic: str, key: bytes | None) -> None:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.msg_class, self.key = String, key
        self.pub = node.create_publisher(String, topic, qos)
        self.pending: dict[str, list[list[int]]] = {}
        self.seq = self.messages = 0
        self.last_sent = 0.0

    def wrote(self, topic: str, info: Any) -> None:
        self.messages += 1
        if isinstance(info, dict) and info.get("publication_sequence_number") is not None:
            self.pending.setdefault(topic, []).append([int(info.get("source_timestamp") or 0),
                                                       int(info["publication_sequence_number"])])
        if time.monotonic() - self.last_sent >= STATUS_PERIOD_S:
            self.flush()

    def flush(self) -> None:
        if not self.pending:
            return
        self.seq += 1
        fields = {"seq": self.seq, "messages": self.messages, "recorded": self.pending}
        if self.key is not None:
            fields["auth"] = status_auth(self.key, fields)
        self.pub.publish(self.msg_class(data=json.dumps(fields)))
        self.pending, self.last_sent = {}, time.monotonic()


class Recorder:
    """Owns the raw subscriptions of one node and feeds a :class:`BagWriter`.

    A topic is subscribed as soon as it is in the graph, but it is registered
    in the bag (channel + ``metadata.yaml`` entry) only once its publishers'
    QoS is known: at its first message, or when a later look at the graph finds
    the publishers, or at the end. Messages that arrive before are held and
    written, in order, at registration. So the QoS is never left empty because
    a subscriber made the topic visible before its publisher, and the channel
    metadata and ``metadata.yaml`` always agree (readers such as rosbags pair
    the two by it).
    """

    def __init__(self, node: Any, writer: BagWriter, options: RecordOptions) -> None:
        self.node = node
        self.writer = writer
        self.options = options
        self._subscriptions: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._held: dict[str, list[tuple[bytes, int, int]]] = {}
        self._wanted = set(options.topics)
        self.status: RecordStatus | None = None
        self.received = 0

    def register(self, topic: str, final: bool = False) -> bool:
        """Add ``topic`` to the bag once its publishers' QoS is known (or ``final``)."""
        if topic in self.writer.topics:
            return True
        offered = offered_qos_profiles(self.node, topic)
        if not offered and not final:
            return False
        self.writer.add_topic(topic, self._types[topic], offered)
        for data, log_time, publish_time in self._held.pop(topic, []):
            self.writer.write(topic, data, log_time, publish_time)
        return True

    def finish(self) -> None:
        """Register every subscribed topic (zero-message topics too) before the bag is closed."""
        for topic in self._types:
            self.register(topic, final=True)

    def scan(self) -> None:
        """Subscribe to every wanted topic now visible in the graph; register the pending ones."""
        for topic in self._types:
            self.register(topic)
        for topic, types in topic_types(self.node).items():
            if topic in self._subscriptions or not types:
                continue
            if self.options.all_topics:
                if topic in HIDDEN_TOPICS and not self.options.include_hidden:
                    continue
            elif topic not in self._wanted:
                continue
            self.subscribe(topic, types[0])

    def subscribe(self, topic: str, type_name: str) -> None:
        """Create the raw subscription of ``topic`` (registered in the bag by :meth:`register`)."""
        try:
            msg_class = get_message_class(type_name)
        except ValueError as exc:
            print(f"record: skipping {topic}: {exc}", file=sys.stderr)
            self._subscriptions[topic] = None
            return
        self._types[topic] = type_name

        def on_message(data: bytes, info: Any) -> None:
            now = time.time_ns()
            self.received += 1
            source = info.get("source_timestamp") if isinstance(info, dict) else None
            publish_time = int(source) if source else now
            if self.register(topic):
                self.writer.write(topic, data, now, publish_time)
            else:
                self._held.setdefault(topic, []).append((data, now, publish_time))
            if self.status is not None:      # written or held until its QoS is known: in the recorder's hands
                self.status.wrote(topic, info)

        qos = recording_qos(offered_qos_profiles(self.node, topic),
                            notice=lambda text: print(f"record: {topic}: {text}", file=sys.stderr, flush=True))
        self._subscriptions[topic] = self.node.create_subscription(msg_class, topic, on_message, qos, raw=True)
        self.register(topic)
        print(f"record: subscribed to {topic} [{type_name}]", flush=True)


def drain(node: Any, recorder: Recorder, quiet_s: float = DRAIN_QUIET_S, limit_s: float = DRAIN_LIMIT_S) -> None:
    """Take the samples DDS already delivered before the stop signal (a slow recorder is behind its publishers).

    Spins until no message arrived for ``quiet_s`` (at most ``limit_s``), so a bag closed on
    SIGINT holds what reached this process, not only what its callbacks had taken.
    """
    mark = [recorder.received, time.monotonic()]

    def quiet() -> bool:
        if recorder.received != mark[0]:
            mark[:] = [recorder.received, time.monotonic()]
        return time.monotonic() - mark[1] >= quiet_s
    spin_until(node, StopFlag(), done=quiet, timeout_s=limit_s, period_s=0.02)


def run_record(options: RecordOptions) -> int:
    """Record until SIGINT/SIGTERM; returns the process exit code."""
    if not options.topics and not options.all_topics:
        print("record: give topics or --all", file=sys.stderr)
        return 2
    try:
        writer = BagWriter(options.output, compression=options.compression,
                           chunk_size=options.chunk_size, force=options.force,
                           max_bag_size=options.max_bag_size,
                           max_bag_duration_ns=int(round(options.max_bag_duration_s * 1e9)),
                           custom_data=options.custom_data)
    except BagExistsError as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 2
    lock = hold_recording_lock(writer.mcap_path)
    try:
        with ros_node("msg_tools_recorder") as (node, flag):
            recorder = Recorder(node, writer, options)
            if options.status_topic:
                key = os.environ.get(options.status_key_env, "") if options.status_key_env else ""
                recorder.status = RecordStatus(node, options.status_topic, key.encode() if key else None)
                if STATUS_PERIOD_S > 0:         # else every write sends its status at once: nothing to flush
                    node.create_timer(STATUS_PERIOD_S * 2, recorder.status.flush)
            what = "all topics" if options.all_topics else " ".join(options.topics)
            print(f"record: recording {what} to {writer.mcap_path} "
                  f"(compression {options.compression})", flush=True)
            recorder.scan()
            node.create_timer(RESCAN_PERIOD_S, recorder.scan)
            node.create_timer(0.1, writer.flush_if_due)
            spin_until(node, flag)
            drain(node, recorder)
            recorder.finish()
    finally:
        writer.close()
        os.close(lock)
    print(f"record: wrote {writer.message_count} messages on {len(writer.topics)} topics "
          f"to {writer.bag_dir}", flush=True)
    return 0


def add_parser(subparsers: Any) -> None:
    """Register the ``record`` sub-command."""
    p = subparsers.add_parser(
        "record", help="record topics into a rosbag2 MCAP bag directory",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Subscribe to topics (raw, keep-last 100) and write every serialized message\n"
            "into DIR/metadata.yaml + DIR/<DIR>_0.mcap, readable by rosbag2, rosbags and\n"
            "the mcap tools. As `ros2 bag record`, each subscription is reliable if all\n"
            "its publishers are, and transient-local if all of them are (so a latched\n"
            "topic such as /tf_static is recorded even when its publisher started first).\n"
            "Stop with Ctrl-C or SIGTERM (the bag is finalised, exit code 0). After\n"
            "SIGKILL the file is readable up to its last complete chunk; run\n"
            "`msg-tools reindex DIR` to complete it.\n\n"
            "Like `ros2 bag record`, --max-bag-size / --max-bag-duration split the bag into\n"
            "DIR/<DIR>_0.mcap, <DIR>_1.mcap, ... (all listed in metadata.yaml), and\n"
            "--custom-data KEY=VALUE (repeatable) is written to metadata.yaml's custom_data."),
        epilog="examples:\n  msg-tools record -o bags/run1 /chatter /cell/height_map\n"
               "  msg-tools record -o bags/all --all --compression none --force\n"
               "  msg-tools record -o bags/long /cell/height_map --max-bag-size 10000000 "
               "--custom-data job_id=42 --custom-data seed=0")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="bag directory to create")
    p.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to record")
    p.add_argument("-a", "--all", dest="all_topics", action="store_true",
                   help="record every topic (graph rescanned every 0.5 s; "
                        "/rosout and /parameter_events skipped unless --include-hidden)")
    p.add_argument("--include-hidden", action="store_true",
                   help="with --all, also record /rosout and /parameter_events")
    p.add_argument("--compression", choices=("zstd", "none"), default="zstd",
                   help="MCAP chunk compression (default zstd)")
    p.add_argument("--force", action="store_true", help="overwrite an existing non-empty DIR")
    p.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE, metavar="BYTES",
                   help="close and write a chunk after this many bytes (default 256 KiB); "
                        "a pending chunk is also written at least every second")
    p.add_argument("-b", "--max-bag-size", type=int, default=0, metavar="BYTES",
                   help="start a new file when the current one has BYTES on disk (0: no split)")
    p.add_argument("-d", "--max-bag-duration", type=float, default=0.0, metavar="S",
                   help="start a new file when the current one spans S seconds (0: no split)")
    p.add_argument("--custom-data", action="append", default=[], metavar="KEY=VALUE",
                   help="store KEY=VALUE in metadata.yaml custom_data (repeatable)")
    p.add_argument("--status-topic", default="", metavar="TOPIC",
                   help="publish what was written (std_msgs/String JSON: per topic the source timestamp and "
                        "publication sequence number of every sample written since the last status)")
    p.add_argument("--status-key-env", default="", metavar="VAR",
                   help="sign every status (field auth, HMAC-SHA256) with the key in environment variable VAR")

    def run(a: argparse.Namespace) -> int:
        try:
            custom = parse_custom_data(a.custom_data)
        except ValueError as exc:
            print(f"record: {exc}", file=sys.stderr)
            return 2
        if a.max_bag_size < 0 or a.max_bag_duration < 0:
            print("record: --max-bag-size and --max-bag-duration must be >= 0", file=sys.stderr)
            return 2
        return run_record(RecordOptions(
            output=a.output, topics=a.topics, all_topics=a.all_topics, compression=a.compression,
            force=a.force, chunk_size=a.chunk_size, include_hidden=a.include_hidden,
            max_bag_size=a.max_bag_size, max_bag_duration_s=a.max_bag_duration,
            custom_data=custom, status_topic=a.status_topic, status_key_env=a.status_key_env))
    p.set_defaults(func=run)
