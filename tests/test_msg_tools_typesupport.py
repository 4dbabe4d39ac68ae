"""Type support, schema text and arrays (no DDS needed); echo goldens: test_msg_tools_echo_format."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from msg_tools import typesupport
from msg_tools.arrays import image_to_numpy, multiarray_to_numpy, numpy_to_float32_multiarray
from msg_tools_helpers import TOPICS, expected_array, expected_image, make_message

SEP = "=" * 80


def test_type_names_resolve_both_forms():
    from std_msgs.msg import Float32MultiArray
    assert typesupport.get_message_class("std_msgs/Float32MultiArray") is Float32MultiArray
    assert typesupport.get_message_class("std_msgs/msg/Float32MultiArray") is Float32MultiArray
    assert typesupport.normalize_type_name("std_msgs/String") == "std_msgs/msg/String"
    assert typesupport.message_type_name(Float32MultiArray()) == "std_msgs/msg/Float32MultiArray"
    with pytest.raises(ValueError):
        typesupport.get_message_class("nope_msgs/msg/Nothing")
    with pytest.raises(ValueError):
        typesupport.split_type_name("not a type")


def test_schema_text_is_rosbag2_layout():
    text = typesupport.full_message_definition("diagnostic_msgs/msg/DiagnosticArray")
    main = typesupport.message_definition_text("diagnostic_msgs/msg/DiagnosticArray")
    assert text.startswith(main)
    headers = [line for line in text.splitlines() if line.startswith("MSG: ")]
    # every nested type once, sorted per message, depth first
    assert headers == ["MSG: diagnostic_msgs/DiagnosticStatus", "MSG: diagnostic_msgs/KeyValue",
                       "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert text.count(f"\n{SEP}\nMSG: ") == len(headers)
    assert typesupport.full_message_definition("std_msgs/msg/String") == \
        typesupport.message_definition_text("std_msgs/msg/String")
    assert typesupport.type_description_hash("std_msgs/msg/String").startswith("RIHS01_")


@pytest.mark.parametrize("topic", list(TOPICS))
def test_schema_decodes_with_mcap_ros2_and_rosbags(topic):
    type_name = TOPICS[topic]
    msg = make_message(topic, 7)
    data = serialize_message(msg)
    schema_text = typesupport.full_message_definition(type_name)
    schema = Schema(id=1, name=type_name, encoding="ros2msg", data=schema_text.encode())
    decoded = DecoderFactory().decoder_for("cdr", schema)(data)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(schema_text, type_name))
    other = store.deserialize_cdr(data, type_name)
    if topic == "/test/array":
        for d in (decoded, other):
            assert [x.label for x in d.layout.dim] == ["rows", "cols"]
            assert [x.stride for x in d.layout.dim] == [120, 40]
            np.testing.assert_array_equal(np.asarray(d.data, np.float32).reshape(3, 40),
                                          expected_array(7))
    elif topic == "/test/image":
        for d in (decoded, other):
            assert (d.height, d.width, d.encoding) == (4, 5, "32FC1")
            np.testing.assert_array_equal(
                np.frombuffer(bytes(d.data), np.float32).reshape(4, 5), expected_image(7))
    elif topic == "/test/diag":
        for d in (decoded, other):
            assert d.status[0].name == "unit7" and d.status[0].values[0].value == "7"
            assert d.header.stamp.sec == 7
    else:
        assert decoded.data == other.data == "hello 7"


@settings(max_examples=40, deadline=None)
@given(shape=st.lists(st.integers(1, 5), min_size=1, max_size=4))
def test_float32_multiarray_round_trip(shape):
    arr = np.random.default_rng(0).standard_normal(shape).astype(np.float32)
    msg = numpy_to_float32_multiarray(arr, [f"a{i}" for i in range(len(shape))])
    assert [d.size for d in msg.layout.dim] == list(shape)
    assert [d.stride for d in msg.layout.dim] == [int(np.prod(shape[i:])) for i in range(len(shape))]
    back = deserialize_message(serialize_message(msg), type(msg))
    np.testing.assert_array_equal(multiarray_to_numpy(back), arr)


def test_multiarray_data_offset_and_image():
    msg = numpy_to_float32_multiarray(np.arange(6, dtype=np.float32).reshape(2, 3))
    msg.data = np.arange(-2, 6, dtype=np.float32)
    msg.layout.data_offset = 2
    np.testing.assert_array_equal(multiarray_to_numpy(msg), np.arange(6).reshape(2, 3))
    msg.layout.data_offset = 5
    with pytest.raises(ValueError):
        multiarray_to_numpy(msg)
    image = make_message("/test/image", 3)
    back = deserialize_message(serialize_message(image), type(image))
    np.testing.assert_array_equal(image_to_numpy(back), expected_image(3))
