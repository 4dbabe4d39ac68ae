"""``msg-tools echo``: print the messages of a topic exactly as Jazzy's ``ros2 topic echo`` does.

Per message (``ros2topic/verb/echo.py``, ``_subscriber_callback``):

* YAML (default): ``message_to_yaml(msg)`` then ``---`` (see :mod:`msg_tools.convert`);
  with ``--include-message-info`` the message info dict as YAML and ``---`` first.
* ``--csv``: ``message_to_csv(msg)`` on one line (message info values first with ``-i``).
* ``--field a.b``: the sub-field; a sub-field that is not a message (a number,
  a string, an ``array('f', [...])``) is printed with ``print(value)`` and ``---``.
* ``--raw``: the serialized bytes, ``print(b'...')`` and ``---``.

QoS (``choose_qos``): the ``sensor_data`` preset (best effort, keep last 5),
made reliable / transient-local when every publisher offers it; any
``--qos-*`` option replaces the adaptation by the preset plus overrides.
"""
from __future__ import annotations

import argparse
import builtins
import sys
from dataclasses import dataclass
from typing import Any, Callable

import yaml

from .convert import message_to_csv, message_to_yaml
from .graph import TopicNameError, expand_name, resolve_topic_type
from .qos import add_qos_arguments, subscription_qos_for
from .runtime import ros_node, spin_until
from .typesupport import get_message_class

DEFAULT_TRUNCATE_LENGTH = 128
DISCOVERY_WAIT_S = 10.0


class EchoUsageError(ValueError):
    """Bad ``echo`` input (field path, filter expression, type): exit code 2."""


@dataclass(frozen=True)
class EchoFormat:
    """How each message is rendered (the pure part of ``echo``)."""

    csv: bool = False
    field: tuple[str, ...] = ()
    truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH
    no_arr: bool = False
    no_str: bool = False
    flow_style: bool = False
    include_message_info: bool = False

    def __post_init__(self) -> None:
        if self.truncate_length is not None and self.truncate_length < 0:
            raise EchoUsageError("truncate length must be a non-negative integer")

    def select(self, msg: Any) -> Any:
        """The ``--field`` sub-value of ``msg`` (``msg`` itself without a field)."""
        value = msg
        for name in self.field:
            try:
                value = getattr(value, name)
            except AttributeError as exc:
                raise EchoUsageError(f"Invalid field '{'.'.join(self.field)}': {exc}") from None
        return value

    def render(self, msg: Any, info: dict[str, Any] | None = None) -> str:
        """The exact text ``ros2 topic echo`` writes to stdout for one message."""
        value = self.select(msg)
        prefix = ""
        if not hasattr(value, "__slots__"):   # a primitive, a sequence or --raw bytes
            if self.include_message_info and info is not None:
                prefix = f"---Got new message, message info:---\n{info}\n---Message data:---\n"
            return f"{prefix}{value}\n---\n"
        options = dict(truncate_length=self.truncate_length, no_arr=self.no_arr,
                       no_str=self.no_str)
        if self.csv:
            line = message_to_csv(value, **options)
            if self.include_message_info and info is not None:
                line = f"{','.join(str(x) for x in info.values())},{line}"
            return line + "\n"
        if self.include_message_info and info is not None:
            prefix = yaml.dump(info) + "---\n"
        return prefix + message_to_yaml(value, flow_style=self.flow_style, **options) + "---\n"


def parse_field(text: str | None) -> tuple[str, ...]:
    """``'a.b'`` to ``('a', 'b')`` (empty parts dropped, as ros2topic does)."""
    if text is None:
        return ()
    parts = tuple(p for p in text.split(".") if p)
    if not parts:
        raise EchoUsageError(f"Invalid field value '{text}'")
    return parts


def compile_filter(expr: str | None) -> Callable[[Any], Any] | None:
    """``--filter`` expression as a function of the message ``m``."""
    if not expr:
        return None
    try:
        code = compile(expr, "<--filter>", "eval")
    except SyntaxError as exc:
        raise EchoUsageError(f"--filter {expr!r} is not a Python expression: {exc.msg}") from None
    return lambda m: eval(code, {"__builtins__": builtins}, {"m": m})  # noqa: S307 - as ros2


def _lost_message_notice(status: Any) -> None:
    sys.stdout.write(f"A message was lost!!!\n\ttotal count change:{status.total_count_change}"
                     f"\n\ttotal count: {status.total_count}---\n")
    sys.stdout.flush()


def _subscribe(node: Any, msg_class: type, topic: str, callback: Callable, qos: Any, raw: bool,
               report_lost: bool) -> Any:
    from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError

    if report_lost:
        try:
            return node.create_subscription(
                msg_class, topic, callback, qos, raw=raw,
                event_callbacks=SubscriptionEventCallbacks(message_lost=_lost_message_notice))
        except UnsupportedEventTypeError:
            pass
    return node.create_subscription(msg_class, topic, callback, qos, raw=raw)


