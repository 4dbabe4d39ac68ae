"""``msg-tools list``: topics visible in the ROS graph."""
from __future__ import annotations

import time
from typing import Any

from .graph import topic_types
from .runtime import ros_node


def run_list(show_types: bool, wait_s: float) -> int:
    """Print one topic per line (``topic [type]`` with ``-t``) after ``wait_s`` of discovery."""
    with ros_node("msg_tools_list") as (node, flag):
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and not flag.stopped:
            time.sleep(0.05)
        for name, types in sorted(topic_types(node).items()):
            print(f"{name} [{', '.join(types)}]" if show_types else name)
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``list``."""
    p = subparsers.add_parser(
        "list", help="list topics in the graph (like `ros2 topic list`)",
        description="Wait briefly for DDS discovery, then print every topic of the domain.")
    p.add_argument("-t", "--show-types", action="store_true", help="also print each topic's type")
    p.add_argument("--wait", type=float, default=2.0, metavar="S",
                   help="DDS discovery time before listing (default 2 s; raise it on a loaded machine)")
    p.set_defaults(func=lambda a: run_list(a.show_types, a.wait))
