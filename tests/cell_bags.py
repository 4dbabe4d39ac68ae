"""Cell bags read back with the independent ``rosbags`` reader, and job references compared."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def assert_same_reference(a, b, layers: int = 30) -> None:
    """Same film, keep-out, input bounds and desired heights/increments at every layer."""
    assert a.shape == b.shape
    np.testing.assert_array_equal(a.film_mask, b.film_mask)
    ko_a, ko_b = getattr(a, "keep_out_mask", None), getattr(b, "keep_out_mask", None)
    np.testing.assert_array_equal(np.zeros(a.shape, bool) if ko_a is None else ko_a,
                                  np.zeros(b.shape, bool) if ko_b is None else ko_b)
    assert a.layer_dependent == b.layer_dependent
    for layer in range(1, layers + 1):
        np.testing.assert_array_equal(a.increment_at(layer), b.increment_at(layer))
        np.testing.assert_array_equal(a.total_nm(layer), b.total_nm(layer))


def read_with_rosbags(bag: Path) -> list[tuple[str, str, Any]]:
    """Every message of a bag as ``(topic, msgtype, decoded)`` with the independent rosbags reader."""
    from rosbags.highlevel import AnyReader
    out = []
    with AnyReader([Path(bag)]) as reader:
        for connection, _timestamp, raw in reader.messages():
            out.append((connection.topic, connection.msgtype, reader.deserialize(raw, connection.msgtype)))
    return out


def rosbags_grid(msg: Any) -> tuple[str, int, np.ndarray]:
    """``(job, layer, array)`` of a rosbags-decoded Float32MultiArray, decoded generically from its layout."""
    dims = msg.layout.dim
    shape = [int(d.size) for d in dims]
    assert [int(d.stride) for d in dims] == [int(np.prod(shape[i:])) for i in range(len(shape))]
    data = np.asarray(msg.data, dtype=np.float32)[msg.layout.data_offset:].reshape(shape)
    fields = dict(item.split("=", 1) for item in dims[0].label.split(";"))   # job, layer (and auth when signed)
    return fields["job"], int(fields["layer"]), data[0]
