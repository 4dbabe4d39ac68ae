"""echo, list and hz against a live rclpy publisher over real DDS."""
from __future__ import annotations

import re
import signal

from msg_tools_helpers import cli_cmd, helper_cmd, procs, run_cli  # noqa: F401


def test_echo_list_hz(procs, ros_env):
    pub = procs.start(helper_cmd("publish", "--forever", "--rate", "20", "--wait-subs", "0"),
                      ros_env)
    procs.wait_for_line(pub, "publisher: start", timeout=30)
    # run the three tools side by side
    echo = procs.start(cli_cmd("echo", "/test/array", "--once", "--timeout", "20"), ros_env)
    diag = procs.start(cli_cmd("echo", "/test/diag", "--count", "2", "--timeout", "20"), ros_env)
    listing = procs.start(cli_cmd("list", "-t", "--wait", "8"), ros_env)   # discovery is slow on a loaded box
    hz = procs.start(cli_cmd("hz", "/test/chatter", "--count", "25", "--timeout", "30"), ros_env)

    rc, out, err = procs.stop(echo, signal.SIGCONT, timeout=30)
    assert rc == 0, err
    assert re.search(r"^data: <array shape=\(3, 40\) dtype=float32 min=\S+ max=\S+ mean=\S+>$",
                     out, re.M), out
    assert "layout:\n  dim:\n  - label: rows\n    size: 3\n    stride: 120\n" in out
    assert out.count("---") == 1

    rc, out, err = procs.stop(diag, signal.SIGCONT, timeout=30)
    assert rc == 0, err
    assert out.count("---") == 2 and "  values:\n  - key: i\n" in out

    rc, out, err = procs.stop(listing, signal.SIGCONT, timeout=30)
    assert rc == 0, err
    assert "/test/array [std_msgs/msg/Float32MultiArray]" in out.splitlines()
    assert "/test/chatter [std_msgs/msg/String]" in out.splitlines()

    rc, out, err = procs.stop(hz, signal.SIGCONT, timeout=40)
    assert rc == 0, err
    rates = [float(x) for x in re.findall(r"average rate: ([0-9.]+)", out)]
    assert rates and 8.0 < rates[-1] < 30.0, out
    assert re.search(r"min: \S+s max: \S+s std dev: \S+s window: \d+", out)
    procs.stop(pub, signal.SIGTERM)


def test_echo_times_out_without_topic(ros_env):
    res = run_cli(ros_env, "echo", "/nobody", "--once", "--timeout", "1", timeout=30)
    assert res.returncode == 1 and "did not appear" in res.stderr
