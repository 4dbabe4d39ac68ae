"""``msg-tools pub`` -> ``msg-tools echo`` over real DDS, QoS adaptation, and bad input.

pub fills the message with ros2topic's rules (rosidl_runtime_py set_message_fields:
nested mappings fill nested messages, lists of mappings fill message sequences,
``!!binary`` gives a ``byte``); echo prints it with the goldens' rules (see
test_msg_tools_echo_format.py).
"""
from __future__ import annotations

import os
import signal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from msg_tools.convert import message_to_yaml
from msg_tools.pub import PubUsageError, build_message
from msg_tools_helpers import cli_cmd, procs, run_cli  # noqa: F401

DIAG_VALUES = ("{header: {frame_id: f}, status: [{level: !!binary Ag==, name: 'a: b', "
               "values: [{key: k, value: '1'}]}]}")
DIAG_GOLDEN = ("header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: f\nstatus:\n"
               "- level: \"\\x02\"\n  name: 'a: b'\n  message: ''\n  hardware_id: ''\n"
               "  values:\n  - key: k\n    value: '1'\n---\n")


def test_pub_times_into_echo_with_namespace(procs, ros_env):
    # pub first: it waits for one matching subscription (-w defaults to 1 with --times);
    # echo then finds a reliable publisher and subscribes reliably (choose_qos).
    pub = procs.start(cli_cmd("pub", "diag", "diagnostic_msgs/msg/DiagnosticArray", DIAG_VALUES,
                              "--times", "3", "--rate", "20", "--ros-args", "-r", "__ns:=/cell7"),
                      ros_env)
    procs.wait_for_line(pub, "Waiting for at least 1 matching subscription(s)...", timeout=30)
    echo = procs.start(cli_cmd("echo", "/cell7/diag", "--count", "3", "--timeout", "60"), ros_env)
    rc, out, err = procs.stop(echo, signal.SIGCONT, timeout=90)
    assert rc == 0, err
    assert out == DIAG_GOLDEN * 3
    rc, out, err = procs.stop(pub, signal.SIGCONT, timeout=30)
    assert rc == 0, err
    lines = out.splitlines()
    start = lines.index("publisher: beginning loop")   # the notice repeats every second
    assert start >= 1 and set(lines[:start]) == {"Waiting for at least 1 matching subscription(s)..."}
    assert [line.split(":")[0] for line in lines if line.startswith("publishing")] == \
        ["publishing #1", "publishing #2", "publishing #3"]


def test_echo_adapts_to_a_transient_local_publisher(procs, ros_env):
    # One message, published before echo exists: only a transient-local subscription
    # (chosen because every publisher offers it) gets it.
    pub = procs.start(cli_cmd("pub", "/latched", "std_msgs/msg/String", "data: kept", "--once",
                              "-w", "0", "--keep-alive", "120", "--qos-durability",
                              "transient_local"), ros_env)
    procs.wait_for_line(pub, "publishing #1", timeout=30)
    res = run_cli(ros_env, "echo", "/latched", "--once", "--timeout", "30", timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "data: kept\n---\n"
    # an explicit --qos-durability volatile replaces the adaptation: nothing arrives
    res = run_cli(ros_env, "echo", "/latched", "--once", "--timeout", "3",
                  "--qos-durability", "volatile", timeout=60)
    assert res.returncode == 1 and res.stdout == "", res.stdout
    rc, _, err = procs.stop(pub, signal.SIGINT, timeout=30)
    assert rc == 0, err


@pytest.mark.parametrize("args, wording", [
    (("std_msgs/msg/Strin", "data: x"), "The passed message type is invalid"),
    (("std_msgs/msg/String", "data: ["), "needs to be in YAML format"),
    (("std_msgs/msg/String", "just text"), "needs to be a dictionary in YAML format"),
    (("std_msgs/msg/String", "foo: 1"), "Failed to populate field: 'String' object has no attribute 'foo'"),
    (("std_msgs/msg/UInt8", "data: 300"),
     "Failed to populate field: The 'data' field must be an unsigned integer in [0, 255]"),
    (("std_msgs/msg/Float32MultiArray", "{data: [1, x]}"), "Failed to populate field"),
    (("diagnostic_msgs/msg/DiagnosticArray", "{status: [{level: 256, name: n}]}"),
     "Failed to populate field: The 'level' field is a byte: an integer in [0, 255] or !!binary, got 256"),
])
def test_pub_bad_input_is_one_line_and_exit_2(ros_env, args, wording):
    res = run_cli(ros_env, "pub", "/x", *args, "--once", timeout=30)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [res.stderr.strip()] and wording in res.stderr, \
        res.stderr
    assert res.stdout == ""


def test_set_message_fields_rules():
    msg = build_message("std_msgs/msg/Float32MultiArray",
                        "{layout: {dim: [{label: a, size: 2, stride: 2}]}, data: [1, 2.5]}").message
    assert msg.layout.dim[0].label == "a" and list(msg.data) == [1.0, 2.5]
    assert build_message("std_msgs/msg/String", "data: 5").message.data == "5"   # str(5)
    stamped = build_message("std_msgs/msg/Header", "{stamp: now, frame_id: x}")
    assert len(stamped.stamp_setters) == 1
    from builtin_interfaces.msg import Time
    stamped.stamp_setters[0](Time(sec=3, nanosec=4))
    assert (stamped.message.stamp.sec, stamped.message.stamp.nanosec) == (3, 4)
    auto = build_message("diagnostic_msgs/msg/DiagnosticArray", "header: auto")
    assert len(auto.stamp_setters) == 1
    # a byte: an integer 0-255 is that byte (Jazzy's bytes(2) would be two zero bytes), !!binary as before,
    # in sequences of bytes too; checked fields or not
    for check in ("0", "1"):
        os.environ["ROS_PYTHON_CHECK_FIELDS"] = check
        try:
            typed = build_message("diagnostic_msgs/msg/DiagnosticArray", "{status: [{level: 2, name: n}]}").message
            assert typed.status[0].level == b"\x02" and typed.status[0].name == "n"
            binary = build_message("diagnostic_msgs/msg/DiagnosticStatus", "{level: !!binary Ag==}").message
            assert binary.level == b"\x02"
            several = build_message("std_msgs/msg/ByteMultiArray", "{data: [0, 255, !!binary AQ==]}").message
            assert list(several.data) == [b"\x00", b"\xff", b"\x01"]
        finally:
            del os.environ["ROS_PYTHON_CHECK_FIELDS"]
    with pytest.raises(PubUsageError, match="got -1"):
        build_message("std_msgs/msg/ByteMultiArray", "{data: [-1]}")
    # a byte given as the string echo prints is not a byte (as in rosidl_runtime_py)
    with pytest.raises(PubUsageError, match="expected to be a dictionary"):
        build_message("diagnostic_msgs/msg/DiagnosticStatus", 'level: "\\x02"')


@settings(max_examples=50, deadline=None)
@given(text=st.text(st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), max_size=30),
       values=st.lists(st.floats(width=32, allow_nan=False,
                                                            allow_infinity=False), max_size=20),
       size=st.integers(0, 2**32 - 1))
def test_echo_output_fills_pub_back(text, values, size):
    # `ros2 topic echo --full-length` YAML is valid `ros2 topic pub` input.
    from std_msgs.msg import Float32MultiArray, MultiArrayDimension
    msg = Float32MultiArray(data=values)
    msg.layout.dim = [MultiArrayDimension(label=text, size=size, stride=1)]
    back = build_message("std_msgs/msg/Float32MultiArray",
                         message_to_yaml(msg, truncate_length=None)).message
    assert back == msg
