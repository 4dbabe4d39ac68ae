"""Golden texts of ``msg-tools echo`` (no DDS): what Jazzy's ``ros2 topic echo`` prints.

Every golden below is written from the rules of the original, not from our output:

* ros2topic ``verb/echo.py`` ``_subscriber_callback``: ``print(message_to_yaml(...), end='---\\n')``
  (YAML, then ``---``), ``print(message_to_csv(...))`` with ``--csv``, and
  ``print(submsg, end='\\n---\\n')`` for a ``--field`` that is not a message;
  ``DEFAULT_TRUNCATE_LENGTH = 128``; ``--full-length`` passes ``truncate_length=None``.
* rosidl_runtime_py ``convert.py`` ``_convert_value``: ``bytes`` -> ``''.join(chr(c))``
  (so a ``byte`` 2 is the string ``'\\x02'``, which PyYAML writes as ``"\\x02"``, and
  0 as ``"\\0"``); a sequence longer than the limit keeps ``truncate_length``
  items plus the string ``'...'`` (PyYAML quotes it: ``- '...'``); a longer string
  is cut and gets ``...``; ``no_str`` -> ``<string length: <N>>``;
  ``__abbreviate_array_info`` -> ``<sequence type: T, length: N>``.
* ``message_to_yaml``: ``yaml.dump(..., allow_unicode=True, width=sys.maxsize)``:
  block style, lists not indented under their key, strings quoted only when
  YAML would read them as something else (``'3'``, ``'printer: nozzle'``,
  ``''``), ``'`` doubled inside single quotes; floats are Python ``repr`` of the
  double (a float32 0.1 is ``0.10000000149011612``).
* ``message_to_csv``: leaves joined by ``,``; ``bytes`` as ``str(b'\\x02')``;
  truncation appends one ``...`` element; an empty sequence is an empty field.
"""
from __future__ import annotations

import array

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from msg_tools.convert import message_to_ordereddict, message_to_yaml
from msg_tools.echo import EchoFormat, EchoUsageError, parse_field


def log_message():
    from rcl_interfaces.msg import Log
    msg = Log(level=20, name="cell.printer", msg="it's layer 3: ok", file="printer_node.py",
              function="on_map", line=120)
    msg.stamp.sec, msg.stamp.nanosec = 1700000000, 5
    return msg


def diagnostic_array():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    msg = DiagnosticArray()
    msg.status = [
        DiagnosticStatus(level=b"\x00", name="printer: nozzle", message="OK", hardware_id="/cell1",
                         values=[KeyValue(key="layer", value="3"),
                                 KeyValue(key="mean_nm", value="150.5")]),
        DiagnosticStatus(level=b"\x02", name="controller", message="saturated",
                         hardware_id="/cell1"),
    ]
    return msg


def mono8_image():
    from sensor_msgs.msg import Image
    msg = Image(height=2, width=3, encoding="mono8", step=3, data=bytes([0, 1, 2, 253, 254, 255]))
    msg.header.frame_id = "afm"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 500000000
    return msg


def long_array(n=130):
    """Float32MultiArray of n elements: 0.1 (not exact in float32), then k * 0.25."""
    from std_msgs.msg import Float32MultiArray, MultiArrayDimension
    msg = Float32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="x", size=n, stride=n)]
    msg.data = array.array("f", [0.1] + [k * 0.25 for k in range(1, n)])
    return msg


def test_string():
    from std_msgs.msg import String
    assert EchoFormat().render(String(data="hello 2")) == "data: hello 2\n---\n"
    assert EchoFormat().render(String(data="42")) == "data: '42'\n---\n"      # would load as int
    assert EchoFormat().render(String(data="")) == "data: ''\n---\n"


# The element lines follow one rule: "- " + repr(float(float32 value)); 0.1 widens.
ARRAY_HEAD = ("layout:\n"
              "  dim:\n"
              "  - label: x\n"
              "    size: 130\n"
              "    stride: 130\n"
              "  data_offset: 0\n"
              "data:\n"
              "- 0.10000000149011612\n"
              "- 0.25\n"
              "- 0.5\n")


def test_float32_multiarray_truncated_after_128_elements():
    text = EchoFormat().render(long_array())
    body = "".join(f"- {k * 0.25}\n" for k in range(3, 128))
    assert text == ARRAY_HEAD + body + "- '...'\n---\n"
    assert text.splitlines()[-3:] == ["- 31.75", "- '...'", "---"]


def test_float32_multiarray_full_length():
    text = EchoFormat(truncate_length=None).render(long_array())
    body = "".join(f"- {k * 0.25}\n" for k in range(3, 130))
    assert text == ARRAY_HEAD + body + "---\n"
    assert "'...'" not in text and text.splitlines()[-2] == "- 32.25"
    # exactly 128 elements are not truncated (the rule is len > truncate_length)
    assert "'...'" not in EchoFormat().render(long_array(128))


