"""Write rosbag2-compatible MCAP bag directories with the ``mcap`` library.

A bag is a directory ``DIR`` holding ``DIR/metadata.yaml`` and
``DIR/<name of DIR>_0.mcap`` (profile ``ros2``, schemas ``ros2msg``, messages
``cdr``). Like ``ros2 bag record --max-bag-size/--max-bag-duration`` the bag
splits into ``<name>_1.mcap``, ``<name>_2.mcap``, ...: before a message is
written, the current file is closed (summary, footer) when it has reached the
size (bytes on disk) or the duration (log time since its first message), and
every topic is registered again in the new file. Chunks are written to disk as soon as they fill up
(``chunk_size``) and at least every ``flush_interval_s`` seconds, through an
unbuffered file, so a writer killed with SIGKILL leaves a file that is
readable up to its last complete chunk (``msg-tools reindex`` completes it).
"""
from __future__ import annotations

import fcntl
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

from .metadata import ROS_DISTRO, BagMetadata, FileInfo, TopicInfo, write_metadata
from .typesupport import full_message_definition, normalize_type_name, type_description_hash

DEFAULT_CHUNK_SIZE = 256 * 1024
DEFAULT_FLUSH_INTERVAL_S = 1.0
LIBRARY = "msg_tools"


class BagExistsError(FileExistsError):
    """The output directory exists and is not empty (and ``force`` was not given)."""


class BagBeingRecordedError(OSError):
    """A live ``msg-tools record`` still writes the bag (it must not be reindexed or rewritten)."""


def hold_recording_lock(mcap_path: str | os.PathLike[str]) -> int:
    """Take an exclusive ``flock`` on the MCAP file being written; the kernel drops it when the recorder dies."""
    fd = os.open(mcap_path, os.O_RDONLY | os.O_CLOEXEC)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    return fd


def recorder_alive(mcap_path: str | os.PathLike[str]) -> bool:
    """Whether a live ``msg-tools record`` still writes ``mcap_path`` (then it must not be reindexed)."""
    try:
        fd = os.open(mcap_path, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


class _UnbufferedFile:
    """Minimal write/tell/flush file object; every write goes straight to the OS.

    ``mcap.writer.Writer`` wraps raw files in a ``BufferedWriter``; this class is
    not a ``RawIOBase``, so completed chunks reach the kernel immediately.
    """

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def prepare_bag_dir(bag_dir: str | os.PathLike[str], force: bool = False) -> Path:
    """Create ``bag_dir``; refuse an existing non-empty one unless ``force`` (then clear it).

    Raises
    ------
    BagExistsError
        If ``bag_dir`` is a non-empty directory (or a file) and ``force`` is false.
    """
    path = Path(bag_dir)
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        if not force:
            raise BagExistsError(
                f"output {path} already exists and is not empty; use --force to overwrite it")
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    path.mkdir(parents=True, exist_ok=True)
    return path


@dataclass
class _Channel:
    channel_id: int
    info: TopicInfo


@dataclass
class _FileStats:
    name: str
    start_ns: int = 0
    end_ns: int = 0
    count: int = 0

    def add(self, log_time_ns: int) -> None:
        self.start_ns = log_time_ns if self.count == 0 else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)
        self.count += 1

    def entry(self) -> FileInfo:
        return FileInfo(path=self.name, starting_time_ns=self.start_ns,
                        duration_ns=self.end_ns - self.start_ns if self.count else 0,
                        message_count=self.count)


