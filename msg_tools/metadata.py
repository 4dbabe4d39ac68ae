"""rosbag2 ``metadata.yaml`` (format version 9, storage ``mcap``) as dataclasses."""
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
class BagMetadata:
    """Contents of a rosbag2 ``metadata.yaml`` for a single-file MCAP bag."""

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

    def to_dict(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping as rosbag2 writes it."""
        files = [{
            "path": name,
            "starting_time": {"nanoseconds_since_epoch": self.starting_time_ns},
            "duration": {"nanoseconds": self.duration_ns},
            "message_count": self.message_count,
        } for name in self.relative_file_paths]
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
            "custom_data": None,
            "ros_distro": self.ros_distro,
        }

    def to_yaml(self) -> str:
        """Full ``metadata.yaml`` text."""
        return yaml.safe_dump({"rosbag2_bagfile_information": self.to_dict()}, sort_keys=False)

    @classmethod
    def from_dict(cls, info: dict[str, Any]) -> "BagMetadata":
        """Parse a ``rosbag2_bagfile_information`` mapping (qos given as list or YAML string)."""
        topics = []
        for entry in info.get("topics_with_message_count") or []:
            meta = entry["topic_metadata"]
            qos = meta.get("offered_qos_profiles") or []
            if isinstance(qos, str):
                qos = yaml.safe_load(qos) or []
            topics.append(TopicInfo(
                name=meta["name"], type=meta["type"],
                serialization_format=meta.get("serialization_format", "cdr"),
                offered_qos_profiles=qos,
                type_description_hash=meta.get("type_description_hash", ""),
                message_count=int(entry.get("message_count", 0)),
            ))
        return cls(
            relative_file_paths=list(info.get("relative_file_paths") or []),
            starting_time_ns=int(info.get("starting_time", {}).get("nanoseconds_since_epoch", 0)),
            duration_ns=int(info.get("duration", {}).get("nanoseconds", 0)),
            message_count=int(info.get("message_count", 0)),
            topics=topics,
            compression_format=info.get("compression_format", "") or "",
            compression_mode=info.get("compression_mode", "") or "",
            storage_identifier=info.get("storage_identifier", STORAGE_IDENTIFIER),
            version=int(info.get("version", BAG_FORMAT_VERSION)),
            ros_distro=info.get("ros_distro", ROS_DISTRO) or "",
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
