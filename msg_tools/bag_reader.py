"""Read rosbag2 MCAP bags (complete or truncated, single or split) written by ``msg-tools record``,
rosbag2 or rosbags.

A split bag lists several files in ``metadata.yaml``'s ``relative_file_paths``;
they are read in that order (without metadata: ``*.mcap`` in natural order of
the ``_<n>`` suffix). Metadata versions 5 to 9 are understood (see
:mod:`msg_tools.metadata`).

>>> for m in read_bag("bags/run1", topics=["/chatter"]):   # doctest: +SKIP
...     print(m.log_time_ns, deserialize(m).data)
"""
from __future__ import annotations

import os
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from .metadata import METADATA_FILE, BagMetadata, read_metadata
from .typesupport import get_message_class

MCAP_MAGIC = b"\x89MCAP0\r\n"
# What a truncated tail can raise inside the mcap stream reader.
TRUNCATION_ERRORS = (McapError, EOFError, struct.error, ValueError, KeyError, IndexError)


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: serialized CDR bytes plus its bag bookkeeping."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass
class TopicSummary:
    """Per-topic line of :class:`BagSummary`."""

    name: str
    type: str
    message_count: int
    serialization_format: str = "cdr"


@dataclass
class FileSummary:
    """One MCAP file of a bag (``info --verbose`` prints one block per file)."""

    path: Path
    complete: bool
    message_count: int
    start_ns: int
    end_ns: int
    size_bytes: int
    chunk_count: int = 0
    compression: str = ""

    @property
    def duration_ns(self) -> int:
        """``end_ns - start_ns`` (0 without messages)."""
        return max(0, self.end_ns - self.start_ns) if self.message_count else 0


@dataclass
class BagSummary:
    """What ``msg-tools info`` prints about a bag (all its files together)."""

    path: Path
    mcap_path: Path
    storage: str
    complete: bool
    message_count: int
    start_ns: int
    end_ns: int
    topics: list[TopicSummary] = field(default_factory=list)
    chunk_count: int = 0
    compression: str = ""
    size_bytes: int = 0
    metadata: BagMetadata | None = None
    files: list[FileSummary] = field(default_factory=list)

    @property
    def duration_ns(self) -> int:
        """``end_ns - start_ns`` (0 for an empty bag)."""
        return max(0, self.end_ns - self.start_ns)


class BagPathError(Exception):
    """The path given as a bag names no bag: nothing was read from it and nothing written."""


class BagNotFoundError(BagPathError, FileNotFoundError):
    """The path does not exist, or is a directory without an MCAP file."""


class NotABagError(BagPathError, ValueError):
    """The path is a file (or holds ``.mcap`` files) that is not MCAP: no ``\\x89MCAP0\\r\\n`` magic."""


def _is_mcap_file(path: Path) -> bool:
    """True when ``path`` starts with the MCAP magic, or is a ``.mcap`` file cut inside the magic
    (a recorder killed before its first write)."""
    with path.open("rb") as f:
        head = f.read(len(MCAP_MAGIC))
    return head == MCAP_MAGIC or (path.suffix == ".mcap" and MCAP_MAGIC.startswith(head))


def _checked(files: list[Path]) -> list[Path]:
    for file in files:
        if not _is_mcap_file(file):
            raise NotABagError(f"{file} is not an MCAP file (no MCAP magic at its start); "
                               "a bag is an .mcap file or a directory of them")
    return files


