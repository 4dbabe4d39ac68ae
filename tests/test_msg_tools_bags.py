"""Bags written by others: split bags, metadata versions 5-9, zero-message topics, service events,
undecodable types. Every MCAP file is written by the independent ``rosbags`` writer; the split
and older-version ``metadata.yaml`` are derived from the one rosbags wrote (rosbags writes
versions 8 and 9, single files), following rosbag2's version history (metadata_io: 5 files,
6 custom_data, 7 type_description_hash, 8 ros_distro, 9 QoS as a list).
"""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.stores.ros2_jazzy import builtin_interfaces__msg__Time as Time

from msg_tools.bag_reader import deserialize, open_bag_summary, read_bag
from msg_tools.export import load_topic_arrays
from msg_tools.metadata import read_custom_data, read_metadata
from msg_tools_helpers import run_cli

STORE = get_typestore(Stores.ROS2_JAZZY)
T0 = 1_700_000_000_123_456_789
WIDGET = "acme_msgs/msg/Widget"           # a type rclpy cannot import here
WIDGET_DEF = "int32 teeth\nstring colour\n"
STORE.register(get_types_from_msg(WIDGET_DEF, WIDGET))


def _string(i: int) -> bytes:
    msg = STORE.types["std_msgs/msg/String"](data=f"part message {i}")
    return bytes(STORE.serialize_cdr(msg, "std_msgs/msg/String"))


def _array(i: int) -> bytes:
    import numpy as np
    layout = STORE.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    msg = STORE.types["std_msgs/msg/Float32MultiArray"](
        layout=layout, data=np.arange(4, dtype=np.float32) + i)
    return bytes(STORE.serialize_cdr(msg, "std_msgs/msg/Float32MultiArray"))


def _service_event(i: int) -> bytes:
    from rclpy.serialization import serialize_message
    from std_srvs.srv import Trigger
    event = Trigger.Event()
    event.info.sequence_number = i
    return serialize_message(event)


def write_part(path: Path, indices: range, *, version: int = 9, extra_topics: bool = True,
               custom: dict[str, str] | None = None) -> None:
    """One single-file bag by rosbags: /chatter and /array per index, plus the odd topics."""
    writer = RosbagsWriter(path, version=version, storage_plugin=StoragePlugin.MCAP)
    for key, value in (custom or {}).items():
        writer.set_custom_data(key, value)
    with writer:
        chatter = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
        array = writer.add_connection("/array", "std_msgs/msg/Float32MultiArray", typestore=STORE)
        if extra_topics:
            writer.add_connection("/silent", "std_msgs/msg/String", typestore=STORE)   # 0 messages
            widget = writer.add_connection("/widget", WIDGET, typestore=STORE)
            service = writer.add_connection(
                "/trigger/_service_event", "std_srvs/srv/Trigger_Event",
                msgdef="service_msgs/ServiceEventInfo info\n",
                rihs01="RIHS01_" + "0" * 64)
        for i in indices:
            writer.write(chatter, T0 + i * 10_000_000, _string(i))
            writer.write(array, T0 + i * 10_000_000 + 1, _array(i))
            if extra_topics:
                widget_msg = STORE.types[WIDGET](teeth=i, colour="red")
                writer.write(widget, T0 + i * 10_000_000 + 2,
                             bytes(STORE.serialize_cdr(widget_msg, WIDGET)))
                writer.write(service, T0 + i * 10_000_000 + 3, _service_event(i))


