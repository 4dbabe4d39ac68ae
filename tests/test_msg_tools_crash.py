"""SIGKILL the recorder mid-stream: the bag stays readable up to its last complete chunk,
`info` says INCOMPLETE and `reindex` completes it."""
from __future__ import annotations

import os
import signal
import time

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Message
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from msg_tools.bag_reader import open_bag_summary, read_bag
from msg_tools_helpers import cli_cmd, expected_array, helper_cmd, procs, run_cli  # noqa: F401


def _stream_count(path) -> int:
    """Messages the plain mcap stream reader yields before the truncated tail."""
    count = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                count += isinstance(record, Message)
        except (McapError, EOFError, ValueError) as exc:  # the truncated tail
            assert count > 0, exc
    return count


def test_sigkill_then_reindex(procs, ros_env, tmp_path):
    small, timed = tmp_path / "small_chunks", tmp_path / "timed_flush"
    recorders = [procs.start(cli_cmd("record", "-o", str(small), "/test/array",
                                     "--chunk-size", "4096"), ros_env),
                 procs.start(cli_cmd("record", "-o", str(timed), "/test/array"), ros_env)]
    for rec in recorders:
        procs.wait_for_line(rec, "record: recording", timeout=20)
    pub = procs.start(helper_cmd("publish", "--forever", "--rate", "50", "--wait-subs", "2",
                                 "--topics", "/test/array"), ros_env)
    procs.wait_for_line(pub, "publisher: start", timeout=30)
    minimum = {small: 40, timed: 20}      # many 4 KiB chunks; two or more time-based flushes of the default chunk
    deadline = time.monotonic() + 120     # progress, not seconds: a loaded machine flushes later

    def readable_so_far(bag) -> int:      # the live file: its complete chunks (none yet is 0)
        try:
            return _stream_count(next(bag.glob("*.mcap")))
        except (StopIteration, AssertionError):
            return 0
    while not all(readable_so_far(bag) >= count for bag, count in minimum.items()):
        assert time.monotonic() < deadline, {bag.name: list(bag.glob("*")) for bag in minimum}
        time.sleep(0.2)
    live = run_cli(ros_env, "reindex", str(small))  # a live recording is never rewritten under the recorder
    assert live.returncode == 1 and "still being recorded" in live.stderr, live
    assert len(live.stderr.strip().splitlines()) == 1 and "Traceback" not in live.stderr
    assert not list(small.glob("*.orig")) and not list(small.glob("*.tmp"))
    for rec in recorders:
        os.kill(rec.pid, signal.SIGKILL)
        rec.wait(timeout=10)
    procs.stop(pub, signal.SIGINT)

    for bag, min_messages in minimum.items():
        mcap_file = next(bag.glob("*.mcap"))
        readable = _stream_count(mcap_file)
        assert readable >= min_messages, (bag, readable)
        ours = list(read_bag(bag))
        assert len(ours) == readable
        assert [m.sequence for m in ours] == list(range(readable))
        summary = open_bag_summary(bag)
        assert not summary.complete and summary.message_count == readable

        info = run_cli(ros_env, "info", str(bag))
        assert info.returncode == 0
        assert "INCOMPLETE: no summary/footer (writer was killed)" in info.stdout
        assert f"msg-tools reindex {bag}" in info.stdout

        res = run_cli(ros_env, "reindex", str(bag))
        assert res.returncode == 0, res.stderr
        assert f"recovered {readable} messages" in res.stdout
        assert (bag / (mcap_file.name + ".orig")).is_file()
        info = run_cli(ros_env, "info", str(bag))
        assert "Status:            complete" in info.stdout
        assert f"Messages:          {readable}" in info.stdout

        with Rosbag2Reader(bag) as reader:
            assert reader.message_count == readable
            (conn,) = reader.connections
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            for i, (c, _t, raw) in enumerate(reader.messages()):
                msg = store.deserialize_cdr(raw, c.msgtype)
                np.testing.assert_array_equal(msg.data.reshape(3, 40), expected_array(i))
        again = run_cli(ros_env, "reindex", str(bag))
        assert "already complete" in again.stdout