def run_echo(args: argparse.Namespace) -> int:
    """Echo until ``--once``/``--count``, ``--timeout``, or a signal; see the module docstring."""
    try:
        fmt = EchoFormat(csv=args.csv, field=parse_field(args.field),
                         truncate_length=None if args.full_length else args.truncate_length,
                         no_arr=args.no_arr, no_str=args.no_str, flow_style=args.flow_style,
                         include_message_info=args.include_message_info)
        keep = compile_filter(args.filter_expr)
    except EchoUsageError as exc:
        print(f"echo: {exc}", file=sys.stderr)
        return 2
    count = 1 if args.once else args.count
    type_name = args.message_type or args.type_name
    with ros_node("msg_tools_echo", args.ros_args) as (node, flag):
        try:
            topic = expand_name(node, args.topic)
        except TopicNameError as exc:
            print(f"echo: {exc}", file=sys.stderr)
            return 2
        if type_name is not None:
            try:
                get_message_class(type_name)
            except ValueError as exc:
                print(f"echo: {exc}", file=sys.stderr)
                return 2
        wait = args.timeout if args.timeout is not None else DISCOVERY_WAIT_S
        msg_class = resolve_topic_type(node, topic, type_name, wait, flag, "echo")
        if msg_class is None:
            return 0 if flag.stopped else 1
        if not args.raw:
            try:
                fmt.select(msg_class())
            except EchoUsageError as exc:
                print(f"echo: {exc}", file=sys.stderr)
                return 2
        printed = [0]
        failure: list[str] = []

        def on_message(msg: Any, info: dict[str, Any]) -> None:
            if failure or (count is not None and printed[0] >= count):
                return
            try:
                if keep is not None and not keep(fmt.select(msg)):
                    return
                text = fmt.render(msg, info)
            except Exception as exc:  # noqa: BLE001 - a bad --filter/--field ends echo with one line
                failure.append(f"{type(exc).__name__}: {exc}")
                flag.stop("error")
                return
            printed[0] += 1
            sys.stdout.write(text)
            sys.stdout.flush()

        qos = subscription_qos_for(
            args, [i.qos_profile for i in node.get_publishers_info_by_topic(topic)],
            notice=lambda line: print(line, flush=True))
        _subscribe(node, msg_class, topic, on_message, qos, args.raw, not args.no_lost_messages)
        done = (lambda: printed[0] >= count) if count is not None else None
        finished = spin_until(node, flag, done, timeout_s=args.timeout)
        if failure:
            print(f"echo: {failure[0]}", file=sys.stderr)
            return 2
        if count is not None and not finished and not flag.stopped:
            print(f"echo: got {printed[0]} of {count} messages on {topic} within "
                  f"{args.timeout:g} s", file=sys.stderr)
            return 1
    return 0


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError("value must be non-negative integer")
    return value


def add_parser(subparsers: Any) -> None:
    """Register ``echo``."""
    p = subparsers.add_parser(
        "echo", help="print messages of a topic (exactly like `ros2 topic echo`)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Print each message as `ros2 topic echo` (Jazzy) does: the YAML of\n"
            "rosidl_runtime_py's message_to_yaml, then `---`. Arrays, strings and bytes\n"
            "longer than --truncate-length (128) are cut, with a last element '...'.\n"
            "A `byte` prints as a one-character string (level: \"\\x02\"). Relative topic\n"
            "names are resolved in the node's namespace (`--ros-args -r __ns:=/cell1`).\n"
            "The QoS adapts to the publishers (reliable / transient-local only when every\n"
            "publisher is) unless a --qos-* option is given.\n\n"
            "Without a ros2 daemon the graph is watched up to --timeout (default 10 s)\n"
            "for the topic's type; give the type to skip that."),
        epilog=("examples:\n"
                "  msg-tools echo /chatter\n"
                "  msg-tools echo /cell/height_map --once --no-arr\n"
                "  msg-tools echo /diagnostics diagnostic_msgs/msg/DiagnosticArray "
                "--field status --csv\n"
                "  msg-tools echo height_map --ros-args -r __ns:=/cell1\n"
                "  msg-tools echo /x std_msgs/msg/Float32MultiArray --count 3 --full-length "
                "--timeout 20"))
    p.add_argument("topic", metavar="TOPIC", help="topic to echo (relative names join the namespace)")
    p.add_argument("message_type", nargs="?", metavar="TYPE",
                   help="message type (pkg/msg/Type); default: taken from the graph")
    p.add_argument("--type", dest="type_name", metavar="TYPE", help=argparse.SUPPRESS)
    add_qos_arguments(p, "subscribe", "sensor_data")
    p.add_argument("--csv", action="store_true",
                   help="one line per message: every leaf value separated by commas")
    p.add_argument("--field", metavar="A.B", help="echo only this (sub-)field, e.g. header.stamp")
    p.add_argument("--full-length", "-f", action="store_true",
                   help="print arrays, bytes and strings in full (no truncation)")
    p.add_argument("--truncate-length", "-l", type=_non_negative_int,
                   default=DEFAULT_TRUNCATE_LENGTH, metavar="N",
                   help=f"truncate arrays, bytes and strings after N elements "
                        f"(default {DEFAULT_TRUNCATE_LENGTH})")
    p.add_argument("--no-arr", action="store_true", help="print array fields as their type and length")
    p.add_argument("--no-str", action="store_true", help="print string fields as their length")
    p.add_argument("--flow-style", action="store_true", help="print sequences in YAML flow style [a, b]")
    p.add_argument("--no-lost-messages", action="store_true",
                   help="do not report messages the middleware lost")
    p.add_argument("--raw", action="store_true", help="print the serialized bytes")
    p.add_argument("--filter", dest="filter_expr", metavar="EXPR",
                   help="print only messages for which the Python expression EXPR of `m` is true, "
                        "e.g. \"m.data > 0.5\"")
    p.add_argument("--once", action="store_true", help="print the first message and exit")
    p.add_argument("--count", type=int, metavar="N", help="print N messages and exit")
    p.add_argument("--include-message-info", "-i", action="store_true",
                   help="also print each message's info (timestamps, sequence numbers)")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="wait at most S s for the topic to appear (default 10) and then end "
                        "after S s; with --once/--count, exit 1 if the messages did not come")
    p.set_defaults(func=run_echo)
