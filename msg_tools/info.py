"""``msg-tools info`` and ``msg-tools reindex``: inspect and repair bag directories."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from .bag_reader import BagPathError, BagSummary, TopicSummary, bag_parts, open_bag_summary
from .reindex import reindex

LABEL_WIDTH = 19   # "Topic information: ": every value starts in column 20
SERVICE_EVENT_SUFFIX = "/_service_event"
SORT_KEYS = {"name": lambda t: t.name, "type": lambda t: t.type, "count": lambda t: t.message_count}


def format_seconds(ns: int) -> str:
    """``<s>.<9-digit ns>`` from integer nanoseconds (no float anywhere)."""
    sign = "-" if ns < 0 else ""
    sec, frac = divmod(abs(int(ns)), 1_000_000_000)
    return f"{sign}{sec}.{frac:09d}"


def format_time_point(ns: int) -> str:
    """``May  4 2024 10:34:53.484262426 (1714818893.484262426)`` in local time, as rosbag2.

    The date is ``%b %e %Y`` and the time ``%H:%M:%S`` of ``localtime`` (the
    ``TZ`` environment variable applies), then the nanoseconds.
    """
    sec, frac = divmod(int(ns), 1_000_000_000)
    when = time.localtime(sec)
    return (f"{time.strftime('%b', when)} {when.tm_mday:>2} {when.tm_year} "
            f"{time.strftime('%H:%M:%S', when)}.{frac:09d} ({format_seconds(ns)})")


def format_file_size(n: int) -> str:
    """``123 B``, ``45.6 KiB``, ... (rosbag2's ``format_file_size``: 1024 steps, one decimal)."""
    size = float(n)
    units = ("B", "KiB", "MiB", "GiB", "TiB")
    index = 0
    while size >= 1024 and index < len(units) - 1:
        size /= 1024
        index += 1
    return f"{size:.0f} {units[index]}" if index == 0 else f"{size:.1f} {units[index]}"


def _labelled(label: str, lines: list[str]) -> list[str]:
    """``label`` padded to the value column, then ``lines`` aligned under the first one."""
    head = label.ljust(LABEL_WIDTH)
    if not lines:
        return [head]
    return [head + lines[0]] + [" " * LABEL_WIDTH + line for line in lines[1:]]


def is_service_event_topic(topic: TopicSummary) -> bool:
    """Service introspection topics (``<service>/_service_event``, type ``pkg/srv/X_Event``)."""
    return topic.name.endswith(SERVICE_EVENT_SUFFIX)


def ordered_topics(summary: BagSummary, sort: str | None = None) -> list[TopicSummary]:
    """The topics in Jazzy's order, the metadata's (``topics_with_message_count``; topics only the files name
    follow, in file order), or sorted by ``sort`` (a key of :data:`SORT_KEYS`, our own extra)."""
    if sort:
        return sorted(summary.topics, key=SORT_KEYS[sort])
    rank = {info.name: i for i, info in enumerate(summary.metadata.topics if summary.metadata else [])}
    return sorted(summary.topics, key=lambda t: rank.get(t.name, len(rank)))


def format_info(summary: BagSummary, *, sort: str | None = None, verbose: bool = False) -> str:
    """The report of ``ros2 bag info`` (Jazzy layout), then our own lines.

    rosbag2's part (``format_bag_meta_data``): an empty first line, ``Files:``
    (one per line), ``Bag size:``, ``Storage id:``, ``ROS Distro:``,
    ``Duration:``, ``Start:``, ``End:``, ``Messages:``, ``Topic information:``
    (``Topic: | Type: | Count: | Serialization Format:``, in the metadata's order or sorted
    by ``sort``), ``Service:`` and ``Service information:`` for service-event topics;
    ``Messages:`` counts the topics' messages, not the service events (as Jazzy). Ours
    after it: ``Custom data:`` (the bag's ``custom_data``), ``Chunks:``,
    ``Status:`` and, with ``verbose``, one ``File:`` line per MCAP file.
    """
    metadata = summary.metadata
    files = metadata.relative_file_paths if metadata and metadata.relative_file_paths else \
        [f.path.name for f in summary.files]
    distro = (metadata.ros_distro if metadata else "") or "unknown"
    ordered = ordered_topics(summary, sort)
    topics = [t for t in ordered if not is_service_event_topic(t)]
    services = [t for t in ordered if is_service_event_topic(t)]
    lines = [""]
    lines += _labelled("Files:", files)
    lines += _labelled("Bag size:", [format_file_size(summary.size_bytes)])
    lines += _labelled("Storage id:", [summary.storage])
    lines += _labelled("ROS Distro:", [distro])
    lines += _labelled("Duration:", [format_seconds(summary.duration_ns) + "s"])
    lines += _labelled("Start:", [format_time_point(summary.start_ns)])
    lines += _labelled("End:", [format_time_point(summary.end_ns)])
    lines += _labelled("Messages:", [str(summary.message_count - sum(t.message_count for t in services))])
    lines += _labelled("Topic information:", [
        f"Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | "
        f"Serialization Format: {t.serialization_format}" for t in topics])
    lines += _labelled("Service:", [str(len(services))])
    service_label = "Service information: "
    service_lines = [
        f"Service: {t.name[:-len(SERVICE_EVENT_SUFFIX)]} | Type: "
        f"{t.type[:-len('_Event')] if t.type.endswith('_Event') else t.type} | "
        f"Event Count: {t.message_count} | Serialization Format: {t.serialization_format}"
        for t in services]
    lines.append(service_label + (service_lines[0] if service_lines else ""))
    lines += [" " * len(service_label) + line for line in service_lines[1:]]
    custom = metadata.custom_data if metadata else {}
    lines += _labelled("Custom data:", [f"{k}: {v}" for k, v in custom.items()] or ["(none)"])
    lines += _labelled("Chunks:", [f"{summary.chunk_count} ({summary.compression or 'none'})"])
    if summary.complete:
        lines += _labelled("Status:", ["complete"])
    else:
        lines += _labelled("Status:", [f"INCOMPLETE: no summary/footer (writer was killed); "
                                       f"run `msg-tools reindex {summary.path}`"])
    if metadata is None:
        lines += _labelled("Warning:", ["metadata.yaml missing or unreadable"])
    if verbose:
        lines += _labelled("File:", [
            f"{f.path.name} | Size: {format_file_size(f.size_bytes)} | "
            f"Start: {format_seconds(f.start_ns)} | Duration: {format_seconds(f.duration_ns)}s | "
            f"Messages: {f.message_count} | Chunks: {f.chunk_count} | "
            f"{'complete' if f.complete else 'INCOMPLETE'}" for f in summary.files])
    return "\n".join(lines)


def _part_status(summary: BagSummary) -> str:
    if summary.complete:
        return "complete"
    return f"INCOMPLETE: run `msg-tools reindex {summary.path}`"


def _read_part(part: Path) -> BagSummary | str:
    try:
        return open_bag_summary(part)
    except (BagPathError, OSError) as exc:
        return f"{part.name}/ | unreadable: {exc}"


def format_parts(summary: BagSummary, parts: list[BagSummary | str]) -> str:
    """``Parts:`` lines of a bag directory that holds bags of its own (a resumed job's
    ``resume_<k>/``): one line per part, the top-level bag first, each complete or not."""
    lines = [f"./ | Messages: {summary.message_count} | Duration: "
             f"{format_seconds(summary.duration_ns)}s | {_part_status(summary)}"]
    lines += [part if isinstance(part, str) else
              f"{part.path.name}/ | Messages: {part.message_count} | Duration: "
              f"{format_seconds(part.duration_ns)}s | {_part_status(part)}" for part in parts]
    complete = sum(not isinstance(s, str) and s.complete for s in [summary, *parts])
    lines.append(f"{complete} of {len(parts) + 1} parts complete; the report above is of ./ only "
                 f"(run `msg-tools info` on a part for its own)")
    return "\n".join(_labelled("Parts:", lines))


def run_info(bag: str, sort: str | None = None, verbose: bool = False,
             topic_names_only: bool = False) -> int:
    """Print the report of ``bag``; exit code 2 if it is no bag, 1 if it cannot be read."""
    try:
        summary = open_bag_summary(bag)
        parts = [_read_part(part) for part in bag_parts(bag)]
    except BagPathError as exc:
        print(f"info: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"info: {exc}", file=sys.stderr)
        return 1
    if topic_names_only:
        for topic in ordered_topics(summary, sort):
            print(topic.name)
        return 0
    print(format_info(summary, sort=sort, verbose=verbose))
    if parts:
        print(format_parts(summary, parts))
    return 0


def run_reindex(bag: str, compression: str, force: bool) -> int:
    """Repair ``bag`` and report what was recovered."""
    try:
        result = reindex(bag, compression=compression, force=force)
    except BagPathError as exc:
        print(f"reindex: {exc}; nothing written", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"reindex: {exc}", file=sys.stderr)
        return 1
    if result.already_complete:
        print(f"reindex: {result.mcap_path} is already complete (use --force to rewrite)")
    else:
        print(f"reindex: recovered {result.message_count} messages into {result.mcap_path}; "
              f"original kept as {result.backup_path}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``info`` and ``reindex``."""
    p = subparsers.add_parser(
        "info", help="summarise a bag (the layout of `ros2 bag info`)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Print what Jazzy's `ros2 bag info` prints (files, size, storage, ROS distro,\n"
            "duration, start and end in local time with nanoseconds, messages, one line\n"
            "per topic, services), counted over every file of a split bag, then the\n"
            "bag's custom_data, its chunks and whether it is complete. A file whose\n"
            "writer was killed is reported as INCOMPLETE with what could be read."),
        epilog="examples:\n  msg-tools info bags/test4_seed0\n"
               "  msg-tools info bags/run1 --verbose --sort count\n"
               "  msg-tools info bags/run1 -t")
    p.add_argument("bag", metavar="DIR", help="bag directory (or .mcap file)")
    p.add_argument("-s", "--sort", choices=sorted(SORT_KEYS), default=None,
                   help="order of the topic lines (default: the metadata's, as Jazzy's `ros2 bag info`, "
                        "which has no --sort)")
    p.add_argument("-t", "--topic-name", action="store_true",
                   help="print only the topic names, one per line")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="also print one line per file (size, start, duration, messages)")
    p.set_defaults(func=lambda a: run_info(a.bag, a.sort, a.verbose, a.topic_name))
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
