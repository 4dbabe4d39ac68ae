"""``msg-tools``: the ros2cli / rosbag2 stand-in (record, play, info, reindex, echo, pub, list, hz, export, foxglove),
and ``afm-info`` for AFM instrument files.

Each verb module registers itself with one ``add_parser(subparsers)`` line in
:func:`build_parser`.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
from typing import Sequence

from . import afm_info, discovery, echo, export, foxglove, hz, info, lifecycle, play, pub, record, topics
from .runtime import OneLineErrorParser, RosArgsError, split_ros_args

DESCRIPTION = """\
Echo, record, play and inspect ROS 2 topics and rosbag2 MCAP bags without ros2cli.

DDS stays on loopback (shipped Fast DDS profile) unless ROS_DISCOVERY_SERVER or
SILC_DDS_PEERS select a cell across hosts (msg-tools dds-profile), or SILC_DDS_LOOPBACK=0.
The domain comes from ROS_DOMAIN_ID as usual. ROS arguments follow --ros-args
(e.g. `--ros-args -r __ns:=/cell1` to resolve relative topic names in /cell1).
See docs/msg_tools.md."""


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (one sub-command per verb)."""
    parser = OneLineErrorParser(
        prog="msg-tools", description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Run `msg-tools VERB --help` for the options of one verb.")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    record.add_parser(sub)
    info.add_parsers(sub)
    play.add_parser(sub)
    echo.add_parser(sub)
    pub.add_parser(sub)
    topics.add_parser(sub)
    hz.add_parser(sub)
    export.add_parser(sub)
    lifecycle.add_parser(sub)
    foxglove.add_parser(sub)
    discovery.add_parser(sub)
    afm_info.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``msg-tools`` console script."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else list(argv))
    args = build_parser().parse_args(own)
    args.ros_args = ros_args
    try:
        return int(args.func(args) or 0)
    except RosArgsError as exc:
        print(f"msg-tools: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader of the output went away (`msg-tools info BAG | head`): stop quietly, as a shell tool
        # killed by SIGPIPE does, and keep Python from reporting the flush of the closed pipe at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE


if __name__ == "__main__":
    sys.exit(main())
