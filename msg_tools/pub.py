"""``msg-tools pub``: publish a message given as YAML, like Jazzy's ``ros2 topic pub``.

Behaviour of ``ros2topic/verb/pub.py`` (Jazzy):

* ``VALUES`` is YAML (``yaml.safe_load``) that must be a mapping; it fills a
  default message with ``set_message_fields`` (:mod:`msg_tools.set_message`),
  ``'auto'`` stamps a ``Header`` and ``'now'`` a ``Time`` at every publish.
* Publishes once at start, then every ``1/--rate`` s; ``--once`` / ``--times N``
  stop after 1 / N messages; without them it runs until Ctrl-C.
* ``-w N`` waits for N matching subscriptions first (default 1 with
  ``--once``/``--times``, else 0), printing ``Waiting for at least N matching
  subscription(s)...`` every second; ``--max-wait-time-secs`` bounds the wait.
* Prints ``publisher: beginning loop`` and ``publishing #k: <repr>`` (every
  ``--print`` k-th message); stays alive ``--keep-alive`` s after the last one.
* QoS: the ``--qos-profile`` preset (``default``: reliable, volatile, keep
  last 10) with the ``--qos-*`` overrides.

Differences, on purpose: a bad type, bad YAML or a field that does not fit is
reported before any DDS work, as one line on stderr with exit code 2 (ros2
exits 1, and shows a traceback for unparsable YAML); values are range-checked
(``check_fields=True``; Jazzy's default publishes ``data: 300`` of a uint8
silently wrapped); after the keep-alive,
``pub`` also waits (at most 5 s) until reliable subscribers acknowledged
every message.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable

import yaml

from .graph import TopicNameError, expand_name
from .qos import add_qos_arguments, qos_from_arguments
from .runtime import ros_node, spin_until
from .set_message import set_message_fields
from .typesupport import get_message_class

WAIT_POLL_S = 0.1
ACK_TIMEOUT_S = 5.0


class PubUsageError(ValueError):
    """Bad ``pub`` input: wrong type, bad YAML or a value that does not fit (exit 2)."""


@dataclass(frozen=True)
class PubMessage:
    """The message to publish and its stamp setters (``'auto'`` / ``'now'`` fields)."""

    message: Any
    stamp_setters: tuple[Callable[[Any], None], ...] = ()


def build_message(type_name: str, values: str) -> PubMessage:
    """Parse ``values`` (YAML mapping) into a ``type_name`` message.

    Raises
    ------
    PubUsageError
        With ros2's wording: ``The passed message type is invalid``, ``The
        passed value needs to be a dictionary in YAML format``, ``Failed to
        populate field: ...``.
    """
    try:
        msg_class = get_message_class(type_name)
    except ValueError:
        raise PubUsageError(f"The passed message type is invalid: {type_name!r}") from None
    try:
        mapping = yaml.safe_load(values)
    except yaml.YAMLError as exc:
        first = str(exc).strip().splitlines()[0]
        raise PubUsageError(f"The passed value needs to be in YAML format: {first}") from None
    if not isinstance(mapping, dict):
        raise PubUsageError("The passed value needs to be a dictionary in YAML format")
    msg = msg_class(check_fields=True)   # stricter than Jazzy's default: ranges are checked
    try:
        setters = set_message_fields(msg, mapping, expand_header_auto=True, expand_time_now=True)
    except Exception as exc:  # noqa: BLE001 - rclpy setters raise AssertionError, TypeError, ...
        raise PubUsageError(f"Failed to populate field: {exc}") from None
    return PubMessage(msg, tuple(setters))


def _positive_float(text: str) -> float:
    value = float(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError("value must be positive")
    return value


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError("value must be positive or zero")
    return value


def _wait_for_subscriptions(publisher: Any, wanted: int, max_wait_s: float | None,
                            flag: Any) -> str | None:
    """Wait like ros2 (notice every second); the error text on timeout, else None."""
    polls = 0
    waited = 0.0
    while publisher.get_subscription_count() < wanted and not flag.stopped:
        if polls == 0:
            print(f"Waiting for at least {wanted} matching subscription(s)...", flush=True)
        if max_wait_s is not None and max_wait_s <= waited:
            return (f"Timed out waiting for subscribers: Expected {wanted} subcribers but only "
                    f"got {publisher.get_subscription_count()} subscribers")
        polls = (polls + 1) % 10
        time.sleep(WAIT_POLL_S)
        waited += WAIT_POLL_S
    return None


def run_pub(args: argparse.Namespace) -> int:
    """Publish as described in the module docstring; exit 2 on bad input, 1 on a wait timeout."""
    try:
        to_send = build_message(args.message_type, args.values)
    except PubUsageError as exc:
        print(f"pub: {exc}", file=sys.stderr)
        return 2
    times = 1 if args.once else args.times
    wanted = args.wait_matching_subscriptions
    if wanted is None:
        wanted = int(times != 0)
    if wanted == 0 and args.max_wait_time_secs is not None:
        print("pub: --max-wait-time-secs option is only effective with "
              "--wait-matching-subscriptions, --once or --times", file=sys.stderr)
        return 2
    qos = qos_from_arguments(args)
    with ros_node(args.node_name or "msg_tools_pub", args.ros_args) as (node, flag):
        try:
            topic = expand_name(node, args.topic)
        except TopicNameError as exc:
            print(f"pub: {exc}", file=sys.stderr)
            return 2
        publisher = node.create_publisher(type(to_send.message), topic, qos)
        timed_out = _wait_for_subscriptions(publisher, wanted, args.max_wait_time_secs, flag)
        if timed_out:
            print(f"pub: {timed_out}", file=sys.stderr)
            return 1
        if flag.stopped:
            return 0
        print("publisher: beginning loop", flush=True)
        count = [0]

        def publish_once() -> None:
            if times and count[0] >= times:
                return
            stamp = node.get_clock().now().to_msg()
            for setter in to_send.stamp_setters:
                setter(stamp)
            count[0] += 1
            if args.print and count[0] % args.print == 0:
                print(f"publishing #{count[0]}: {to_send.message!r}\n", flush=True)
            publisher.publish(to_send.message)

        publish_once()
        if times != 1:
            node.create_timer(1.0 / args.rate, publish_once)
            spin_until(node, flag, (lambda: count[0] >= times) if times else None)
        spin_until(node, flag, None, timeout_s=args.keep_alive)
        from rclpy.duration import Duration
        publisher.wait_for_all_acked(Duration(nanoseconds=int(ACK_TIMEOUT_S * 1e9)))
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``pub``."""
    p = subparsers.add_parser(
        "pub", help="publish a message given as YAML (like `ros2 topic pub`)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Fill a TYPE message from the YAML mapping VALUES (as `ros2 topic pub` does:\n"
            "rosidl_runtime_py's set_message_fields; `auto` for a Header and `now` for a\n"
            "Time stamp them at every publish) and publish it once, N times, or at --rate\n"
            "until Ctrl-C. A wrong type, bad YAML or a value that does not fit its field\n"
            "is one line on stderr and exit code 2."),
        epilog=("examples:\n"
                "  msg-tools pub /chatter std_msgs/msg/String 'data: hello' --once\n"
                "  msg-tools pub /x std_msgs/msg/Float32MultiArray '{data: [1.5, 2.5]}' "
                "--times 3 --rate 10\n"
                "  msg-tools pub /diag diagnostic_msgs/msg/DiagnosticArray "
                "'{header: auto, status: [{name: unit, message: ok}]}' -1 -w 1\n"
                "  msg-tools pub job_command std_msgs/msg/String 'data: start' -1 "
                "--ros-args -r __ns:=/cell1"))
    p.add_argument("topic", metavar="TOPIC", help="topic to publish on (relative names join the namespace)")
    p.add_argument("message_type", metavar="TYPE", help="message type, e.g. std_msgs/msg/String")
    p.add_argument("values", nargs="?", default="{}", metavar="VALUES",
                   help="YAML mapping of field values, e.g. 'data: hello' (default {})")
    p.add_argument("-r", "--rate", type=_positive_float, default=1.0, metavar="HZ",
                   help="publishing rate in Hz (default 1)")
    p.add_argument("-p", "--print", type=int, default=1, metavar="N",
                   help="print only every N-th published message (default 1; 0 = none)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("-1", "--once", action="store_true", help="publish one message and exit")
    group.add_argument("-t", "--times", type=_non_negative_int, default=0, metavar="N",
                       help="publish N messages and exit")
    p.add_argument("-w", "--wait-matching-subscriptions", type=_non_negative_int, default=None,
                   metavar="N", help="wait for N matching subscriptions first "
                                     "(default 1 with --once/--times, else 0)")
    p.add_argument("--max-wait-time-secs", type=_positive_float, default=None, metavar="S",
                   help="give up waiting for subscriptions after S s (exit 1)")
    p.add_argument("--keep-alive", type=_positive_float, default=0.1, metavar="S",
                   help="stay alive S s after the last message (default 0.1)")
    p.add_argument("-n", "--node-name", metavar="NAME", help="name of the publishing node")
    add_qos_arguments(p, "publish", "default")
    p.set_defaults(func=run_pub)
