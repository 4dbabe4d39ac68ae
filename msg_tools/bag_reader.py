"""Read rosbag2 MCAP bags (complete or truncated) written by ``msg-tools record`` or rosbag2.

>>> for m in read_bag("bags/run1", topics=["/chatter"]):   # doctest: +SKIP
...     print(m.log_time_ns, deserialize(m).data)
"""
from __future__ import annotations

import os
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
class BagSummary:
    """What ``msg-tools info`` prints about a bag."""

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

    @property
    def duration_ns(self) -> int:
        """``end_ns - start_ns`` (0 for an empty bag)."""
        return max(0, self.end_ns - self.start_ns)


def find_mcap_file(bag: str | os.PathLike[str]) -> Path:
    """The MCAP file of a bag directory (from ``metadata.yaml`` if present), or ``bag`` itself."""
    path = Path(bag)
    if path.is_file():
        return path
    if (path / METADATA_FILE).is_file():
        try:
            names = read_metadata(path).relative_file_paths
            if names and (path / names[0]).is_file():
                return path / names[0]
        except Exception:  # noqa: BLE001 - broken metadata: fall back to globbing
            pass
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"no .mcap file in {path}")
    return files[0]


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


def read_bag(bag: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Iterate over the messages of a bag directory (or ``.mcap`` file).

    Complete files are read through their index in log-time order; files
    without a footer (writer killed) are streamed in file order up to the last
    complete chunk.

    Parameters
    ----------
    bag
        Bag directory or ``.mcap`` path.
    topics
        Only yield these topics (default: all).
    """
    mcap_path = find_mcap_file(bag)
    wanted = set(topics) if topics is not None else None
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


def deserialize(message: BagMessage) -> Any:
    """Deserialize a :class:`BagMessage` into its rclpy message object."""
    from rclpy.serialization import deserialize_message
    return deserialize_message(message.data, get_message_class(message.type_name))


def open_bag_summary(bag: str | os.PathLike[str]) -> BagSummary:
    """Summarise a bag: from its MCAP summary when complete, else by scanning what is readable."""
    mcap_path = find_mcap_file(bag)
    bag_dir = Path(bag) if Path(bag).is_dir() else mcap_path.parent
    metadata = None
    if (bag_dir / METADATA_FILE).is_file():
        try:
            metadata = read_metadata(bag_dir)
        except Exception:  # noqa: BLE001 - reported as missing metadata
            metadata = None
    complete = has_footer(mcap_path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    start = end = 0
    chunks = 0
    compression = ""
    if complete:
        with mcap_path.open("rb") as f:
            summary = make_reader(f).get_summary()
        schemas, channels = dict(summary.schemas), dict(summary.channels)
        stats = summary.statistics
        if stats is not None:
            counts = dict(stats.channel_message_counts)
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
                    counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                    start = rec.log_time if first else min(start, rec.log_time)
                    end = rec.log_time if first else max(end, rec.log_time)
                    first = False
    topics = []
    for cid, channel in sorted(channels.items()):
        schema = schemas.get(channel.schema_id)
        topics.append(TopicSummary(channel.topic, schema.name if schema else "",
                                   counts.get(cid, 0), channel.message_encoding))
    return BagSummary(path=bag_dir, mcap_path=mcap_path, storage="mcap", complete=complete,
                      message_count=sum(counts.values()), start_ns=start, end_ns=end,
                      topics=topics, chunk_count=chunks, compression=compression,
                      size_bytes=mcap_path.stat().st_size, metadata=metadata)
