"""``msg-tools hz``: message rate of a topic (like ``ros2 topic hz``)."""
from __future__ import annotations

import argparse
import collections
import sys
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .graph import TopicNameError, expand_name, offered_qos_profiles, resolve_topic_type
from .qos import adapted_qos
from .runtime import ros_node, spin_until


@dataclass(frozen=True)
class RateStats:
    """Statistics of the inter-arrival periods in a window of receive times."""

    average_rate_hz: float
    min_period_s: float
    max_period_s: float
    std_dev_s: float
    window: int

    def format(self) -> str:
        """Two lines in ``ros2 topic hz`` style."""
        return (f"average rate: {self.average_rate_hz:.3f}\n"
                f"\tmin: {self.min_period_s:.3f}s max: {self.max_period_s:.3f}s "
                f"std dev: {self.std_dev_s:.5f}s window: {self.window}")


def rate_statistics(receive_times_ns: Sequence[int]) -> RateStats | None:
    """Rate statistics of receive times (ns); None with fewer than two samples."""
    if len(receive_times_ns) < 2:
        return None
    periods = np.diff(np.asarray(receive_times_ns, dtype=np.int64)) / 1e9
    mean = float(periods.mean())
    return RateStats(average_rate_hz=1.0 / mean if mean > 0 else float("inf"),
                     min_period_s=float(periods.min()), max_period_s=float(periods.max()),
                     std_dev_s=float(periods.std()), window=len(receive_times_ns))


def run_hz(topic: str, type_name: str | None, window: int, count: int | None,
           timeout_s: float, ros_args: Sequence[str] = ()) -> int:
    """Print rate statistics about once a second; stop after ``count`` messages or a signal."""
    with ros_node("msg_tools_hz", ros_args) as (node, flag):
        try:
            topic = expand_name(node, topic)
        except TopicNameError as exc:
            print(f"hz: {exc}", file=sys.stderr)
            return 2
        msg_class = resolve_topic_type(node, topic, type_name, timeout_s, flag, "hz")
        if msg_class is None:
            return 0 if flag.stopped else 1
        times: collections.deque[int] = collections.deque(maxlen=window)
        total = [0]

        def on_message(_data: bytes) -> None:
            times.append(time.monotonic_ns())
            total[0] += 1

        def report() -> None:
            stats = rate_statistics(list(times))
            if stats is not None:
                print(stats.format(), flush=True)

        node.create_subscription(msg_class, topic, on_message,
                                 adapted_qos(offered_qos_profiles(node, topic)), raw=True)
        node.create_timer(1.0, report)
        done = (lambda: total[0] >= count) if count is not None else None
        spin_until(node, flag, done, timeout_s=timeout_s if count is not None else None)
        stats = rate_statistics(list(times))
        if stats is None:
            print(f"hz: fewer than two messages received on {topic}", file=sys.stderr)
            return 1 if count is not None else 0
        if count is not None:
            print(stats.format(), flush=True)
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``hz``."""
    p = subparsers.add_parser(
        "hz", help="print the message rate of a topic (like `ros2 topic hz`)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=("Every second print the average rate and the min/max/std-dev of the\n"
                     "periods between the last --window receive times."),
        epilog="example:\n  msg-tools hz /cell/height_map --window 50 --count 20")
    p.add_argument("topic", metavar="TOPIC")
    p.add_argument("--type", dest="type_name", metavar="TYPE",
                   help="message type; default: taken from the graph")
    p.add_argument("--window", type=int, default=10000, metavar="N",
                   help="number of most recent messages in the statistics (default 10000)")
    p.add_argument("--count", type=int, metavar="N",
                   help="exit after N messages, printing the final statistics")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="wait this long for the topic and, with --count, for the messages")
    p.set_defaults(func=lambda a: run_hz(a.topic, a.type_name, a.window, a.count, a.timeout,
                                         a.ros_args))
