"""Complete an MCAP bag whose writer was killed (no summary, index or footer).

Every record that can be read from the original file (schemas, channels and
the messages of all *complete* chunks) is copied into a new file
``<name>.mcap.reindex.tmp`` with a fresh :class:`~msg_tools.bag_writer.BagWriter`-style
layout (chunks, message indexes, summary, footer). The original is renamed to
``<name>.mcap.orig`` and the new file is moved into place with ``os.replace``,
then ``metadata.yaml`` is rewritten with the real counts.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, Writer

from .bag_reader import find_mcap_file, has_footer, iter_stream_records
from .metadata import METADATA_FILE, BagMetadata, TopicInfo, read_metadata, write_metadata
from .bag_writer import DEFAULT_CHUNK_SIZE, LIBRARY


@dataclass
class ReindexResult:
    """Outcome of :func:`reindex`."""

    mcap_path: Path
    backup_path: Path | None
    message_count: int
    already_complete: bool


def _qos_from_channel(channel: Channel) -> list[dict]:
    text = channel.metadata.get("offered_qos_profiles", "")
    try:
        value = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        value = []
    return value if isinstance(value, list) else []


def reindex(bag: str | os.PathLike[str], compression: str = "zstd", force: bool = False) -> ReindexResult:
    """Rebuild the summary of a bag's MCAP and its ``metadata.yaml``.

    Parameters
    ----------
    bag
        Bag directory (or ``.mcap`` file).
    compression
        Chunk compression of the rebuilt file (``zstd`` or ``none``).
    force
        Rewrite even a file that already has a footer.
    """
    mcap_path = find_mcap_file(bag)
    bag_dir = mcap_path.parent
    if has_footer(mcap_path) and not force:
        return ReindexResult(mcap_path, None, -1, True)
    tmp = mcap_path.with_name(mcap_path.name + ".reindex.tmp")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    start = end = None
    with tmp.open("wb") as out:
        writer = Writer(out, chunk_size=DEFAULT_CHUNK_SIZE,
                        compression=CompressionType.ZSTD if compression == "zstd"
                        else CompressionType.NONE)
        writer.start(profile="ros2", library=LIBRARY)
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for record in iter_stream_records(mcap_path):
            if isinstance(record, Schema) and record.id not in schemas:
                schemas[record.id] = record
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding,
                                                               record.data)
            elif isinstance(record, Channel) and record.id not in channels:
                channels[record.id] = record
                channel_ids[record.id] = writer.register_channel(
                    record.topic, record.message_encoding,
                    schema_ids.get(record.schema_id, 0), dict(record.metadata))
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                writer.add_message(channel_ids[record.channel_id], record.log_time,
                                   bytes(record.data), record.publish_time, record.sequence)
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                start = record.log_time if start is None else min(start, record.log_time)
                end = record.log_time if end is None else max(end, record.log_time)
        old = read_metadata(bag_dir) if (bag_dir / METADATA_FILE).is_file() else None
        hashes = {t.name: t.type_description_hash for t in old.topics} if old else {}
        topics = [TopicInfo(name=c.topic, type=schemas[c.schema_id].name if c.schema_id in schemas
                            else "", offered_qos_profiles=_qos_from_channel(c),
                            type_description_hash=c.metadata.get("topic_type_hash")
                            or hashes.get(c.topic, ""),
                            message_count=counts.get(cid, 0))
                  for cid, c in sorted(channels.items())]
        metadata = BagMetadata(relative_file_paths=[mcap_path.name], starting_time_ns=start or 0,
                               duration_ns=(end - start) if start is not None else 0,
                               message_count=sum(counts.values()), topics=topics)
        writer.add_metadata("rosbag2", {
            "serialized_metadata": yaml.safe_dump(metadata.to_dict(), sort_keys=False),
            "ros_distro": metadata.ros_distro})
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    backup = mcap_path.with_name(mcap_path.name + ".orig")
    os.replace(mcap_path, backup)
    os.replace(tmp, mcap_path)
    write_metadata(bag_dir, metadata)
    return ReindexResult(mcap_path, backup, metadata.message_count, False)
