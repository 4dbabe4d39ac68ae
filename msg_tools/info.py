"""``msg-tools info`` and ``msg-tools reindex``: inspect and repair bag directories."""
from __future__ import annotations

import argparse
import datetime as dt
import sys
from typing import Any

from .bag_reader import BagSummary, open_bag_summary
from .reindex import reindex


def _stamp(ns: int) -> str:
    when = dt.datetime.fromtimestamp(ns / 1e9, tz=dt.timezone.utc)
    return f"{when:%b %d %Y %H:%M:%S.%f}"[:-3] + f" UTC ({ns / 1e9:.9f})"


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"


def format_info(summary: BagSummary) -> str:
    """Human-readable report in the style of ``ros2 bag info``."""
    lines = [
        f"Files:             {summary.mcap_path.name}",
        f"Bag path:          {summary.path}",
        f"Bag size:          {_size(summary.size_bytes)}",
        f"Storage id:        {summary.storage}",
        f"Compression:       {summary.compression or 'none'} "
        f"({summary.chunk_count} chunks)",
        f"Duration:          {summary.duration_ns / 1e9:.3f}s",
    ]
    if summary.message_count:
        lines += [f"Start:             {_stamp(summary.start_ns)}",
                  f"End:               {_stamp(summary.end_ns)}"]
    lines.append(f"Messages:          {summary.message_count}")
    width = max((len(t.name) for t in summary.topics), default=0)
    for i, t in enumerate(summary.topics):
        label = "Topic information: " if i == 0 else " " * 19
        lines.append(f"{label}Topic: {t.name:<{width}} | Type: {t.type} | "
                     f"Count: {t.message_count} | Serialization Format: {t.serialization_format}")
    if not summary.topics:
        lines.append("Topic information: (none)")
    if summary.complete:
        lines.append("Status:            complete")
    else:
        lines.append(f"Status:            INCOMPLETE: no summary/footer (writer was killed); "
                     f"run `msg-tools reindex {summary.path}`")
    if summary.metadata is None:
        lines.append("Warning:           metadata.yaml missing or unreadable")
    return "\n".join(lines)


def run_info(bag: str) -> int:
    """Print the report of ``bag``; exit code 1 if it cannot be read."""
    try:
        summary = open_bag_summary(bag)
    except (FileNotFoundError, OSError) as exc:
        print(f"info: {exc}", file=sys.stderr)
        return 1
    print(format_info(summary))
    return 0


def run_reindex(bag: str, compression: str, force: bool) -> int:
    """Repair ``bag`` and report what was recovered."""
    try:
        result = reindex(bag, compression=compression, force=force)
    except (FileNotFoundError, OSError) as exc:
        print(f"reindex: {exc}", file=sys.stderr)
        return 1
    if result.already_complete:
        print(f"reindex: {result.mcap_path} is already complete (use --force to rewrite)")
    else:
        print(f"reindex: recovered {result.message_count} messages into {result.mcap_path}; "
              f"original kept as {result.backup_path}")
    return 0


def add_parsers(subparsers: Any) -> None:
    """Register ``info`` and ``reindex``."""
    p = subparsers.add_parser(
        "info", help="summarise a bag (like `ros2 bag info`)",
        description="Print path, storage, duration, start/end, message counts and per-topic "
                    "type/count/serialization format. A file whose writer was killed is "
                    "reported as INCOMPLETE with what could be read.")
    p.add_argument("bag", metavar="DIR", help="bag directory (or .mcap file)")
    p.set_defaults(func=lambda a: run_info(a.bag))
    p = subparsers.add_parser(
        "reindex", help="complete a bag whose recorder was killed",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=("Copy every readable record (all complete chunks) of DIR's .mcap into a new\n"
                     "file with summary, indexes and footer, keep the original as\n"
                     "<name>.mcap.orig, replace the file atomically and rewrite metadata.yaml."))
    p.add_argument("bag", metavar="DIR", help="bag directory (or .mcap file)")
    p.add_argument("--compression", choices=("zstd", "none"), default="zstd",
                   help="chunk compression of the rebuilt file (default zstd)")
    p.add_argument("--force", action="store_true", help="rewrite even a complete file")
    p.set_defaults(func=lambda a: run_reindex(a.bag, a.compression, a.force))
