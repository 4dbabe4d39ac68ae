"""Complete the MCAP files of a bag whose writer was killed (no summary, index or footer).

Every record that can be read from a damaged file (schemas, channels and the
messages of all *complete* chunks) is copied into a new file
``<name>.mcap.reindex.tmp`` with a fresh layout (chunks, message indexes,
summary, footer). The original is renamed to ``<name>.mcap.orig`` and the new
file is moved into place with ``os.replace``. Each file of a split bag is
handled this way (complete files are left alone unless ``force``); then
``metadata.yaml`` is rewritten with the real counts of all files.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, Writer

from .bag_reader import find_mcap_files, has_footer, iter_stream_records, open_bag_summary
from .bag_writer import DEFAULT_CHUNK_SIZE, LIBRARY, BagBeingRecordedError, recorder_alive
from .metadata import METADATA_FILE, BagMetadata, FileInfo, TopicInfo, read_metadata, write_metadata


@dataclass
class ReindexResult:
    """Outcome of :func:`reindex` (``mcap_path``/``backup_path``: the first rebuilt file)."""

    mcap_path: Path
    backup_path: Path | None
    message_count: int
    already_complete: bool
    backup_paths: list[Path] = field(default_factory=list)


def _qos_from_channel(channel: Channel) -> list[dict]:
    text = channel.metadata.get("offered_qos_profiles", "")
    try:
        value = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        value = []
    return value if isinstance(value, list) else []


def _rebuild(mcap_path: Path, compression: str) -> Path:
    """Rewrite one file from its readable records; returns the backup path."""
    tmp = mcap_path.with_name(mcap_path.name + ".reindex.tmp")
    with tmp.open("wb") as out:
        writer = Writer(out, chunk_size=DEFAULT_CHUNK_SIZE,
                        compression=CompressionType.ZSTD if compression == "zstd"
                        else CompressionType.NONE)
        writer.start(profile="ros2", library=LIBRARY)
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for record in iter_stream_records(mcap_path):
            if isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding,
                                                               record.data)
            elif isinstance(record, Channel) and record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    record.topic, record.message_encoding,
                    schema_ids.get(record.schema_id, 0), dict(record.metadata))
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                writer.add_message(channel_ids[record.channel_id], record.log_time,
                                   bytes(record.data), record.publish_time, record.sequence)
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    backup = mcap_path.with_name(mcap_path.name + ".orig")
    os.replace(mcap_path, backup)
    os.replace(tmp, mcap_path)
    return backup


def _channel_info(paths: list[Path]) -> dict[str, Channel]:
    channels: dict[str, Channel] = {}
    for path in paths:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        for channel in summary.channels.values() if summary else []:
            channels.setdefault(channel.topic, channel)
    return channels


def reindex(bag: str | os.PathLike[str], compression: str = "zstd", force: bool = False) -> ReindexResult:
    """Complete every damaged MCAP file of a bag and rewrite its ``metadata.yaml``.

    Parameters
    ----------
    bag
        Bag directory (or ``.mcap`` file).
    compression
        Chunk compression of the rebuilt files (``zstd`` or ``none``).
    force
        Rewrite complete files too.

    Raises
    ------
    BagBeingRecordedError
        A live recorder still writes the bag.
    """
    paths = find_mcap_files(bag)
    bag_dir = paths[0].parent
    if recorder_alive(paths[0]):  # the recorder holds a lock on its first file while it runs
        raise BagBeingRecordedError(f"{bag_dir} is still being recorded (a live `msg-tools record` holds "
                                    f"{paths[0].name}); stop the recorder first")
    todo = [p for p in paths if force or not has_footer(p)]
    if not todo:
        return ReindexResult(paths[0], None, -1, True)
    backups = [_rebuild(p, compression) for p in todo]
    old = read_metadata(bag_dir) if (bag_dir / METADATA_FILE).is_file() else None
    known = {t.name: t for t in old.topics} if old else {}
    channels = _channel_info(paths)
    summary = open_bag_summary(bag_dir if Path(bag).is_dir() else paths[0])
    topics = []
    for t in summary.topics:
        before = known.get(t.name)
        channel = channels.get(t.name)
        qos = (before.offered_qos_profiles if before and before.offered_qos_profiles
               else _qos_from_channel(channel) if channel else [])
        hash_ = (channel.metadata.get("topic_type_hash") if channel else "") or \
            (before.type_description_hash if before else "")
        topics.append(TopicInfo(name=t.name, type=t.type, serialization_format=t.serialization_format,
                                offered_qos_profiles=qos, type_description_hash=hash_,
                                message_count=t.message_count))
    metadata = BagMetadata(
        relative_file_paths=[p.name for p in paths], starting_time_ns=summary.start_ns,
        duration_ns=summary.duration_ns, message_count=summary.message_count, topics=topics,
        files=[FileInfo(f.path.name, f.start_ns, f.duration_ns, f.message_count)
               for f in summary.files],
        custom_data=dict(old.custom_data) if old else {})
    write_metadata(bag_dir, metadata)
    return ReindexResult(todo[0], backups[0], metadata.message_count, False, backups)