def make_split_bag(tmp_path: Path, parts=(range(0, 5), range(5, 12), range(12, 15)),
                   names=("late_b.mcap", "early_a.mcap", "z.mcap")) -> Path:
    """Parts written by rosbags, moved into one bag; ``names`` are not in sorted order on purpose."""
    bag = tmp_path / "split"
    bag.mkdir()
    infos, files = [], []
    for n, (indices, name) in enumerate(zip(parts, names)):
        part = tmp_path / f"part{n}"
        write_part(part, indices, custom={"job_id": "j42", "seed": "0"})
        info = yaml.safe_load((part / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        shutil.move(str(part / info["relative_file_paths"][0]), bag / name)
        infos.append(info)
        files.append({**info["files"][0], "path": name})
    merged = dict(infos[0])
    merged["relative_file_paths"] = list(names)
    merged["files"] = files
    merged["message_count"] = sum(i["message_count"] for i in infos)
    end = max(i["starting_time"]["nanoseconds_since_epoch"] + i["duration"]["nanoseconds"]
              for i in infos)
    merged["duration"] = {"nanoseconds": end - infos[0]["starting_time"]["nanoseconds_since_epoch"]}
    for topic in merged["topics_with_message_count"]:
        topic["message_count"] = sum(
            t["message_count"] for i in infos for t in i["topics_with_message_count"]
            if t["topic_metadata"]["name"] == topic["topic_metadata"]["name"])
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": merged}))
    return bag


def test_split_bag_is_read_file_after_file_in_metadata_order(tmp_path):
    bag = make_split_bag(tmp_path)
    chatter = list(read_bag(bag, topics=["/chatter"]))
    assert [deserialize(m).data for m in chatter] == [f"part message {i}" for i in range(15)]
    assert [m.log_time_ns for m in chatter] == [T0 + i * 10_000_000 for i in range(15)]
    assert [m.data for m in chatter] == [_string(i) for i in range(15)]     # payloads, byte for byte
    summary = open_bag_summary(bag)
    counts = {t.name: t.message_count for t in summary.topics}
    assert counts == {"/chatter": 15, "/array": 15, "/silent": 0, "/widget": 15,
                      "/trigger/_service_event": 15}
    assert summary.message_count == 60 and len(summary.files) == 3 and summary.complete
    assert (summary.start_ns, summary.end_ns) == (T0, T0 + 14 * 10_000_000 + 3)
    assert [f.message_count for f in summary.files] == [20, 28, 12]
    arrays = load_topic_arrays(str(bag), "/array")
    assert [a.tolist() for a in arrays.arrays] == [[float(i + k) for k in range(4)] for i in range(15)]
    assert read_custom_data(bag) == {"job_id": "j42", "seed": "0"}


def test_info_lists_everything_of_a_split_bag(tmp_path, ros_env):
    bag = make_split_bag(tmp_path)
    res = run_cli({**ros_env, "TZ": "UTC"}, "info", str(bag), timeout=60)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0] == ""
    assert lines[1:4] == ["Files:             late_b.mcap", "                   early_a.mcap",
                          "                   z.mcap"]
    assert "Duration:          0.140000003s" in lines
    assert "Start:             Nov 14 2023 22:13:20.123456789 (1700000000.123456789)" in lines
    assert "End:               Nov 14 2023 22:13:20.263456792 (1700000000.263456792)" in lines
    assert "Messages:          45" in lines        # as Jazzy: the 15 service events are not counted
    i = lines.index("Messages:          45") + 1
    assert lines[i:i + 6] == [                      # as Jazzy: in the metadata's order
        "Topic information: Topic: /chatter | Type: std_msgs/msg/String | Count: 15 | "
        "Serialization Format: cdr",
        "                   Topic: /array | Type: std_msgs/msg/Float32MultiArray | Count: 15 | "
        "Serialization Format: cdr",
        "                   Topic: /silent | Type: std_msgs/msg/String | Count: 0 | "
        "Serialization Format: cdr",
        "                   Topic: /widget | Type: acme_msgs/msg/Widget | Count: 15 | "
        "Serialization Format: cdr",
        "Service:           1",
        "Service information: Service: /trigger | Type: std_srvs/srv/Trigger | Event Count: 15 | "
        "Serialization Format: cdr"]
    assert "Custom data:       job_id: j42" in lines and "                   seed: 0" in lines


def test_play_skips_service_events_and_unknown_types_with_one_warning(tmp_path, ros_env):
    bag = make_split_bag(tmp_path)
    res = run_cli(ros_env, "play", str(bag), "--rate", "0", timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip().splitlines() == [
        "play: skipping 2 topic(s): /trigger/_service_event (service events), "
        "/widget (acme_msgs/msg/Widget: cannot import)"]
    assert "published 30 messages" in res.stdout   # /chatter and /array of all three files


@pytest.mark.parametrize("version", [5, 6, 7, 8, 9])
def test_metadata_versions_5_to_9(tmp_path, ros_env, version):
    bag = tmp_path / f"v{version}"
    write_part(bag, range(6), version=8 if version < 9 else 9, extra_topics=False)
    path = bag / "metadata.yaml"
    doc = yaml.safe_load(path.read_text())
    info = doc["rosbag2_bagfile_information"]
    info["version"] = version
    for topic in info["topics_with_message_count"]:
        meta = topic["topic_metadata"]
        qos = meta.get("offered_qos_profiles")
        if version < 9 and isinstance(qos, list):
            meta["offered_qos_profiles"] = yaml.safe_dump(qos)
        if version < 7:
            meta.pop("type_description_hash", None)
    if version < 8:
        info.pop("ros_distro", None)
    if version < 6:
        info.pop("custom_data", None)
    path.write_text(yaml.safe_dump(doc))
    metadata = read_metadata(bag)
    assert metadata.version == version and len(metadata.files) == 1
    assert [t.message_count for t in metadata.topics] == [6, 6]
    res = run_cli({**ros_env, "TZ": "UTC"}, "info", str(bag), timeout=60)
    assert res.returncode == 0, res.stderr
    assert "Messages:          12" in res.stdout
    assert ("ROS Distro:        unknown" in res.stdout) == (version < 8)
    assert [deserialize(m).data for m in read_bag(bag, topics=["/chatter"])] == \
        [f"part message {i}" for i in range(6)]


def test_reindex_completes_a_truncated_file_of_a_split_bag(tmp_path, ros_env):
    bag = make_split_bag(tmp_path)
    middle = bag / "early_a.mcap"
    data = middle.read_bytes()
    middle.write_bytes(data[: len(data) * 2 // 3])        # the writer of file 2 was killed
    summary = open_bag_summary(bag)
    assert not summary.complete and summary.files[0].complete and not summary.files[1].complete
    res = run_cli(ros_env, "reindex", str(bag), "--compression", "none", timeout=60)
    assert res.returncode == 0 and "recovered" in res.stdout, res.stdout + res.stderr
    summary = open_bag_summary(bag)
    assert summary.complete and (bag / "early_a.mcap.orig").is_file()
    metadata = read_metadata(bag)
    assert metadata.relative_file_paths == ["late_b.mcap", "early_a.mcap", "z.mcap"]
    assert metadata.message_count == summary.message_count == sum(f.message_count for f in metadata.files)
    with RosbagsReader(bag) as reader:                    # the independent reader agrees
        assert sum(1 for _ in reader.messages()) == summary.message_count
    chatter = [deserialize(m).data for m in read_bag(bag, topics=["/chatter"])]
    assert chatter[:5] == [f"part message {i}" for i in range(5)]
    assert chatter[-3:] == [f"part message {i}" for i in range(12, 15)]


def test_time_helper_is_the_rosbags_time_type():
    # Guard: the typestore used above is the Jazzy one (Time has sec/nanosec).
    assert Time(sec=1, nanosec=2).nanosec == 2
