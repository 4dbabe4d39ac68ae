"""rosbag2 ``metadata.yaml`` as dataclasses: written as version 9 (Jazzy), read from version 5 on.

What each version adds (rosbag2_storage ``metadata_io``): 5 ``files`` (per-file
start, duration, count), 6 ``custom_data``, 7 ``type_description_hash``, 8
``ros_distro``, 9 ``offered_qos_profiles`` as a YAML list (before: one YAML
string holding the list). Missing keys read as empty.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

METADATA_FILE = "metadata.yaml"
BAG_FORMAT_VERSION = 9
STORAGE_IDENTIFIER = "mcap"
ROS_DISTRO = "jazzy"


@dataclass
class TopicInfo:
    """One entry of ``topics_with_message_count``."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0


@dataclass
class FileInfo:
    """One entry of ``files`` (version 5+)."""

    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The ``files`` entry as rosbag2 writes it."""
        return {"path": self.path,
                "starting_time": {"nanoseconds_since_epoch": self.starting_time_ns},
                "duration": {"nanoseconds": self.duration_ns},
                "message_count": self.message_count}


def _ns(mapping: Any, key: str) -> int:
    return int((mapping or {}).get(key, 0) or 0) if isinstance(mapping, dict) else 0


@dataclass
class BagMetadata:
    """Contents of a rosbag2 ``metadata.yaml`` (one or several MCAP files)."""

    relative_file_paths: list[str]
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0
    topics: list[TopicInfo] = field(default_factory=list)
    compression_format: str = ""
    compression_mode: str = ""
    storage_identifier: str = STORAGE_IDENTIFIER
    version: int = BAG_FORMAT_VERSION
    ros_distro: str = ROS_DISTRO
    files: list[FileInfo] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping as Jazzy's rosbag2 writes it (version 9).

        Without ``files`` entries, one per file is made from the bag totals
        (right for a single file).
        """
        files = [f.to_dict() for f in self.files] or [
            FileInfo(name, self.starting_time_ns, self.duration_ns, self.message_count).to_dict()
            for name in self.relative_file_paths]
        topics = [{
            "topic_metadata": {
                "name": t.name,
                "type": t.type,
                "serialization_format": t.serialization_format,
                "offered_qos_profiles": t.offered_qos_profiles,
                "type_description_hash": t.type_description_hash,
            },
            "message_count": t.message_count,
        } for t in self.topics]
        return {
            "version": self.version,
            "storage_identifier": self.storage_identifier,
            "duration": {"nanoseconds": self.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": self.starting_time_ns},
            "message_count": self.message_count,
            "topics_with_message_count": topics,
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": list(self.relative_file_paths),
            "files": files,
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": self.ros_distro,
        }

    def to_yaml(self) -> str:
        """Full ``metadata.yaml`` text."""
        return yaml.safe_dump({"rosbag2_bagfile_information": self.to_dict()}, sort_keys=False)

    @classmethod
    def from_dict(cls, info: dict[str, Any]) -> "BagMetadata":
        """Parse a ``rosbag2_bagfile_information`` mapping of version 5 to 9."""
        topics = []
        for entry in info.get("topics_with_message_count") or []:
            meta = entry.get("topic_metadata") or {}
            qos = meta.get("offered_qos_profiles") or []
            if isinstance(qos, str):          # versions < 9: the list as one YAML string
                qos = yaml.safe_load(qos) or []
            topics.append(TopicInfo(
                name=str(meta.get("name", "")), type=str(meta.get("type", "")),
                serialization_format=meta.get("serialization_format") or "cdr",
                offered_qos_profiles=qos if isinstance(qos, list) else [],
                type_description_hash=meta.get("type_description_hash") or "",
                message_count=int(entry.get("message_count", 0) or 0),
            ))
        files = [FileInfo(path=str(f.get("path", "")),
                          starting_time_ns=_ns(f.get("starting_time"), "nanoseconds_since_epoch"),
                          duration_ns=_ns(f.get("duration"), "nanoseconds"),
                          message_count=int(f.get("message_count", 0) or 0))
                 for f in info.get("files") or [] if isinstance(f, dict)]
        custom = info.get("custom_data") or {}
        return cls(
            relative_file_paths=[str(p) for p in info.get("relative_file_paths") or []],
            starting_time_ns=_ns(info.get("starting_time"), "nanoseconds_since_epoch"),
            duration_ns=_ns(info.get("duration"), "nanoseconds"),
            message_count=int(info.get("message_count", 0) or 0),
            topics=topics,
            compression_format=info.get("compression_format", "") or "",
            compression_mode=info.get("compression_mode", "") or "",
            storage_identifier=info.get("storage_identifier", STORAGE_IDENTIFIER),
            version=int(info.get("version", BAG_FORMAT_VERSION)),
            ros_distro=info.get("ros_distro", "") or "",
            files=files,
            custom_data={str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict)
            else {},
        )


def write_metadata(bag_dir: str | os.PathLike[str], metadata: BagMetadata) -> Path:
    """Write ``bag_dir/metadata.yaml`` atomically (temp file + rename)."""
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(metadata.to_yaml(), encoding="utf-8")
    os.replace(tmp, path)
    return path


def read_metadata(bag_dir: str | os.PathLike[str]) -> BagMetadata:
    """Read ``bag_dir/metadata.yaml``."""
    text = (Path(bag_dir) / METADATA_FILE).read_text(encoding="utf-8")
    data = yaml.safe_load(text) or {}
    return BagMetadata.from_dict(data.get("rosbag2_bagfile_information", data))


def read_custom_data(bag: str | os.PathLike[str]) -> dict[str, str]:
    """The ``custom_data`` of a bag (``{}`` when it has none), e.g. the job id a cell recorded.

    >>> read_custom_data("bags/test4_seed0")   # doctest: +SKIP
    {'job_id': '...', 'test': '4', ...}
    """
    path = Path(bag)
    return read_metadata(path if path.is_dir() else path.parent).custom_data
