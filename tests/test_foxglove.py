"""The Foxglove bridge's pure parts (no DDS): grids, diagnostic values, names, options, the shipped layout."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from picture_helpers import decode_grid

from msg_tools.foxglove import (
    BridgeOptions,
    diagnostic_values,
    field_name,
    grid_of,
    grid_topic,
    is_array_type,
    status_key,
    values_topic,
)
from msg_tools.grids import ArrayMessage

REPO = Path(__file__).resolve().parents[1]


@given(rows=st.integers(2, 12), cols=st.integers(2, 12), lead=st.integers(0, 2), seed=st.integers(0, 999))
def test_grid_of_round_trips_through_protobuf(rows, cols, lead, seed):
    from foxglove.messages import Grid

    array = np.random.default_rng(seed).normal(1000.0, 50.0, (1,) * lead + (rows, cols)).astype(np.float32)
    grid = grid_of(ArrayMessage(array), unit="nm", cell_size_m=0.02, frame_id="f", stamp_ns=3_000_000_007)
    cells, decoded = decode_grid(Grid.get_schema().data, grid.encode())
    np.testing.assert_array_equal(cells, array.reshape(rows, cols))
    assert decoded.column_count == cols and decoded.frame_id == "f"
    assert [f.name for f in decoded.fields] == ["value_nm"] and decoded.cell_size.x == pytest.approx(0.02)
    assert (decoded.timestamp.seconds, decoded.timestamp.nanos) == (3, 7)


def test_not_a_grid():
    assert grid_of(ArrayMessage(np.zeros(5, np.float32))) is None
    assert grid_of(ArrayMessage(np.zeros((2, 3, 4), np.float32))) is None
    assert grid_of(ArrayMessage(np.zeros((3, 4, 3), np.uint8), color=True)) is None


@given(st.lists(st.tuples(st.from_regex(r"[a-z]{1,5}", fullmatch=True),
                          st.one_of(st.floats(allow_nan=False, allow_infinity=False).map(repr),
                                    st.integers(-10**6, 10**6).map(str), st.sampled_from(["ok", "", "nan", "inf"]))),
                max_size=6, unique_by=lambda kv: kv[0]))
def test_diagnostic_values_keeps_the_finite_numbers(pairs):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    msg = DiagnosticArray(status=[DiagnosticStatus(level=b"\x01", name="supervisor/metrics", hardware_id="/cell1",
                                                   message="layer 3", values=[KeyValue(key=k, value=v)
                                                                              for k, v in pairs])])
    out = diagnostic_values(msg)
    assert list(out) == ["supervisor_metrics"]
    status = out["supervisor_metrics"]
    assert (status["name"], status["hardware_id"], status["level"], status["message"]) == \
        ("supervisor/metrics", "/cell1", 1, "layer 3")
    expected = {k: float(v) for k, v in pairs if v not in ("ok", "", "nan", "inf")}
    assert status["values"] == expected
    json.dumps(out, allow_nan=False)          # plottable JSON: no NaN/Inf


def test_names_and_options():
    assert grid_topic("/cell1/topography_scan") == "/cell1/topography_scan/grid"
    assert values_topic("/diagnostics") == "/diagnostics/values"
    assert status_key("supervisor/metrics") == "supervisor_metrics" and status_key("3 d") == "_3_d"
    assert field_name("nm") == "value_nm" and field_name(None) == "value"
    assert is_array_type("std_msgs/msg/Float32MultiArray") and is_array_type("sensor_msgs/Image")
    assert not is_array_type("std_msgs/msg/String") and not is_array_type("std_msgs/msg/MultiArrayLayout")
    assert BridgeOptions().host == "127.0.0.1"
    for bad in ({"port": 70000}, {"large_bytes": 0}, {"max_large_rate_hz": 0.0}, {"cell_size_m": -1.0}):
        with pytest.raises(ValueError):
            BridgeOptions(**bad)


def test_shipped_layout_is_the_cells():
    """``config/foxglove_layout.json`` is the root cell's layout (regenerate it with the command below)."""
    from silc_ros.cli.cell import foxglove_layout_json

    shipped = json.loads((REPO / "config" / "foxglove_layout.json").read_text())
    assert shipped == json.loads(foxglove_layout_json("")), (
        "regenerate: python -c \"import json; from silc_ros.cli.cell import foxglove_layout_json; "
        "print(json.dumps(json.loads(foxglove_layout_json('')), indent=2))\" > config/foxglove_layout.json")
    text = json.dumps(json.loads(foxglove_layout_json("cell1")))
    # diagnostics are the absolute /diagnostics of every cell (hardware_id = the cell's namespace)
    assert "/cell1/topography_scan/grid" in text
    # ... so every path into the shared values channel keeps this cell's statuses only
    paths = [v for v in _strings(json.loads(foxglove_layout_json("cell1"))) if v.startswith("/diagnostics/values")]
    assert len(paths) == 9 and all(p.split(".")[1] in ('supervisor_metrics{hardware_id=="/cell1"}',
                                                       'supervisor_progress{hardware_id=="/cell1"}')
                                   for p in paths), paths
    panels = [p["panelType"] for p in _panels(shipped["content"])]
    assert sorted(panels) == ["DiagnosticsSummary", "Image", "Plot", "Plot", "Plot", "RawMessages", "RawMessages",
                              "ThreeDee"]


def _strings(node):
    if isinstance(node, str):
        return [node]
    items = node.values() if isinstance(node, dict) else node if isinstance(node, list) else []
    return [s for item in items for s in _strings(item)]


def _panels(node):
    if node.get("type") == "panel":
        return [node]
    return [p for item in node.get("items", []) for p in _panels(item["content"])]
