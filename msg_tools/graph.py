"""Queries of the ROS graph: topics, their types, and their publishers' QoS."""
from __future__ import annotations

import time
from typing import Any

from .qos import qos_to_dict

# Topics every node creates; `record --all` skips them unless asked.
HIDDEN_TOPICS = frozenset({"/rosout", "/parameter_events"})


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


def offered_qos_profiles(node: Any, topic: str) -> list[dict[str, Any]]:
    """QoS offered by the current publishers of ``topic`` (rosbag2 v9 dicts)."""
    return [qos_to_dict(info.qos_profile) for info in node.get_publishers_info_by_topic(topic)]
