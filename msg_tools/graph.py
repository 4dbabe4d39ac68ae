"""Queries of the ROS graph: topic names, their types, and their publishers' QoS."""
from __future__ import annotations

import sys
import time
from typing import Any

from .qos import qos_to_dict
from .typesupport import get_message_class

# Topics every node creates; `record --all` skips them unless asked.
HIDDEN_TOPICS = frozenset({"/rosout", "/parameter_events"})


class TopicNameError(ValueError):
    """A topic name that does not expand to a valid fully qualified name."""


def expand_name(node: Any, topic: str) -> str:
    """Fully qualified name of ``topic`` for ``node`` (relative names join its namespace).

    As ros2topic's ``get_msg_class``: ``rclpy.expand_topic_name`` with the
    node's name and namespace (``--ros-args -r __ns:=/cell1`` sets it), then
    ``validate_full_topic_name``.

    Raises
    ------
    TopicNameError
        If the name is invalid.
    """
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name

    try:
        expanded = expand_topic_name(topic, node.get_name(), node.get_namespace())
        validate_full_topic_name(expanded)
    except (ValueError, InvalidTopicNameException) as exc:
        raise TopicNameError(str(exc).strip().splitlines()[0]) from None
    return expanded


def topic_types(node: Any) -> dict[str, list[str]]:
    """``{topic: [type, ...]}`` currently visible in the graph."""
    return {name: list(types) for name, types in node.get_topic_names_and_types()}


def wait_for_topic_type(node: Any, topic: str, timeout_s: float, flag: Any = None) -> str | None:
    """Spin until ``topic`` appears in the graph; return its (first) type or None on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not (flag is not None and flag.stopped):
        types = topic_types(node).get(topic)
        if types:
            return types[0]
        time.sleep(0.05)  # discovery runs in the middleware's own threads
    return None


def resolve_topic_type(node: Any, topic: str, type_name: str | None, timeout_s: float,
                       flag: Any, verb: str) -> type | None:
    """Message class for the fully qualified ``topic``: ``type_name`` or the graph's type.

    Without ``type_name`` the graph is watched for ``timeout_s`` (there is no
    ros2 daemon that already knows it). Prints one line and returns None when
    the type cannot be determined.
    """
    if type_name is None:
        type_name = wait_for_topic_type(node, topic, timeout_s, flag)
        if type_name is None and flag.stopped:
            return None
        if type_name is None:
            print(f"{verb}: topic {topic} did not appear within {timeout_s:g} s: could not "
                  f"determine the type for the passed topic (give the type to subscribe anyway)",
                  file=sys.stderr)
            return None
    try:
        return get_message_class(type_name)
    except ValueError as exc:
        print(f"{verb}: {exc}", file=sys.stderr)
        return None


def offered_qos_profiles(node: Any, topic: str) -> list[dict[str, Any]]:
    """QoS offered by the current publishers of ``topic`` (rosbag2 v9 dicts)."""
    return [qos_to_dict(info.qos_profile) for info in node.get_publishers_info_by_topic(topic)]
