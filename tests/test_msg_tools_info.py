"""``msg-tools info`` layout (golden) and the writer's splitting rule (no DDS).

The golden follows rosbag2's ``format_bag_meta_data`` (rosbag2_py): an empty first
line; labels padded to column 20 (``"Topic information: "`` is the longest label
plus one space) and continuation lines indented by 19 spaces; ``Bag size`` in
1024 steps with one decimal (whole bytes for B); ``Duration: <s>.<9 digits>s``;
``Start``/``End`` as ``%b %e %Y %H:%M:%S.<ns>`` in local time then ``(<s>.<ns>)``;
one ``Topic: | Type: | Count: | Serialization Format:`` line per topic in the
metadata's order (Jazzy has no ``--sort``; ours sorts on request); ``Messages:``
without the service events; ``Service:`` count and ``Service information:``. Our
own lines follow.
"""
from __future__ import annotations

import re

from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader

from msg_tools.bag_reader import open_bag_summary, read_bag
from msg_tools.bag_writer import BagWriter
from msg_tools.info import format_file_size, format_seconds
from msg_tools_helpers import make_message, run_cli

T0 = 1_717_000_000_000_000_007          # 7 ns after a whole second: no float survives this


def _bag(path, **options):
    with BagWriter(path, compression="none", custom_data={"job_id": "j1", "test": "4"},
                   **options) as writer:
        writer.add_topic("/zeta", "std_msgs/msg/String")
        writer.add_topic("/alpha", "diagnostic_msgs/msg/DiagnosticArray")
        writer.add_topic("/empty", "std_msgs/msg/String")
        for i in range(3):
            writer.write("/zeta", serialize_message(make_message("/test/chatter", i)),
                         T0 + i * 500_000_000)
        writer.write("/alpha", serialize_message(make_message("/test/diag", 0)), T0 + 1_250_000_000)
    return path


def test_info_golden(tmp_path, ros_env):
    bag = _bag(tmp_path / "golden")
    res = run_cli({**ros_env, "TZ": "UTC"}, "info", str(bag), timeout=60)
    assert res.returncode == 0, res.stderr
    text = res.stdout
    size = re.search(r"^Bag size:          (\d+\.\d KiB)$", text, re.M)
    assert size, text
    assert text == (
        "\n"
        "Files:             golden_0.mcap\n"
        f"Bag size:          {size.group(1)}\n"
        "Storage id:        mcap\n"
        "ROS Distro:        jazzy\n"
        "Duration:          1.250000000s\n"
        "Start:             May 29 2024 16:26:40.000000007 (1717000000.000000007)\n"
        "End:               May 29 2024 16:26:41.250000007 (1717000001.250000007)\n"
        "Messages:          4\n"
        "Topic information: Topic: /zeta | Type: std_msgs/msg/String | Count: 3 | "
        "Serialization Format: cdr\n"
        "                   Topic: /alpha | Type: diagnostic_msgs/msg/DiagnosticArray | Count: 1 | "
        "Serialization Format: cdr\n"
        "                   Topic: /empty | Type: std_msgs/msg/String | Count: 0 | "
        "Serialization Format: cdr\n"
        "Service:           0\n"
        "Service information: \n"
        "Custom data:       job_id: j1\n"
        "                   test: 4\n"
        "Chunks:            1 (none)\n"
        "Status:            complete\n")
    counted = run_cli({**ros_env, "TZ": "UTC"}, "info", str(bag), "--sort", "count", "-v")
    lines = counted.stdout.splitlines()
    assert [line.split(" | ")[0][-6:] for line in lines if "Topic: /" in line] == \
        ["/empty", "/alpha", " /zeta"]
    assert lines[-1].startswith("File:              golden_0.mcap | Size: ")
    assert lines[-1].endswith("| Start: 1717000000.000000007 | Duration: 1.250000000s | "
                              "Messages: 4 | Chunks: 1 | complete")
    assert run_cli(ros_env, "info", str(bag), "-t").stdout == "/zeta\n/alpha\n/empty\n"    # the metadata's order
    assert run_cli(ros_env, "info", str(bag), "-t", "--sort", "name").stdout == "/alpha\n/empty\n/zeta\n"


