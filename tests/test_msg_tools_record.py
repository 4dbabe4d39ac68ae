"""record over real DDS, read back with rosbags and mcap_ros2; info, export, refusal."""
from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from cell_probe import plain_node
from msg_tools.bag_reader import deserialize, open_bag_summary, read_bag
from msg_tools_helpers import TOPICS, cli_cmd, expected_array, expected_image, helper_cmd, procs, run_cli  # noqa: F401

COUNT = 15


def _record(procs, ros_env, bag: Path, *extra: str) -> str:
    """Record the four test topics while the helper publishes COUNT messages each; SIGINT."""
    topics = [] if "--all" in extra else list(TOPICS)
    rec = procs.start(cli_cmd("record", "-o", str(bag), *topics, *extra), ros_env)
    procs.wait_for_line(rec, "record: recording", timeout=20)
    pub = procs.start(helper_cmd("publish", "--count", str(COUNT), "--rate", "50"), ros_env)
    pub.wait(timeout=40)
    assert pub.returncode == 0, procs.stop(pub)
    rc, out, err = procs.stop(rec, signal.SIGINT)
    assert rc == 0, err
    assert f"wrote {COUNT * len(TOPICS)} messages on 4 topics" in out, out + err
    return out


def _check_values(topic: str, i: int, msg) -> None:
    if topic == "/test/array":
        assert [d.label for d in msg.layout.dim] == ["rows", "cols"]
        assert [d.size for d in msg.layout.dim] == [3, 40]
        np.testing.assert_array_equal(np.asarray(msg.data, np.float32).reshape(3, 40),
                                      expected_array(i))
    elif topic == "/test/image":
        assert (msg.height, msg.width, msg.encoding, msg.header.frame_id) == (4, 5, "32FC1", f"cam{i}")
        np.testing.assert_array_equal(np.frombuffer(bytes(msg.data), np.float32).reshape(4, 5),
                                      expected_image(i))
    elif topic == "/test/diag":
        assert msg.header.stamp.sec == i and msg.status[0].name == f"unit{i}"
        assert msg.status[0].values[0].key == "i" and msg.status[0].values[0].value == str(i)
    else:
        assert msg.data == f"hello {i}"


def _check_with_independent_readers(bag: Path) -> None:
    # rosbags: metadata.yaml parsed, counts match; decode with types built from the bag's schemas
    with Rosbag2Reader(bag) as reader:
        assert reader.message_count == COUNT * len(TOPICS)
        assert {c.topic: c.msgcount for c in reader.connections} == {t: COUNT for t in TOPICS}
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        store = get_typestore(Stores.EMPTY)
        for c in reader.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        seen = {t: 0 for t in TOPICS}
        for c, _t, raw in reader.messages():
            _check_values(c.topic, seen[c.topic], store.deserialize_cdr(raw, c.msgtype))
            seen[c.topic] += 1
        assert seen == {t: COUNT for t in TOPICS}
    with AnyReader([bag]) as reader:
        assert sum(1 for _ in reader.messages()) == COUNT * len(TOPICS)
    # mcap + mcap_ros2 decoders, straight from the schema records, file after file
    seen = {t: 0 for t in TOPICS}
    listed = yaml.safe_load((bag / "metadata.yaml").read_text())
    for name in listed["rosbag2_bagfile_information"]["relative_file_paths"]:
        with (bag / name).open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            header = reader.get_header()
            assert header.profile == "ros2"
            summary = reader.get_summary()
            assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
            assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
            for _schema, channel, message, decoded in reader.iter_decoded_messages():
                assert message.sequence == seen[channel.topic]   # continues across files
                assert message.publish_time > 0 and message.log_time >= message.publish_time - 10**9
                _check_values(channel.topic, seen[channel.topic], decoded)
                seen[channel.topic] += 1
    assert seen == {t: COUNT for t in TOPICS}


