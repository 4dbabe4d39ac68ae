"""play: bag -> fresh subscribers over real DDS, identical bytes in order; --topics, --remap, --rate."""
from __future__ import annotations

import contextlib
import threading
import time

from rclpy.serialization import deserialize_message, serialize_message

from msg_tools.bag_writer import BagWriter
from msg_tools.qos import recording_qos
from msg_tools.typesupport import get_message_class
from msg_tools_helpers import TOPICS, make_message, procs, run_cli  # noqa: F401

PERIOD_NS = 100_000_000  # recorded spacing 0.1 s
COUNT = 10


def _make_bag(path, topics=("/test/array", "/test/chatter", "/test/diag")) -> dict[str, list[bytes]]:
    """A bag with COUNT messages per topic, log times 0.1 s apart; returns the bytes per topic."""
    data = {t: [serialize_message(make_message(t, i)) for i in range(COUNT)] for t in topics}
    t0 = 1_700_000_000_000_000_000
    with BagWriter(path) as writer:
        for t in topics:
            writer.add_topic(t, TOPICS[t])
        for i in range(COUNT):
            for t in topics:
                writer.write(t, data[t][i], t0 + i * PERIOD_NS)
    return data


@contextlib.contextmanager
def _subscribers(topic_types: dict[str, str], qos=None):
    """In-process raw subscribers; yields {topic: [(sent_s, bytes), ...]}: the writer's source timestamp (s), the
    time the player published the message, which a loaded subscriber taking it late does not move."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from msg_tools.dds import apply_loopback_profile
    apply_loopback_profile()
    context = rclpy.context.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("play_test_sink", context=context)
    received: dict[str, list] = {t: [] for t in topic_types}
    for topic, type_name in topic_types.items():
        node.create_subscription(get_message_class(type_name), topic,
                                 lambda d, info, t=topic: received[t].append((info["source_timestamp"] * 1e-9, d)),
                                 qos or recording_qos(), raw=True)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield received
    finally:
        executor.shutdown(timeout_sec=2)
        node.destroy_node()
        rclpy.shutdown(context=context)
        thread.join(timeout=5)


def _on_wire(data: bytes) -> bytes:
    """Fast DDS pads each serialized payload with zeros to a multiple of 4 bytes on the wire."""
    return data + b"\0" * (-len(data) % 4)


def _wait_for(received, counts: dict[str, int], timeout=10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(len(received[t]) < n for t, n in counts.items()):
        time.sleep(0.05)


def test_play_all_topics_identical_bytes(ros_domain, ros_env, tmp_path):
    bag = tmp_path / "bag"
    data = _make_bag(bag)
    with _subscribers({t: TOPICS[t] for t in data}) as received:
        res = run_cli(ros_env, "play", str(bag), "--rate", "0", "--wait-for-subscribers", "1",
                      "--wait-timeout", "20", timeout=60)
        assert res.returncode == 0, res.stderr
        assert f"published {COUNT * len(data)} messages" in res.stdout
        _wait_for(received, {t: COUNT for t in data})
        for topic, sent in data.items():
            assert [d for _t, d in received[topic]] == [_on_wire(d) for d in sent], topic


def test_play_topics_remap_and_rate(ros_domain, ros_env, tmp_path):
    bag = tmp_path / "bag"
    data = _make_bag(bag)
    sinks = {"/replay/chatter": TOPICS["/test/chatter"], "/test/array": TOPICS["/test/array"],
             "/test/chatter": TOPICS["/test/chatter"]}
    with _subscribers(sinks) as received:
        res = run_cli(ros_env, "play", str(bag), "--topics", "/test/chatter", "--remap",
                      "/test/chatter:=/replay/chatter", "--rate", "2",
                      "--wait-for-subscribers", "1", "--wait-timeout", "20", timeout=60)
        assert res.returncode == 0, res.stderr
        assert res.stderr == ""   # rcl remap rules through --ros-args: no deprecation warning
        assert "-> /replay/chatter at rate 2" in res.stdout
        _wait_for(received, {"/replay/chatter": COUNT})
        got = received["/replay/chatter"]
        assert [d for _t, d in got] == [_on_wire(d) for d in data["/test/chatter"]]
        assert received["/test/array"] == [] and received["/test/chatter"] == []
        # 9 gaps of 0.1 s at rate 2 -> 0.45 s as the player published them (source timestamps); loose band
        span = got[-1][0] - got[0][0]
        assert 0.3 < span < 1.5, span


def test_play_wait_timeout_and_bad_remap(ros_env, tmp_path):
    bag = tmp_path / "bag"
    _make_bag(bag, topics=("/test/chatter",))
    res = run_cli(ros_env, "play", str(bag), "--wait-for-subscribers", "1", "--wait-timeout", "0.5")
    assert res.returncode == 1 and "fewer than 1 subscribers" in res.stderr
    res = run_cli(ros_env, "play", str(bag), "--remap", "nonsense")
    assert res.returncode == 2 and "FROM:=TO" in res.stderr


def test_record_then_play_into_fresh_node(procs, ros_domain, ros_env, tmp_path):
    import signal

    from msg_tools.bag_reader import read_bag
    from msg_tools_helpers import cli_cmd, helper_cmd

    bag = tmp_path / "rec"
    topics = ["/test/array", "/test/image"]
    rec = procs.start(cli_cmd("record", "-o", str(bag), *topics), ros_env)
    procs.wait_for_line(rec, "record: recording", timeout=20)
    pub = procs.start(helper_cmd("publish", "--count", "8", "--rate", "40", "--topics", *topics),
                      ros_env)
    assert pub.wait(timeout=40) == 0
    assert procs.stop(rec, signal.SIGINT)[0] == 0
    recorded = {t: [m.data for m in read_bag(bag, topics=[t])] for t in topics}
    assert all(len(v) == 8 for v in recorded.values())
    with _subscribers({t: TOPICS[t] for t in topics}) as received:
        res = run_cli(ros_env, "play", str(bag), "--rate", "4", "--wait-for-subscribers", "1",
                      "--wait-timeout", "20", timeout=60)
        assert res.returncode == 0, res.stderr
        _wait_for(received, {t: 8 for t in topics})
        for t in topics:
            assert [d for _t, d in received[t]] == recorded[t]


def _keep_all_subscribers(topic_types: dict[str, str]):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return _subscribers(topic_types, QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                                                reliability=ReliabilityPolicy.RELIABLE))


def test_play_rate_0_delivers_thousands_of_small_messages_in_order(ros_domain, ros_env, tmp_path):
    from std_msgs.msg import String
    bag = tmp_path / "small"
    sent = [serialize_message(String(data=f"m{i}")) for i in range(3000)]
    with BagWriter(bag) as writer:
        writer.add_topic("/small", "std_msgs/msg/String")
        for i, data in enumerate(sent):
            writer.write("/small", data, 1_700_000_000_000_000_000 + i * 1_000_000)
    with _keep_all_subscribers({"/small": "std_msgs/msg/String"}) as received:
        res = run_cli(ros_env, "play", str(bag), "--rate", "0", "--wait-for-subscribers", "1",
                      "--wait-timeout", "20", timeout=120)
        assert res.returncode == 0, res.stderr
        assert "published 3000 messages" in res.stdout
        _wait_for(received, {"/small": len(sent)}, timeout=60)
        assert [d for _t, d in received["/small"]] == [_on_wire(d) for d in sent]


def test_play_rate_0_delivers_every_100x100_map_in_order(ros_domain, ros_env, tmp_path):
    import numpy as np
    from std_msgs.msg import Float32MultiArray

    from msg_tools.arrays import multiarray_to_numpy, numpy_to_float32_multiarray
    bag = tmp_path / "maps"
    rng = np.random.default_rng(13)   # seeded payloads
    maps = [rng.standard_normal((100, 100)).astype(np.float32) for _ in range(150)]
    with BagWriter(bag) as writer:
        writer.add_topic("/maps", "std_msgs/msg/Float32MultiArray")
        for i, m in enumerate(maps):
            writer.write("/maps", serialize_message(numpy_to_float32_multiarray(m, ["y", "x"])),
                         1_700_000_000_000_000_000 + i * 10_000_000)
    with _keep_all_subscribers({"/maps": "std_msgs/msg/Float32MultiArray"}) as received:
        res = run_cli(ros_env, "play", str(bag), "--rate", "0", "--wait-for-subscribers", "1",
                      "--wait-timeout", "20", timeout=120)
        assert res.returncode == 0, res.stderr
        _wait_for(received, {"/maps": len(maps)}, timeout=60)
        got = [multiarray_to_numpy(deserialize_message(d, Float32MultiArray))
               for _t, d in received["/maps"]]
        assert len(got) == len(maps)
        for a, b in zip(got, maps):
            np.testing.assert_array_equal(a, b)
