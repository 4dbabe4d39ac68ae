"""``msg-tools echo``: print messages of a topic like ``ros2 topic echo``."""
from __future__ import annotations

import argparse
import sys
from typing import Any

from .formatting import format_message
from .graph import offered_qos_profiles, wait_for_topic_type
from .qos import adapted_qos
from .runtime import ros_node, spin_until
from .typesupport import get_message_class


def resolve_topic_type(node: Any, topic: str, type_name: str | None, timeout_s: float,
                       flag: Any, verb: str) -> type | None:
    """Message class for ``topic``: from ``type_name`` or from the graph (waiting ``timeout_s``)."""
    if type_name is None:
        type_name = wait_for_topic_type(node, topic, timeout_s, flag)
        if type_name is None and flag.stopped:
            return None
        if type_name is None:
            print(f"{verb}: topic {topic} did not appear within {timeout_s:g} s "
                  f"(give --type to subscribe anyway)", file=sys.stderr)
            return None
    try:
        return get_message_class(type_name)
    except ValueError as exc:
        print(f"{verb}: {exc}", file=sys.stderr)
        return None


def run_echo(topic: str, type_name: str | None, count: int | None, full: bool,
             timeout_s: float) -> int:
    """Echo until ``count`` messages, a signal, or (with a count) ``timeout_s`` of silence."""
    with ros_node("msg_tools_echo") as (node, flag):
        msg_class = resolve_topic_type(node, topic, type_name, timeout_s, flag, "echo")
        if msg_class is None:
            return 0 if flag.stopped else 1
        received = [0]

        def on_message(msg: Any) -> None:
            if count is not None and received[0] >= count:
                return
            received[0] += 1
            print(format_message(msg, full=full), flush=True)

        node.create_subscription(msg_class, topic, on_message,
                                 adapted_qos(offered_qos_profiles(node, topic), depth=10))
        done = (lambda: received[0] >= count) if count is not None else None
        finished = spin_until(node, flag, done, timeout_s=timeout_s if count is not None else None)
        if count is not None and not finished and not flag.stopped:
            print(f"echo: got {received[0]} of {count} messages within {timeout_s:g} s",
                  file=sys.stderr)
            return 1
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``echo``."""
    p = subparsers.add_parser(
        "echo", help="print messages of a topic (like `ros2 topic echo`)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=("Print each message as YAML-like `field: value` lines, nested messages\n"
                     "indented, `---` after each message. Numeric arrays with more than 16\n"
                     "elements are summarised as <array shape=(...) dtype=... min max mean>\n"
                     "(shaped by a MultiArray layout or the image size) unless --full."),
        epilog="examples:\n  msg-tools echo /chatter\n"
               "  msg-tools echo /cell/height_map --once\n"
               "  msg-tools echo /x --type std_msgs/msg/Float32MultiArray --count 3 --full")
    p.add_argument("topic", metavar="TOPIC")
    p.add_argument("--type", dest="type_name", metavar="TYPE",
                   help="message type (pkg/msg/Type); default: taken from the graph")
    p.add_argument("--once", action="store_true", help="print one message and exit")
    p.add_argument("--count", type=int, metavar="N", help="print N messages and exit")
    p.add_argument("--full", action="store_true", help="print arrays in full")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="wait this long for the topic to appear and, with --once/--count, "
                        "for the messages (default 10; exit code 1 on timeout)")
    p.set_defaults(func=lambda a: run_echo(a.topic, a.type_name, 1 if a.once else a.count,
                                           a.full, a.timeout))
