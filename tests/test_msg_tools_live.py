"""echo, list and hz against a live rclpy publisher over real DDS (real `msg-tools` processes).

The echo goldens follow the rules documented in test_msg_tools_echo_format.py
(ros2topic echo.py + rosidl_runtime_py convert.py): block YAML, `---` after each
message, float32 values as the repr of the widened double, a `byte` as "\\x02".
"""
from __future__ import annotations

import re
import signal
import time

from msg_tools_helpers import ARRAY_SHAPE, cli_cmd, helper_cmd, procs, run_cli  # noqa: F401


def array_golden(i: int) -> str:
    """Echo of /test/array message i: 3 x 40 float32 values k * 0.5 + i (120 <= 128: not cut)."""
    rows, cols = ARRAY_SHAPE
    return ("layout:\n  dim:\n  - label: rows\n    size: 3\n    stride: 120\n"
            "  - label: cols\n    size: 40\n    stride: 40\n  data_offset: 0\ndata:\n"
            + "".join(f"- {k * 0.5 + i}\n" for k in range(rows * cols)) + "---\n")


def diag_golden(i: int) -> str:
    """Echo of /test/diag message i (level is the byte i % 3: "\\0", "\\x01", "\\x02")."""
    level = ['"\\0"', '"\\x01"', '"\\x02"'][i % 3]
    return ("header:\n  stamp:\n    sec: %d\n    nanosec: 0\n  frame_id: diag\nstatus:\n"
            "- level: %s\n  name: unit%d\n  message: ok\n  hardware_id: hw\n  values:\n"
            "  - key: i\n    value: '%d'\n---\n") % (i, level, i, i)


def documents(text: str) -> list[str]:
    """Split echo output into documents, each ending with its `---` line."""
    return [d + "---\n" for d in text.split("---\n")[:-1]]


def test_echo_list_hz(procs, ros_env):
    pub = procs.start(helper_cmd("publish", "--forever", "--rate", "20", "--wait-subs", "0"),
                      ros_env)
    procs.wait_for_line(pub, "publisher: start", timeout=30)
    # run the tools side by side
    echo = procs.start(cli_cmd("echo", "/test/array", "--once", "--timeout", "20"), ros_env)
    diag = procs.start(cli_cmd("echo", "/test/diag", "--count", "2", "--timeout", "20"), ros_env)
    # a relative name resolved against the node's namespace, as ros2topic does
    relative = procs.start(cli_cmd("echo", "chatter", "--once", "--timeout", "20",
                                   "--ros-args", "-r", "__ns:=/test"), ros_env)
    hz = procs.start(cli_cmd("hz", "/test/chatter", "--count", "25", "--timeout", "30"), ros_env)

    rc, out, err = procs.stop(echo, signal.SIGCONT, timeout=30)
    assert rc == 0, err
    i = int(float(re.search(r"^data:\n- (\S+)$", out, re.M).group(1)))
    assert out == array_golden(i)

    rc, out, err = procs.stop(diag, signal.SIGCONT, timeout=30)
    assert rc == 0, err
    docs = documents(out)
    assert len(docs) == 2, out
    first = int(re.search(r"sec: (\d+)", docs[0]).group(1))
    assert docs == [diag_golden(first), diag_golden(first + 1)]

    rc, out, err = procs.stop(relative, signal.SIGCONT, timeout=30)
    assert rc == 0, err
    assert re.fullmatch(r"data: hello \d+\n---\n", out), out

    # a fresh process discovers the graph anew, as long as that takes on this machine: asked until it lists both
    wanted = {"/test/array [std_msgs/msg/Float32MultiArray]", "/test/chatter [std_msgs/msg/String]"}
    deadline = time.monotonic() + 90
    while not wanted <= set((listing := run_cli(ros_env, "list", "-t", "--wait", "2")).stdout.splitlines()):
        assert listing.returncode == 0, listing
        assert time.monotonic() < deadline, f"list -t never showed {wanted}: {listing}"

    rc, out, err = procs.stop(hz, signal.SIGCONT, timeout=40)
    assert rc == 0, err
    rates = [float(x) for x in re.findall(r"average rate: ([0-9.]+)", out)]
    assert rates and 8.0 < rates[-1] < 30.0, out
    assert re.search(r"min: \S+s max: \S+s std dev: \S+s window: \d+", out)
    procs.stop(pub, signal.SIGTERM)


def test_echo_times_out_without_topic(ros_env):
    res = run_cli(ros_env, "echo", "/nobody", "--once", "--timeout", "1", timeout=30)
    assert res.returncode == 1 and "did not appear" in res.stderr


def test_echo_bad_input_is_one_line_and_exit_2(ros_env):
    for args, wording in [
            (("/x", "std_msgs/msg/String", "--field", "nope"), "Invalid field 'nope'"),
            (("/x", "nope_msgs/msg/Nothing"), "cannot import message type"),
            (("/x", "std_msgs/msg/String", "--filter", "m.data ==",), "not a Python expression"),
            (("/bad name", "std_msgs/msg/String"), "/bad name"),
            (("/x", "std_msgs/msg/String", "--truncate-length", "-3"), "non-negative")]:
        res = run_cli(ros_env, "echo", *args, "--timeout", "5", timeout=30)
        assert res.returncode == 2, (args, res.stderr)
        assert wording in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)