def test_messages_leave_out_service_events_and_topics_keep_the_metadata_order(tmp_path):
    """A rosbag2 bag (written by the independent rosbags writer) with two services of 4 events each and
    2 topic messages: ``Messages: 2``, as Jazzy prints (msg-tools printed 10); the services apart with
    their event counts; the topics in the metadata's order (rosbags writes them as they were added)."""
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as RosbagsWriter
    from rosbags.typesys import Stores, get_typestore
    from std_srvs.srv import Trigger

    from msg_tools.info import format_info
    store = get_typestore(Stores.ROS2_JAZZY)
    string = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    event = serialize_message(Trigger.Event())
    bag = tmp_path / "services"
    with RosbagsWriter(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        b = writer.add_connection("/b_topic", "std_msgs/msg/String", typestore=store)
        services = [writer.add_connection(f"/{name}/_service_event", "std_srvs/srv/Trigger_Event",
                                          msgdef="service_msgs/ServiceEventInfo info\n", rihs01="RIHS01_" + "0" * 64)
                    for name in ("get", "set")]
        a = writer.add_connection("/a_topic", "std_msgs/msg/String", typestore=store)
        for i in range(4):
            for k, service in enumerate(services):
                writer.write(service, T0 + 10 * k + i, event)
        writer.write(b, T0 + 20, string)
        writer.write(a, T0 + 21, string)
    summary = open_bag_summary(bag)
    assert summary.message_count == 10
    text = format_info(summary).splitlines()
    assert "Messages:          2" in text
    assert [line.split(" | ")[0].split("Topic: ")[1] for line in text if "Topic: /" in line] == ["/b_topic", "/a_topic"]
    assert "Service:           2" in text
    listed = [line for line in text if "Service: /" in line]
    assert [line.split(" | ")[0].split("Service: ")[1] for line in listed] == ["/get", "/set"]
    assert all("Event Count: 4" in line for line in listed)
    assert [line for line in format_info(summary, sort="name").splitlines() if "Topic: /" in line][0] \
        .endswith("Topic: /a_topic | Type: std_msgs/msg/String | Count: 1 | Serialization Format: cdr")


def test_local_time_follows_tz(tmp_path, ros_env):
    bag = _bag(tmp_path / "tz")
    res = run_cli({**ros_env, "TZ": "Asia/Tokyo"}, "info", str(bag), timeout=60)   # UTC+9
    assert "Start:             May 30 2024 01:26:40.000000007 (1717000000.000000007)" in res.stdout


def test_sizes_and_seconds():
    assert [format_file_size(n) for n in (0, 1023, 1024, 1536, 10 * 1024**2, 3 * 1024**4)] == \
        ["0 B", "1023 B", "1.0 KiB", "1.5 KiB", "10.0 MiB", "3.0 TiB"]
    assert format_seconds(1_000_000_001) == "1.000000001" and format_seconds(5) == "0.000000005"


@settings(max_examples=25, deadline=None)
@given(gaps=st.lists(st.integers(0, 3_000_000_000), min_size=1, max_size=40),
       max_duration=st.integers(1, 4_000_000_000))
def test_split_by_duration_keeps_every_message_in_order(tmp_path_factory, gaps, max_duration):
    bag = tmp_path_factory.mktemp("dur") / "bag"
    times = [T0 + sum(gaps[: i + 1]) for i in range(len(gaps))]
    payloads = [serialize_message(make_message("/test/chatter", i)) for i in range(len(times))]
    with BagWriter(bag, compression="none", max_bag_duration_ns=max_duration) as writer:
        writer.add_topic("/c", "std_msgs/msg/String")
        for t, data in zip(times, payloads):
            writer.write("/c", data, t)
    summary = open_bag_summary(bag)
    starts = [f.start_ns for f in summary.files]
    for f in summary.files:          # within a file every message is < max_duration after its first
        assert f.end_ns - f.start_ns < max_duration
    for prev, nxt in zip(summary.files, starts[1:]):   # a new file starts only when due
        assert nxt - prev.start_ns >= max_duration
    assert [m.data for m in read_bag(bag)] == payloads
    assert [m.log_time_ns for m in read_bag(bag)] == times
    with RosbagsReader(bag) as reader:
        assert [t for _c, t, _d in reader.messages()] == times