def test_record_zstd_read_back_info_and_export(procs, ros_env, tmp_path):
    bag = tmp_path / "run1"
    _record(procs, ros_env, bag)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    _check_with_independent_readers(bag)
    summary = open_bag_summary(bag)
    assert summary.complete and summary.compression == "zstd"
    # own reader API
    arrays = [deserialize(m) for m in read_bag(bag, topics=["/test/array"])]
    assert len(arrays) == COUNT
    info = run_cli(ros_env, "info", str(bag))
    assert info.returncode == 0
    assert "Storage id:        mcap" in info.stdout and f"Messages:          {COUNT * 4}" in info.stdout
    assert "Topic: /test/array" in info.stdout and "Type: std_msgs/msg/Float32MultiArray" in info.stdout
    assert f"Count: {COUNT} | Serialization Format: cdr" in info.stdout
    assert "INCOMPLETE" not in info.stdout
    # export
    npz = tmp_path / "a.npz"
    assert run_cli(ros_env, "export", str(bag), "--topic", "/test/array", "--to", "npz",
                   "-o", str(npz)).returncode == 0
    data = np.load(npz)
    assert data["data"].shape == (COUNT, 3, 40) and data["log_time_ns"].shape == (COUNT,)
    np.testing.assert_array_equal(data["data"][4], expected_array(4))
    csv = tmp_path / "img.csv"
    assert run_cli(ros_env, "export", str(bag), "--topic", "/test/image", "--to", "csv",
                   "-o", str(csv)).returncode == 0
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)       # one row per pixel: log_time_ns, row, col, value
    assert rows.shape == (COUNT * 20, 4)
    np.testing.assert_array_equal(rows[2 * 20:3 * 20, 3], expected_image(2).ravel())
    png_dir = tmp_path / "png"
    res = run_cli(ros_env, "export", str(bag), "--topic", "/test/image", "--to", "png",
                  "-o", str(png_dir))
    assert res.returncode == 0, res.stderr
    pngs = sorted(png_dir.glob("*.png"))
    assert len(pngs) == COUNT and pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    grid = tmp_path / "grid.png"
    assert run_cli(ros_env, "export", str(bag), "--topic", "/test/array", "--to", "png", "--grid",
                   "-o", str(grid)).returncode == 0 and grid.stat().st_size > 1000


def test_record_uncompressed_and_refuse_overwrite(procs, ros_env, tmp_path):
    bag = tmp_path / "plain"
    # --all: topics found by rescanning the graph; /rosout and /parameter_events skipped
    _record(procs, ros_env, bag, "--all", "--compression", "none")
    assert open_bag_summary(bag).compression == ""
    _check_with_independent_readers(bag)
    before = (bag / "plain_0.mcap").read_bytes()
    res = run_cli(ros_env, "record", "-o", str(bag), "/test/chatter", timeout=30)
    assert res.returncode == 2
    assert "already exists" in res.stderr and "--force" in res.stderr
    assert (bag / "plain_0.mcap").read_bytes() == before
    # --force clears it (recorder stopped by SIGTERM right away: still exit 0 and a valid bag)
    rec = procs.start(cli_cmd("record", "-o", str(bag), "/test/chatter", "--force"), ros_env)
    procs.wait_for_line(rec, "record: recording", timeout=20)
    rc, out, err = procs.stop(rec, signal.SIGTERM)
    assert rc == 0, err
    assert "wrote 0 messages" in out
    summary = open_bag_summary(bag)
    assert summary.complete and summary.message_count == 0
    with Rosbag2Reader(bag) as reader:
        assert reader.message_count == 0


JAZZY_INFINITE = {"sec": 9223372036, "nsec": 854775807}   # RMW_DURATION_INFINITE in a v9 metadata.yaml


def test_record_splits_like_ros2_bag_record(procs, ros_env, tmp_path):
    from msg_tools.metadata import read_custom_data, read_metadata

    bag = tmp_path / "split"
    _record(procs, ros_env, bag, "--max-bag-size", "3000", "--chunk-size", "1024",
            "--compression", "none", "--custom-data", "job_id=j7", "--custom-data", "seed=3")
    metadata = read_metadata(bag)
    names = metadata.relative_file_paths
    assert len(names) >= 3 and names == [f"split_{i}.mcap" for i in range(len(names))]
    assert sorted(p.name for p in bag.iterdir()) == sorted(["metadata.yaml", *names])
    assert [f.path for f in metadata.files] == names
    summary = open_bag_summary(bag)
    assert [f.message_count for f in metadata.files] == [f.message_count for f in summary.files]
    assert [f.starting_time_ns for f in metadata.files] == [f.start_ns for f in summary.files]
    assert sum(f.message_count for f in metadata.files) == metadata.message_count == COUNT * 4
    assert all(f.message_count > 0 for f in metadata.files)
    _check_with_independent_readers(bag)
    assert read_custom_data(bag) == {"job_id": "j7", "seed": "3"}
    for topic in metadata.topics:
        assert topic.offered_qos_profiles, topic.name
        qos = topic.offered_qos_profiles[0]
        assert (qos["reliability"], qos["durability"]) == ("reliable", "volatile")
        assert qos["deadline"] == qos["lifespan"] == JAZZY_INFINITE, qos