def test_image_data_is_one_int_per_line():
    assert EchoFormat().render(mono8_image()) == (
        "header:\n"
        "  stamp:\n"
        "    sec: 12\n"
        "    nanosec: 500000000\n"
        "  frame_id: afm\n"
        "height: 2\n"
        "width: 3\n"
        "encoding: mono8\n"
        "is_bigendian: 0\n"
        "step: 3\n"
        "data:\n"
        "- 0\n- 1\n- 2\n- 253\n- 254\n- 255\n"
        "---\n")


def test_truncate_length_cuts_strings_and_sequences():
    assert EchoFormat(truncate_length=2).render(mono8_image()) == (
        "header:\n"
        "  stamp:\n"
        "    sec: 12\n"
        "    nanosec: 500000000\n"
        "  frame_id: af...\n"
        "height: 2\n"
        "width: 3\n"
        "encoding: mo...\n"
        "is_bigendian: 0\n"
        "step: 3\n"
        "data:\n"
        "- 0\n- 1\n- '...'\n"
        "---\n")


def test_diagnostic_array_level_is_a_byte():
    assert EchoFormat().render(diagnostic_array()) == (
        "header:\n"
        "  stamp:\n"
        "    sec: 0\n"
        "    nanosec: 0\n"
        "  frame_id: ''\n"
        "status:\n"
        "- level: \"\\0\"\n"
        "  name: 'printer: nozzle'\n"
        "  message: OK\n"
        "  hardware_id: /cell1\n"
        "  values:\n"
        "  - key: layer\n"
        "    value: '3'\n"
        "  - key: mean_nm\n"
        "    value: '150.5'\n"
        "- level: \"\\x02\"\n"
        "  name: controller\n"
        "  message: saturated\n"
        "  hardware_id: /cell1\n"
        "  values: []\n"
        "---\n")


def test_log():
    assert EchoFormat().render(log_message()) == (
        "stamp:\n"
        "  sec: 1700000000\n"
        "  nanosec: 5\n"
        "level: 20\n"
        "name: cell.printer\n"
        "msg: 'it''s layer 3: ok'\n"
        "file: printer_node.py\n"
        "function: on_map\n"
        "line: 120\n"
        "---\n")


def test_csv():
    assert EchoFormat(csv=True).render(diagnostic_array()) == (
        "0,0,,b'\\x00',printer: nozzle,OK,/cell1,layer,3,mean_nm,150.5,"
        "b'\\x02',controller,saturated,/cell1,\n")
    assert EchoFormat(csv=True).render(mono8_image()) == \
        "12,500000000,afm,2,3,mono8,0,3,0,1,2,253,254,255\n"
    assert EchoFormat(csv=True, truncate_length=2).render(mono8_image()) == \
        "12,500000000,af...,2,3,mo...,0,3,0,1,...\n"
    assert EchoFormat(csv=True).render(log_message()) == \
        "1700000000,5,20,cell.printer,it's layer 3: ok,printer_node.py,on_map,120\n"


def test_field_selects_a_sub_message_or_prints_the_python_value():
    image = mono8_image()
    assert EchoFormat(field=parse_field("header.stamp")).render(image) == \
        "sec: 12\nnanosec: 500000000\n---\n"
    assert EchoFormat(field=parse_field("data")).render(image) == \
        "array('B', [0, 1, 2, 253, 254, 255])\n---\n"
    assert EchoFormat(field=parse_field("encoding")).render(image) == "mono8\n---\n"
    assert EchoFormat(field=parse_field("header..frame_id.")).render(image) == "afm\n---\n"
    with pytest.raises(EchoUsageError, match="Invalid field 'header.nope'"):
        EchoFormat(field=parse_field("header.nope")).render(image)
    with pytest.raises(EchoUsageError, match="Invalid field value '...'"):
        parse_field("...")


def test_no_arr_and_no_str():
    assert EchoFormat(no_arr=True).render(long_array()) == (
        "layout:\n"
        "  dim: '<sequence type: std_msgs/msg/MultiArrayDimension, length: 1>'\n"
        "  data_offset: 0\n"
        "data: '<sequence type: float, length: 130>'\n"
        "---\n")
    from sensor_msgs.msg import CameraInfo  # fixed-size arrays: <array type: T[N]>
    text = EchoFormat(no_arr=True).render(CameraInfo())
    assert "d: '<sequence type: double, length: 0>'\n" in text
    assert "k: '<array type: double[9]>'\n" in text
    assert EchoFormat(no_str=True).render(log_message()).splitlines()[4:6] == [
        "name: '<string length: <12>>'", "msg: '<string length: <16>>'"]


