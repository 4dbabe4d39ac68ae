"""``msg-tools record``: subscribe raw (serialized) to topics and write a rosbag2 MCAP bag."""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from typing import Any

from .bag_writer import DEFAULT_CHUNK_SIZE, BagExistsError, BagWriter
from .graph import HIDDEN_TOPICS, offered_qos_profiles, topic_types
from .qos import recording_qos
from .runtime import ros_node, spin_until
from .typesupport import get_message_class

RESCAN_PERIOD_S = 0.5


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
            source = info.get("source_timestamp") if isinstance(info, dict) else None
            publish_time = int(source) if source else now
            if self.register(topic):
                self.writer.write(topic, data, now, publish_time)
            else:
                self._held.setdefault(topic, []).append((data, now, publish_time))

        self._subscriptions[topic] = self.node.create_subscription(
            msg_class, topic, on_message, recording_qos(), raw=True)
        self.register(topic)
        print(f"record: subscribed to {topic} [{type_name}]", flush=True)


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
    try:
        with ros_node("msg_tools_recorder") as (node, flag):
            recorder = Recorder(node, writer, options)
            what = "all topics" if options.all_topics else " ".join(options.topics)
            print(f"record: recording {what} to {writer.mcap_path} "
                  f"(compression {options.compression})", flush=True)
            recorder.scan()
            node.create_timer(RESCAN_PERIOD_S, recorder.scan)
            node.create_timer(0.1, writer.flush_if_due)
            spin_until(node, flag)
            recorder.finish()
    finally:
        writer.close()
    print(f"record: wrote {writer.message_count} messages on {len(writer.topics)} topics "
          f"to {writer.bag_dir}", flush=True)
    return 0


def add_parser(subparsers: Any) -> None:
    """Register the ``record`` sub-command."""
    p = subparsers.add_parser(
        "record", help="record topics into a rosbag2 MCAP bag directory",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Subscribe to topics (raw, reliable, volatile, keep-last 100) and write every\n"
            "serialized message into DIR/metadata.yaml + DIR/<DIR>_0.mcap, readable by\n"
            "rosbag2, rosbags and the mcap tools. Stop with Ctrl-C or SIGTERM (the bag is\n"
            "finalised, exit code 0). After SIGKILL the file is readable up to its last\n"
            "complete chunk; run `msg-tools reindex DIR` to complete it.\n\n"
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
            custom_data=custom))
    p.set_defaults(func=run)