def _natural_key(path: Path) -> list[Any]:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def find_mcap_files(bag: str | os.PathLike[str]) -> list[Path]:
    """The MCAP files of a bag, in ``relative_file_paths`` order (or ``[bag]`` for a file).

    Every verb that takes a bag goes through here, so a path that is no bag is refused before
    anything is read or written.

    Raises
    ------
    BagNotFoundError
        If the path does not exist or the directory holds no MCAP file (a ``FileNotFoundError``).
    NotABagError
        If the file, or a listed file, is not MCAP (a ``ValueError``).
    """
    path = Path(bag)
    if not path.exists():
        raise BagNotFoundError(f"{path}: no such bag (no file or directory of that name)")
    if not path.is_dir():
        return _checked([path])
    if (path / METADATA_FILE).is_file():
        try:
            listed = [path / name for name in read_metadata(path).relative_file_paths]
        except Exception:  # noqa: BLE001 - broken metadata: fall back to globbing
            listed = []
        present = [p for p in listed if p.is_file()]
        if present:
            return _checked(present)
    files = sorted(path.glob("*.mcap"), key=_natural_key)
    if not files:
        raise BagNotFoundError(f"{path} is not a bag: no .mcap file in it")
    return _checked(files)


def bag_parts(bag: str | os.PathLike[str]) -> list[Path]:
    """Sub-directories of a bag directory that are bags themselves (natural order of their names).

    A job continued after an interruption keeps each continuation as a bag of its own inside
    the first one (``DIR/resume_1/``, ...); ``msg-tools info DIR`` lists them all.
    """
    path = Path(bag)
    if not path.is_dir():
        return []
    return sorted((p for p in path.iterdir()
                   if p.is_dir() and ((p / METADATA_FILE).is_file() or any(p.glob("*.mcap")))),
                  key=_natural_key)


def find_mcap_file(bag: str | os.PathLike[str]) -> Path:
    """The first MCAP file of a bag (see :func:`find_mcap_files`)."""
    return find_mcap_files(bag)[0]


def has_footer(mcap_path: str | os.PathLike[str]) -> bool:
    """True when the file ends with a readable summary/footer (the writer finished)."""
    path = Path(mcap_path)
    with path.open("rb") as f:
        if path.stat().st_size < 2 * len(MCAP_MAGIC) + 20:
            return False
        f.seek(-len(MCAP_MAGIC), os.SEEK_END)
        if f.read() != MCAP_MAGIC:
            return False
        f.seek(0)
        try:
            return make_reader(f).get_summary() is not None
        except TRUNCATION_ERRORS:
            return False


def iter_stream_records(mcap_path: str | os.PathLike[str], emit_chunks: bool = False
                        ) -> Iterator[Any]:
    """All records of an MCAP file in file order; stops quietly at a truncated tail."""
    with Path(mcap_path).open("rb") as f:
        records = StreamReader(f, emit_chunks=emit_chunks).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except TRUNCATION_ERRORS:
                return
            yield record


def _message(schemas: dict[int, Schema], channels: dict[int, Channel], msg: Message) -> BagMessage:
    channel = channels[msg.channel_id]
    schema = schemas.get(channel.schema_id)
    return BagMessage(topic=channel.topic, type_name=schema.name if schema else "",
                      log_time_ns=msg.log_time, publish_time_ns=msg.publish_time,
                      sequence=msg.sequence, data=bytes(msg.data))