def test_flow_style_only_changes_sequences():
    # The ordered-dict representer builds MappingNodes without a flow style, so
    # mappings stay block style; sequences follow default_flow_style=True.
    assert EchoFormat(flow_style=True, truncate_length=3).render(long_array()) == (
        "layout:\n"
        "  dim: [{label: x, size: 130, stride: 130}]\n"
        "  data_offset: 0\n"
        "data: [0.10000000149011612, 0.25, 0.5, '...']\n"
        "---\n")


def test_message_info_is_printed_first():
    from std_msgs.msg import String
    info = {"source_timestamp": 5, "received_timestamp": 7, "publication_sequence_number": 1,
            "reception_sequence_number": 2}
    assert EchoFormat(include_message_info=True).render(String(data="a"), info) == (
        "publication_sequence_number: 1\nreceived_timestamp: 7\nreception_sequence_number: 2\n"
        "source_timestamp: 5\n---\ndata: a\n---\n")   # yaml.dump sorts the info keys
    assert EchoFormat(include_message_info=True, csv=True).render(String(data="a"), info) == \
        "5,7,1,2,a\n"


@settings(max_examples=60, deadline=None)
@given(values=st.lists(st.floats(width=32, allow_nan=False), max_size=300),
       limit=st.one_of(st.none(), st.integers(0, 200)))
def test_yaml_loads_back_to_the_truncated_values(values, limit):
    from std_msgs.msg import Float32MultiArray
    msg = Float32MultiArray(data=array.array("f", values))
    loaded = yaml.safe_load(message_to_yaml(msg, truncate_length=limit))
    kept = values if limit is None or len(values) <= limit else values[:limit]
    expected = [float(np.float32(v)) for v in kept]
    if limit is not None and len(values) > limit:
        expected.append("...")
    assert loaded["data"] == expected
    assert list(message_to_ordereddict(msg)) == ["layout", "data"]


NEL = "\x85"   # PyYAML's emitter folds a NEL in a quoted scalar into a space: ros2 topic echo (same yaml.dump) too


@settings(max_examples=60, deadline=None)
@given(text=st.text(max_size=40).filter(lambda s: NEL not in s), level=st.integers(0, 255).filter(lambda v: v != 0x85))
def test_strings_and_bytes_survive_yaml(text, level):
    from diagnostic_msgs.msg import DiagnosticStatus
    msg = DiagnosticStatus(level=bytes([level]), name=text)
    loaded = yaml.safe_load(message_to_yaml(msg))
    assert loaded["name"] == text and loaded["level"] == chr(level)


def test_nel_is_folded_as_pyyaml_folds_it():
    """The one character that does not survive: the text is what yaml.dump (and so ros2 topic echo) writes."""
    from diagnostic_msgs.msg import DiagnosticStatus
    text = message_to_yaml(DiagnosticStatus(level=bytes([0x85]), name="a"))
    assert text.startswith("level: '\x85  '\n") and yaml.safe_load(text)["level"] == " "


def test_echo_qos_adapts_like_choose_qos():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from msg_tools.cli import build_parser
    from msg_tools.qos import subscription_qos_for

    def offer(reliability, durability):
        return QoSProfile(depth=1, reliability=reliability, durability=durability)

    args = build_parser().parse_args(["echo", "/x"])
    notices = []
    none = subscription_qos_for(args, [], notices.append)
    assert (none.reliability, none.depth) == (ReliabilityPolicy.BEST_EFFORT, 5)   # sensor_data
    both = subscription_qos_for(args, [offer(ReliabilityPolicy.RELIABLE,
                                             DurabilityPolicy.TRANSIENT_LOCAL)] * 2, notices.append)
    assert (both.reliability, both.durability) == (ReliabilityPolicy.RELIABLE,
                                                   DurabilityPolicy.TRANSIENT_LOCAL)
    assert notices == []
    mixed = subscription_qos_for(args, [offer(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
                                        offer(ReliabilityPolicy.BEST_EFFORT,
                                              DurabilityPolicy.TRANSIENT_LOCAL)], notices.append)
    assert (mixed.reliability, mixed.durability) == (ReliabilityPolicy.BEST_EFFORT,
                                                     DurabilityPolicy.VOLATILE)
    assert notices == [
        "Some, but not all, publishers are offering QoSReliabilityPolicy.RELIABLE. Falling back "
        "to QoSReliabilityPolicy.BEST_EFFORT as it will connect to all publishers",
        "Some, but not all, publishers are offering QoSDurabilityPolicy.TRANSIENT_LOCAL. Falling "
        "back to QoSDurabilityPolicy.VOLATILE as it will connect to all publishers"]
    forced = subscription_qos_for(build_parser().parse_args(["echo", "/x", "--qos-depth", "3"]),
                                  [offer(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)])
    assert (forced.reliability, forced.depth) == (ReliabilityPolicy.BEST_EFFORT, 3)
