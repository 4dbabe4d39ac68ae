"""``msg-tools``: the ros2cli / rosbag2 stand-in (record, play, info, reindex, echo, pub, list, hz, export, foxglove),
and ``afm-info`` for AFM instrument files.

Each verb module registers its verbs with ``add_parser(subparsers)``; :data:`VERBS` says which module
registers which verb. A command imports only the module of its verb (as ros2cli loads only the
extension of the verb it runs): ``msg-tools record`` never imports numpy, the AFM readers or the
bag reader. ``msg-tools --help`` and an unknown verb import them all, to list every verb.
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from typing import Sequence

from .runtime import OneLineErrorParser, RosArgsError, split_ros_args

DESCRIPTION = """\
Echo, record, play and inspect ROS 2 topics and rosbag2 MCAP bags without ros2cli.

DDS stays on loopback (shipped Fast DDS profile) unless ROS_DISCOVERY_SERVER or
SILC_DDS_PEERS select a cell across hosts (msg-tools dds-profile), or SILC_DDS_LOOPBACK=0.
The domain comes from ROS_DOMAIN_ID as usual. ROS arguments follow --ros-args
(e.g. `--ros-args -r __ns:=/cell1` to resolve relative topic names in /cell1).
See docs/msg_tools.md."""


#: Every verb and the module of this package that registers it, in the order ``msg-tools --help`` lists them.
VERBS = {"record": "record", "info": "info", "reindex": "info", "play": "play", "echo": "echo", "pub": "pub",
         "list": "topics", "hz": "hz", "export": "export", "lifecycle": "lifecycle", "foxglove": "foxglove",
         "discovery-server": "discovery", "dds-profile": "discovery", "afm-info": "afm_info"}


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    """The argument parser: the sub-commands of ``verb``'s module only, or of every verb (``None`` or unknown)."""
    parser = OneLineErrorParser(
        prog="msg-tools", description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Run `msg-tools VERB --help` for the options of one verb.")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    modules = [VERBS[verb]] if verb in VERBS else dict.fromkeys(VERBS.values())
    for name in modules:
        importlib.import_module(f"{__package__}.{name}").add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``msg-tools`` console script."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else list(argv))
    args = build_parser(own[0] if own else None).parse_args(own)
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