def _read_file(mcap_path: Path, wanted: set[str] | None) -> Iterator[BagMessage]:
    if has_footer(mcap_path):
        with mcap_path.open("rb") as f:
            for schema, channel, msg in make_reader(f).iter_messages(
                    topics=list(wanted) if wanted is not None else None, log_time_order=True):
                yield _message({channel.schema_id: schema} if schema else {},
                               {channel.id: channel}, msg)
        return
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for record in iter_stream_records(mcap_path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            if wanted is None or channels[record.channel_id].topic in wanted:
                yield _message(schemas, channels, record)


def read_bag(bag: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Iterate over the messages of a bag directory (or ``.mcap`` file), file after file.

    Complete files are read through their index in log-time order; files
    without a footer (writer killed) are streamed in file order up to the last
    complete chunk. The files of a split bag follow ``relative_file_paths``.

    Parameters
    ----------
    bag
        Bag directory or ``.mcap`` path.
    topics
        Only yield these topics (default: all).
    """
    wanted = set(topics) if topics is not None else None
    for mcap_path in find_mcap_files(bag):
        yield from _read_file(mcap_path, wanted)


def deserialize(message: BagMessage) -> Any:
    """Deserialize a :class:`BagMessage` into its rclpy message object."""
    from rclpy.serialization import deserialize_message
    return deserialize_message(message.data, get_message_class(message.type_name))


def _summarize_file(mcap_path: Path, schemas: dict[int, Schema], channels: dict[int, Channel],
                    counts: dict[str, int]) -> FileSummary:
    """Scan one file; its schemas/channels go into the dicts, per-topic counts into ``counts``."""
    complete = has_footer(mcap_path)
    file_counts: dict[int, int] = {}
    start = end = 0
    chunks = 0
    compression = ""
    if complete:
        with mcap_path.open("rb") as f:
            summary = make_reader(f).get_summary()
        schemas.update(summary.schemas)
        channels.update(summary.channels)
        stats = summary.statistics
        if stats is not None:
            file_counts = dict(stats.channel_message_counts)
            start, end = stats.message_start_time, stats.message_end_time
            chunks = stats.chunk_count
        compression = next((c.compression for c in summary.chunk_indexes), "")
    else:
        first = True
        for record in iter_stream_records(mcap_path, emit_chunks=True):
            if isinstance(record, Chunk):
                chunks += 1
                compression = compression or record.compression
                inner = breakup_chunk(record)
            else:
                inner = [record]
            for rec in inner:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    file_counts[rec.channel_id] = file_counts.get(rec.channel_id, 0) + 1
                    start = rec.log_time if first else min(start, rec.log_time)
                    end = rec.log_time if first else max(end, rec.log_time)
                    first = False
    for cid, channel in channels.items():
        counts[channel.topic] = counts.get(channel.topic, 0) + file_counts.get(cid, 0)
    total = sum(file_counts.values())
    return FileSummary(path=mcap_path, complete=complete, message_count=total,
                       start_ns=start if total else 0, end_ns=end if total else 0,
                       size_bytes=mcap_path.stat().st_size, chunk_count=chunks,
                       compression=compression)


def open_bag_summary(bag: str | os.PathLike[str]) -> BagSummary:
    """Summarise a bag over all its files: from MCAP summaries when complete, else by scanning.

    Topics come from the MCAP channels (in first-seen order) plus any topic
    ``metadata.yaml`` lists without a channel (zero messages).
    """
    mcap_paths = find_mcap_files(bag)
    bag_dir = Path(bag) if Path(bag).is_dir() else mcap_paths[0].parent
    metadata = None
    if (bag_dir / METADATA_FILE).is_file():
        try:
            metadata = read_metadata(bag_dir)
        except Exception:  # noqa: BLE001 - reported as missing metadata
            metadata = None
    counts: dict[str, int] = {}
    topics: dict[str, TopicSummary] = {}
    files = []
    for mcap_path in mcap_paths:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        files.append(_summarize_file(mcap_path, schemas, channels, counts))
        for _cid, channel in sorted(channels.items()):
            if channel.topic not in topics:
                schema = schemas.get(channel.schema_id)
                topics[channel.topic] = TopicSummary(channel.topic, schema.name if schema else "",
                                                     0, channel.message_encoding)
    for info in metadata.topics if metadata else []:
        if info.name not in topics:
            topics[info.name] = TopicSummary(info.name, info.type, 0, info.serialization_format)
    for name, topic in topics.items():
        topic.message_count = counts.get(name, 0)
    with_messages = [f for f in files if f.message_count]
    return BagSummary(
        path=bag_dir, mcap_path=mcap_paths[0], storage="mcap",
        complete=all(f.complete for f in files),
        message_count=sum(f.message_count for f in files),
        start_ns=min((f.start_ns for f in with_messages), default=0),
        end_ns=max((f.end_ns for f in with_messages), default=0),
        topics=list(topics.values()), chunk_count=sum(f.chunk_count for f in files),
        compression=next((f.compression for f in files if f.compression), ""),
        size_bytes=sum(f.size_bytes for f in files), metadata=metadata, files=files)
