"""``msg-tools play``: republish the recorded CDR bytes of a bag with the recorded timing."""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

from .bag_reader import BagPathError, open_bag_summary, read_bag
from .qos import RECORD_DEPTH, adapted_qos
from .runtime import StopFlag, ros_node
from .typesupport import get_message_class

# Publishers keep the last min(messages of the topic, MAX_DEPTH) samples (at least
# RECORD_DEPTH), and wait for reliable subscribers' acknowledgements after every half
# depth of messages, so no unacknowledged sample is ever replaced: --rate 0 is lossless.
# (Acknowledgements follow the writer's heartbeats, about every few seconds in Fast DDS,
# hence a deep history rather than frequent waits.)
MAX_DEPTH = 10_000
ACK_WAIT_S = 10.0


def publisher_depth(message_count: int) -> int:
    """Keep-last depth of the publisher of a topic with ``message_count`` recorded messages."""
    return max(RECORD_DEPTH, min(message_count, MAX_DEPTH))


@dataclass
class PlayOptions:
    """Parsed ``play`` arguments."""

    bag: str
    rate: float = 1.0
    topics: list[str] | None = None
    remap: dict[str, str] = field(default_factory=dict)
    loop: bool = False
    wait_for_subscribers: int = 0
    wait_timeout_s: float = 10.0


def parse_remaps(items: list[str]) -> dict[str, str]:
    """``["/a:=/b", ...]`` to ``{"/a": "/b"}``.

    Raises
    ------
    ValueError
        For an item without ``:=``.
    """
    remap = {}
    for item in items:
        source, sep, target = item.partition(":=")
        if not sep or not source or not target:
            raise ValueError(f"remap {item!r} is not of the form FROM:=TO")
        remap[source] = target
    return remap


def _sleep_until(target: float, flag: StopFlag) -> None:
    while not flag.stopped:
        remaining = target - time.monotonic()
        if remaining <= 0:
            return
        time.sleep(min(remaining, 0.05))


