"""The cell's conventions without DDS: layout/identity, job commands, durable state, parameters, --help."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cell_processes import REPO
from msg_tools.arrays import multiarray_to_numpy
from silc_ros.cell.durable_state import load_state, save_state, state_path
from silc_ros.ros import interface as ri
from silc_ros.ros.params import ParameterError, ParamSpec, coerce, split_argv


def test_grid_layout_is_row_major_with_identity():
    arr = np.arange(12, dtype=np.float32).reshape(3, 4)
    msg = ri.grid_to_msg(arr, "job-1", 7)
    dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    assert dims == [("job=job-1;layer=7", 1, 12), ("rows", 3, 12), ("cols", 4, 4)]
    assert msg.layout.data_offset == 0
    np.testing.assert_array_equal(multiarray_to_numpy(msg)[0], arr)     # a generic consumer
    grid = ri.msg_to_grid(msg, (3, 4))
    assert (grid.job_id, grid.layer) == ("job-1", 7)
    np.testing.assert_array_equal(grid.array, arr)
    with pytest.raises(ValueError, match="expected 5x4"):
        ri.msg_to_grid(msg, (5, 4))


@pytest.mark.parametrize("label", ["", "job=a;layer=-1", "job=a;b;layer=1", "layer=1;job=a", "job=;layer=1",
                                   "job=a/../b;layer=1", "job=a;layer=1x"])
def test_bad_identity_labels(label):
    with pytest.raises(ValueError):
        ri.parse_identity(label)


def test_job_ids_are_file_safe():
    assert ri.check_job_id(ri.new_job_id())
    for bad in ("", "../x", "a;b", "a=b", "x" * 65, "-a"):
        with pytest.raises(ValueError):
            ri.check_job_id(bad)


def test_job_command_round_trip_and_rejects():
    cmd = ri.JobCommand("grant", "job-1", 25, 3, 9, 150.0, False)
    assert ri.parse_command(ri.command_to_msg(cmd).data) == cmd
    for text in ("not json", "[1]", '{"command": "start"}', '{"command": "__import__(\'os\')", "job_id": "a",'
                 ' "layers": 1}', '{"command": "start", "job_id": "a", "layers": 0}',
                 '{"command": "start", "job_id": "a", "layers": 2, "grant": 3}',
                 '{"command": "start", "job_id": "a", "layers": 2, "evil": 1}',
                 '{"command": "start", "job_id": "a", "layers": true}', "x" * 5000):
        with pytest.raises(ValueError):
            ri.parse_command(text)


def test_diagnostic_values_round_trip_floats_exactly():
    value = 0.1 + 0.2
    msg = ri.diagnostic_array([(ri.ERROR, "printer/input", "refused", {"x": value, "flag": True, "n": 3})], "/p")
    (status,) = ri.statuses(msg)
    assert status.level == ri.ERROR and status.number("x") == value
    assert status.values["flag"] == "true" and status.integer("n") == 3 and status.hardware_id == "/p"


def test_topic_paths():
    assert ri.topic_path("", "diagnostics") == "/diagnostics"
    assert ri.topic_path("/cell1/", "topography_scan") == "/cell1/topography_scan"


def test_durable_state_atomic_and_no_pickle(tmp_path):
    path = state_path(tmp_path, "job-1", "printer")
    assert path.name == "job-1.printer.npz" and load_state(path) is None
    save_state(path, job_id="job-1", layer=3, topography_nm=np.ones((2, 2)))
    state = load_state(path)
    assert str(state["job_id"]) == "job-1" and int(state["layer"]) == 3
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    with pytest.raises(ValueError):
        load_state(tmp_path / "bad.npz")
    with pytest.raises(ValueError):
        state_path(tmp_path, "../escape", "printer")


def test_parameter_coercion():
    floats = ParamSpec("q", None, "floats", "", "")
    assert coerce(floats, [1, 2]) == (1.0, 2.0) and coerce(floats, 3) == (3.0,)
    assert coerce(ParamSpec("x", 1.0, "float", "", ""), 2) == 2.0
    for spec, value in ((ParamSpec("n", 1, "int", "", ""), 1.5), (floats, [1, float("nan")]),
                        (ParamSpec("b", False, "bool", "", ""), 1),
                        (ParamSpec("m", "a", "str", "", "", ("a", "b")), "c")):
        with pytest.raises(ParameterError):
            coerce(spec, value)


def test_printer_kernel_offset_parameter():
    from silc_ros.ros import printer_node
    from silc_ros.ros.params import printer_config_from_values

    values = {spec.name: spec.default for spec in printer_node.SPECS}
    assert printer_config_from_values(values).kernel_offset is None
    values["kernel_offset"] = tuple(float(v) for v in range(25))
    config = printer_config_from_values(values)
    assert config.kernel_offset.shape == (5, 5) and config.kernel_offset[1, 0] == 5.0
    values["kernel_offset"] = (1.0, 2.0)
    with pytest.raises(ParameterError, match="kernel_offset has 2 taps"):
        printer_config_from_values(values)


def test_split_argv_translates_params_file():
    assert split_argv(["--params-file", "p.yaml", "--ros-args", "-p", "a:=1"]) == \
        (False, ["--ros-args", "--params-file", "p.yaml", "--", "--ros-args", "-p", "a:=1"])
    assert split_argv(["-h"])[0] is True
    with pytest.raises(ParameterError):
        split_argv(["--bogus"])


@pytest.mark.process
@pytest.mark.parametrize("module,expect", [("printer_node", "max_pulse_us (float, µs, default 4000.0)"),
                                           ("controller_node", "preset (str, default 'test4')"),
                                           ("supervisor_node", "layer_timeout_s (float, s, default 10.0)")])
def test_node_help_lists_parameters(module, expect):
    out = subprocess.run([sys.executable, "-m", f"silc_ros.ros.{module}", "--help"], cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and expect in out.stdout and "--params-file FILE" in out.stdout


def test_bad_parameter_exits_2_with_message(ros_env, tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(json.dumps({"controller_node": {"ros__parameters": {"preset": "test9"}}}))
    out = subprocess.run([sys.executable, "-m", "silc_ros.ros.controller_node", "--params-file", str(params)],
                         cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "parameter error: parameter preset must be one of" in out.stderr
    out = subprocess.run([sys.executable, "-m", "silc_ros.ros.printer_node", "--ros-args",
                          "-p", "min_pulse_us:=5000.0"],
                         cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "pulse-width limits" in out.stderr


@pytest.mark.parametrize("kind", ["two dims", "wrong strides", "no identity", "offset", "short data", "column major",
                                  "wrong size"])
def test_malformed_layouts_are_refused_by_the_decoder(kind):
    """What a node's callback sees before the protocol: a malformed map never reaches it (was a DDS test)."""
    from std_msgs.msg import MultiArrayDimension
    good = np.full((24, 24), 600.0, dtype=np.float32)
    msg = ri.grid_to_msg(good, "job-x", 1)
    if kind == "two dims":
        msg.layout.dim = msg.layout.dim[1:]
    elif kind == "wrong strides":
        msg.layout.dim[2].stride = 1
    elif kind == "no identity":
        msg.layout.dim[0].label = "layer 1"
    elif kind == "offset":
        msg.layout.data_offset = 3
    elif kind == "short data":
        msg.data = good.ravel()[:-5]
    elif kind == "column major":
        msg.layout.dim = [msg.layout.dim[0], MultiArrayDimension(label="cols", size=24, stride=576),
                          MultiArrayDimension(label="rows", size=24, stride=24)]
    with pytest.raises(ValueError):
        ri.msg_to_grid(msg, (24, 23) if kind == "wrong size" else (24, 24))
    assert ri.label_of(msg) in ("job=x;layer=1", "job=job-x;layer=1", "rows", "layer 1")
