"""``msg-tools``: the ros2cli / rosbag2 stand-in (record, play, info, reindex, echo, list, hz, export, foxglove)."""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from . import echo, export, foxglove, hz, info, play, record, topics

DESCRIPTION = """\
Echo, record, play and inspect ROS 2 topics and rosbag2 MCAP bags without ros2cli.

DDS stays on loopback (shipped Fast DDS profile) unless SILC_DDS_LOOPBACK=0.
The domain comes from ROS_DOMAIN_ID as usual. See docs/msg_tools.md."""


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (one sub-command per verb)."""
    parser = argparse.ArgumentParser(
        prog="msg-tools", description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Run `msg-tools VERB --help` for the options of one verb.")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    record.add_parser(sub)
    info.add_parsers(sub)
    play.add_parser(sub)
    echo.add_parser(sub)
    topics.add_parser(sub)
    hz.add_parser(sub)
    export.add_parser(sub)
    foxglove.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``msg-tools`` console script."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