class BagWriter:
    """Streaming writer of one rosbag2 MCAP bag (one or several files).

    Parameters
    ----------
    bag_dir
        Output directory (created; see :func:`prepare_bag_dir`).
    compression
        ``"zstd"`` or ``"none"`` (chunk compression).
    chunk_size
        Uncompressed bytes after which a chunk is closed and written.
    force
        Overwrite an existing non-empty ``bag_dir``.
    flush_interval_s
        :meth:`flush_if_due` writes a pending chunk once it is this old.
    max_bag_size
        Split when the current file has this many bytes on disk (0: never).
    max_bag_duration_ns
        Split when the current file spans this much log time (0: never).
    custom_data
        ``custom_data`` of ``metadata.yaml`` (string keys and values).
    """

    def __init__(self, bag_dir: str | os.PathLike[str], compression: str = "zstd",
                 chunk_size: int = DEFAULT_CHUNK_SIZE, force: bool = False,
                 flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S, *, max_bag_size: int = 0,
                 max_bag_duration_ns: int = 0,
                 custom_data: dict[str, str] | None = None) -> None:
        if compression not in ("zstd", "none"):
            raise ValueError(f"compression must be 'zstd' or 'none', not {compression!r}")
        if max_bag_size < 0 or max_bag_duration_ns < 0:
            raise ValueError("max_bag_size and max_bag_duration_ns must be >= 0")
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.bag_dir = prepare_bag_dir(bag_dir, force)
        self._compression = CompressionType.ZSTD if compression == "zstd" else CompressionType.NONE
        self._chunk_size = chunk_size
        self._max_size = max_bag_size
        self._max_duration_ns = max_bag_duration_ns
        self._topics: dict[str, TopicInfo] = {}
        self._sequences: dict[str, int] = {}   # per topic, continued across split files
        self._files: list[_FileStats] = []
        self._start_ns: int | None = None
        self._end_ns = 0
        self._count = 0
        self._pending = False
        self._last_flush = time.monotonic()
        self._flush_interval_s = flush_interval_s
        self._closed = False
        self._open_file()

    def _open_file(self) -> None:
        """Start ``<name>_<n>.mcap`` and register every known topic in it."""
        name = f"{self.bag_dir.resolve().name}_{len(self._files)}.mcap"
        self.mcap_path = self.bag_dir / name
        self._files.append(_FileStats(name))
        self._file = _UnbufferedFile(self.mcap_path)
        self._writer = Writer(self._file, chunk_size=self._chunk_size, compression=self._compression)
        self._writer.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        for info in self._topics.values():
            self._register(info)
        write_metadata(self.bag_dir, self._metadata())

    def _finish_file(self) -> None:
        self._writer.flush()
        self._writer.add_metadata("rosbag2", {
            "serialized_metadata": yaml.safe_dump(self._metadata().to_dict(), sort_keys=False),
            "ros_distro": ROS_DISTRO,
        })
        self._writer.finish()
        self._file.close()

    def _register(self, info: TopicInfo) -> None:
        if info.type not in self._schemas:
            self._schemas[info.type] = self._writer.register_schema(
                name=info.type, encoding="ros2msg",
                data=full_message_definition(info.type).encode("utf-8"))
        channel_id = self._writer.register_channel(
            topic=info.name, message_encoding="cdr", schema_id=self._schemas[info.type],
            metadata={
                "offered_qos_profiles": yaml.safe_dump(info.offered_qos_profiles, sort_keys=False),
                "topic_type_hash": info.type_description_hash,
            })
        self._channels[info.name] = _Channel(channel_id, info)

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return self._count

    @property
    def topics(self) -> list[str]:
        """Topics added so far."""
        return list(self._topics)

    @property
    def file_names(self) -> list[str]:
        """The bag's file names so far (``relative_file_paths``)."""
        return [f.name for f in self._files]

    def add_topic(self, topic: str, type_name: str,
                  offered_qos_profiles: list[dict[str, Any]] | None = None) -> None:
        """Register ``topic`` (schema + channel); a second call for the same topic is ignored."""
        if topic in self._topics:
            return
        type_name = normalize_type_name(type_name)
        info = TopicInfo(name=topic, type=type_name,
                         offered_qos_profiles=list(offered_qos_profiles or []),
                         type_description_hash=type_description_hash(type_name))
        self._topics[topic] = info
        self._register(info)
        write_metadata(self.bag_dir, self._metadata())

    def _split_due(self, log_time_ns: int) -> bool:
        current = self._files[-1]
        if current.count == 0:
            return False
        if self._max_size and self._file.tell() >= self._max_size:
            return True
        return bool(self._max_duration_ns) and log_time_ns - current.start_ns >= self._max_duration_ns

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message of a registered ``topic`` (splitting first if due)."""
        if self._split_due(log_time_ns):
            self._finish_file()
            self._open_file()
        channel = self._channels[topic]
        sequence = self._sequences.get(topic, 0)
        self._writer.add_message(
            channel_id=channel.channel_id, log_time=log_time_ns, data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence=sequence)
        self._sequences[topic] = sequence + 1
        channel.info.message_count += 1
        self._files[-1].add(log_time_ns)
        self._count += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)
        self._pending = True

    def flush(self) -> None:
        """Write the chunk in progress (if any) to disk now."""
        self._writer.flush()
        self._pending = False
        self._last_flush = time.monotonic()

    def flush_if_due(self) -> bool:
        """Flush when messages are pending and the last flush is ``flush_interval_s`` old."""
        if self._pending and time.monotonic() - self._last_flush >= self._flush_interval_s:
            self.flush()
            return True
        return False

    def _metadata(self) -> BagMetadata:
        start = self._start_ns or 0
        return BagMetadata(
            relative_file_paths=self.file_names, starting_time_ns=start,
            duration_ns=max(0, self._end_ns - start) if self._count else 0,
            message_count=self._count, topics=list(self._topics.values()),
            files=[f.entry() for f in self._files], custom_data=dict(self.custom_data))

    def close(self) -> BagMetadata:
        """Finish the MCAP (summary, indexes, footer) and write ``metadata.yaml``."""
        metadata = self._metadata()
        if self._closed:
            return metadata
        self._closed = True
        self._finish_file()
        write_metadata(self.bag_dir, metadata)
        return metadata

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