def _wait_for_subscribers(publishers: dict[str, Any], count: int, timeout_s: float,
                          flag: StopFlag) -> list[str]:
    """Topics that still have fewer than ``count`` subscribers after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not flag.stopped:
        missing = [t for t, p in publishers.items() if p.get_subscription_count() < count]
        if not missing or time.monotonic() >= deadline:
            return missing
        time.sleep(0.05)
    return []


def remap_arguments(remap: dict[str, str]) -> list[str]:
    """ROS arguments (``-r FROM:=TO`` each) that make rcl remap the player's publishers.

    This is rclpy's current form (``rclpy.init(args=[..., '--ros-args', '-r',
    'FROM:=TO'])``), as ``ros2 bag play --remap`` passes its remaps to the
    player node; nothing deprecated, nothing printed.
    """
    return [arg for source, target in remap.items() for arg in ("-r", f"{source}:={target}")]


def playable_topics(topics: list[Any]) -> tuple[list[Any], list[str]]:
    """Split topics into those ``play`` publishes and the skipped ones (with the reason).

    Service-event topics (``.../_service_event``) are not republished, as
    ``ros2 bag play`` does not without ``--publish-service-requests``; a type
    that cannot be imported here is skipped.
    """
    playable, skipped = [], []
    for topic in topics:
        if topic.name.endswith("/_service_event"):
            skipped.append(f"{topic.name} (service events)")
            continue
        try:
            get_message_class(topic.type)
        except ValueError:
            skipped.append(f"{topic.name} ({topic.type or 'no type'}: cannot import)")
            continue
        playable.append(topic)
    return playable, skipped


def rate_factor(text: str) -> float:
    """``--rate``: a finite speed factor >= 0 (0: as fast as possible)."""
    try:
        rate = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(rate) or rate < 0:
        raise argparse.ArgumentTypeError(f"{text} is not a speed factor >= 0 (0: as fast as possible)")
    return rate


def run_play(options: PlayOptions) -> int:
    """Play the bag; exit 2 when it is no bag, 1 when the subscriber wait times out, 0 otherwise."""
    try:
        summary = open_bag_summary(options.bag)
    except BagPathError as exc:
        print(f"play: {exc}", file=sys.stderr)
        return 2
    qos_by_topic = ({t.name: t.offered_qos_profiles for t in summary.metadata.topics}
                    if summary.metadata else {})
    wanted = [t for t in summary.topics if options.topics is None or t.name in options.topics]
    selected, skipped = playable_topics(wanted)
    if skipped:
        print(f"play: skipping {len(skipped)} topic(s): {', '.join(sorted(skipped))}",
              file=sys.stderr)
    if not selected:
        print(f"play: no matching topics in {options.bag}", file=sys.stderr)
        return 1
    if not summary.complete:
        print("play: bag is INCOMPLETE; playing the readable part "
              f"(run `msg-tools reindex {options.bag}`)", file=sys.stderr)
    with ros_node("msg_tools_player", remap_arguments(options.remap)) as (node, flag):
        publishers: dict[str, Any] = {}
        outputs: dict[str, str] = {}
        for topic in selected:
            publisher = node.create_publisher(
                get_message_class(topic.type), topic.name,
                adapted_qos(qos_by_topic.get(topic.name), depth=publisher_depth(topic.message_count)))
            outputs[topic.name] = publisher.topic_name   # after rcl applied the remap rules
            publishers[publisher.topic_name] = publisher
        if options.wait_for_subscribers > 0:
            missing = _wait_for_subscribers(publishers, options.wait_for_subscribers,
                                            options.wait_timeout_s, flag)
            if missing:
                print(f"play: fewer than {options.wait_for_subscribers} subscribers on "
                      f"{', '.join(missing)} after {options.wait_timeout_s:g} s; not playing",
                      file=sys.stderr)
                return 1
        print(f"play: {options.bag} -> {', '.join(publishers)} at rate "
              f"{options.rate:g}{' (as fast as possible)' if options.rate <= 0 else ''}",
              flush=True)
        published = 0
        unacked: dict[str, int] = {}
        while not flag.stopped:
            start_wall = time.monotonic()
            first_log: int | None = None
            for message in read_bag(options.bag, topics=list(outputs)):
                if flag.stopped:
                    break
                if first_log is None:
                    first_log = message.log_time_ns
                if options.rate > 0:
                    _sleep_until(start_wall + (message.log_time_ns - first_log) / 1e9
                                 / options.rate, flag)
                    if flag.stopped:
                        break
                publisher = publishers[outputs[message.topic]]
                publisher.publish(message.data)
                published += 1
                unacked[publisher.topic_name] = unacked.get(publisher.topic_name, 0) + 1
                if unacked[publisher.topic_name] >= publisher.qos_profile.depth // 2:
                    # Keep-last history: let reliable readers catch up before older samples
                    # could be overwritten (what makes --rate 0 lossless).
                    publisher.wait_for_all_acked(_duration(ACK_WAIT_S))
                    unacked[publisher.topic_name] = 0
            if not options.loop:
                break
        for publisher in publishers.values():
            publisher.wait_for_all_acked(_duration(5.0))
    print(f"play: published {published} messages", flush=True)
    return 0


def _duration(seconds: float) -> Any:
    from rclpy.duration import Duration
    return Duration(nanoseconds=int(seconds * 1e9))


def add_parser(subparsers: Any) -> None:
    """Register ``play``."""
    p = subparsers.add_parser(
        "play", help="publish the messages of a bag with the recorded timing",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=("Publish the recorded serialized bytes (no re-encoding) on their topics,\n"
                     "spaced like the recorded receive times divided by --rate (0: as fast as\n"
                     "possible). Publishers are reliable keep-last max(100, messages of the topic\n"
                     "up to 10000), transient-local if the recorded publishers were, and wait for\n"
                     "reliable subscribers to acknowledge every half depth, so a reliable\n"
                     "subscriber gets every message even at --rate 0. Split bags play file after\n"
                     "file. Service-event topics and types that cannot be imported are skipped\n"
                     "(one warning). Use --wait-for-subscribers so subscribers that are still\n"
                     "starting do not miss the first messages (exit code 1 if they do not appear)."),
        epilog="examples:\n  msg-tools play bags/run1 --rate 2\n"
               "  msg-tools play bags/run1 --topics /a --remap /a:=/replay/a "
               "--wait-for-subscribers 1 --wait-timeout 10")
    p.add_argument("bag", metavar="DIR", help="bag directory (or .mcap file)")
    p.add_argument("--rate", type=rate_factor, default=1.0, metavar="R",
                   help="speed factor >= 0 (default 1; 0 = as fast as possible)")
    p.add_argument("--topics", nargs="+", metavar="T", help="play only these recorded topics")
    p.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO",
                   help="publish recorded topic FROM on topic TO")
    p.add_argument("--loop", action="store_true", help="start again at the end until stopped")
    p.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                   help="before publishing, wait until every output topic has >= N subscribers")
    p.add_argument("--wait-timeout", type=float, default=10.0, metavar="S",
                   help="give up waiting for subscribers after S seconds (default 10)")

    def run(a: argparse.Namespace) -> int:
        try:
            remap = parse_remaps(a.remap)
        except ValueError as exc:
            print(f"play: {exc}", file=sys.stderr)
            return 2
        return run_play(PlayOptions(bag=a.bag, rate=a.rate, topics=a.topics, remap=remap,
                                    loop=a.loop, wait_for_subscribers=a.wait_for_subscribers,
                                    wait_timeout_s=a.wait_timeout))
    p.set_defaults(func=run)