def test_record_captures_qos_of_a_publisher_matched_late(procs, ros_env, tmp_path):
    from msg_tools.metadata import read_metadata

    bag = tmp_path / "late"
    # The topic exists in the graph through a subscriber only when the recorder subscribes.
    sub = procs.start(cli_cmd("echo", "/late", "std_msgs/msg/String", "--qos-reliability",
                              "reliable"), ros_env)
    rec = procs.start(cli_cmd("record", "-o", str(bag), "/late"), ros_env)
    procs.wait_for_line(rec, "record: subscribed to /late", timeout=30)
    assert read_metadata(bag).topics == []     # not in the bag until its publisher's QoS is known
    res = run_cli(ros_env, "pub", "/late", "std_msgs/msg/String", "data: hi", "--times", "3",
                  "--rate", "10", "-w", "2", "--qos-durability", "transient_local", timeout=60)
    assert res.returncode == 0, res.stderr
    rc, out, err = procs.stop(rec, signal.SIGINT)
    assert rc == 0 and "wrote 3 messages" in out, out + err
    procs.stop(sub, signal.SIGINT)
    topic = read_metadata(bag).topics[0]
    assert [q["durability"] for q in topic.offered_qos_profiles] == ["transient_local"]
    with Rosbag2Reader(bag) as reader:          # pairs metadata.yaml and channels by their QoS
        assert [raw for _c, _t, raw in reader.messages()] == [m.data for m in read_bag(bag)]
        assert reader.message_count == 3


def test_record_takes_what_transient_local_publishers_kept_as_ros2_bag_record_does(procs, ros_env, ros_domain,
                                                                                    tmp_path):
    """A latched topic published before the recorder started is recorded; a mixed set falls back with a warning.

    As rosbag2's ``adapt_request_to_offers``: every publisher of ``/latched`` is transient-local, so the
    recorder asks for transient-local and gets the three samples its publisher kept (a ``/tf_static``);
    ``/mixed`` has a transient-local and a volatile publisher, so the recorder falls back to volatile,
    says so, and records only what is published after it subscribed.
    """
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    with plain_node("latched_publishers") as (node, executor):
        latched = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        volatile = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        kept = node.create_publisher(String, "/latched", latched)
        mixed_kept = node.create_publisher(String, "/mixed", latched)
        mixed_live = node.create_publisher(String, "/mixed", volatile)
        for i in range(3):
            kept.publish(String(data=f"latched {i}"))
        mixed_kept.publish(String(data="before the recorder"))

        bag = tmp_path / "latched"
        rec = procs.start(cli_cmd("record", "-o", str(bag), "/latched", "/mixed"), ros_env)
        for topic in ("/latched", "/mixed"):
            procs.wait_for_line(rec, f"record: subscribed to {topic}", timeout=30)
        for pub in (kept, mixed_kept, mixed_live):     # matched: the recorder's reader is known to each writer
            while pub.get_subscription_count() < 1:
                executor.spin_once(timeout_sec=0.05)
        mixed_live.publish(String(data="after the recorder"))
        for pub in (kept, mixed_kept, mixed_live):     # every sample it is owed is acknowledged by the recorder
            assert pub.wait_for_all_acked(Duration(seconds=20))
        rc, out, err = procs.stop(rec, signal.SIGINT)
    assert rc == 0, out + err
    assert "/mixed: Some, but not all, publishers are offering durability transient_local" in err, err
    assert "/latched: Some" not in err, err
    with AnyReader([bag]) as reader:                   # rosbags, an independent reader
        got = {}
        for connection, _t, raw in reader.messages():
            got.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype).data)
    assert got == {"/latched": ["latched 0", "latched 1", "latched 2"], "/mixed": ["after the recorder"]}, got
