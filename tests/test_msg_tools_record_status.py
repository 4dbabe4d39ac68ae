"""``msg-tools record --status-topic``: the recorder reports, per topic, the key of every sample it wrote
(source timestamp, publication sequence number) - the same keys another reader sees in its message info -
signed with ``--status-key-env``. Generic: plain ``std_msgs/String`` traffic, nothing of silc_ros."""
from __future__ import annotations

import json
import signal

from msg_tools.record import status_auth
from msg_tools_helpers import cli_cmd, procs  # noqa: F401


def test_status_reports_the_keys_of_what_was_written(procs, ros_domain, ros_env, tmp_path):  # noqa: F811
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from msg_tools.dds import apply_loopback_profile
    env = dict(ros_env, REC_KEY="0123456789abcdef0123456789abcdef")
    rec = procs.start(cli_cmd("record", "-o", str(tmp_path / "bag"), "/chatter", "--status-topic", "/rec_status",
                              "--status-key-env", "REC_KEY"), env)
    procs.wait_for_line(rec, "record: recording", timeout=20)
    apply_loopback_profile()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("status_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        seen, reported, statuses = [], set(), []
        node.create_subscription(String, "/chatter", lambda m, info: seen.append(
            (info["source_timestamp"], info["publication_sequence_number"])), 10)

        def on_status(msg: String) -> None:
            fields = json.loads(msg.data)
            statuses.append(fields)
            reported.update(tuple(k) for k in fields["recorded"].get("/chatter", []))
        node.create_subscription(String, "/rec_status", on_status, 10)
        pub = node.create_publisher(String, "/chatter", 10)
        for _ in range(400):                       # until both the recorder and this probe are matched
            executor.spin_once(timeout_sec=0.05)
            if pub.get_subscription_count() >= 2 and node.count_publishers("/rec_status") >= 1:
                break
        for i in range(5):
            pub.publish(String(data=f"hello {i}"))
        for _ in range(400):
            executor.spin_once(timeout_sec=0.05)
            if len(seen) == 5 and set(seen) <= reported:
                break
        assert len(seen) == 5 and set(seen) <= reported, (seen, reported)
        for fields in statuses:                    # every status signed with the key in $REC_KEY
            assert fields["auth"] == status_auth(env["REC_KEY"].encode(), fields)
            forged = dict(fields, messages=fields["messages"] + 1)
            assert forged["auth"] != status_auth(env["REC_KEY"].encode(), forged)
    finally:
        executor.shutdown(timeout_sec=0)
        node.destroy_node()
        rclpy.shutdown(context=context)
    rc, out, err = procs.stop(rec, signal.SIGINT)
    assert rc == 0 and "wrote 5 messages on 1 topics" in out, out + err
