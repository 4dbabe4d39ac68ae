"""Property-based bad input over real DDS: one running printer and controller, many random bad messages.

Every example is a map (to the printer) or a scan (to the controller) broken in
at least one way: random layouts (dimension count, labels, sizes, strides,
``data_offset``, data length), wrong grid sizes, NaN/Inf, negative, huge and
integer-extreme values (what other dtypes look like once they are float32),
wrong job or out-of-sequence layers. Each must give exactly the node's ERROR
diagnostic, no print and no update, and the node must stay alive; afterwards a
good message is still served. The node graph is started once per test and
reused across the examples.
"""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ros_cell_helpers import SMALL, node_cmd, probe, procs  # noqa: F401
from silc_ros.ros import interface as ri

SHAPE = (24, 24)
JOB_P, JOB_C = "job-prop-printer", "job-prop-controller"
EXAMPLES = 40      # random examples per node, after one fixed example of every kind
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                    suppress_health_check=list(HealthCheck))

LAYOUT_FAULTS = ("drop_dim", "extra_dim", "identity_label", "rows_label", "sizes", "strides", "offset",
                 "short_data", "long_data", "wrong_grid")
VALUE_FAULTS = ("nan", "inf", "-inf", "negative", "huge", "-huge", "int_extreme")
#: a scan may go below 0 nm (substrate roughness): only implausibly large |heights| are refused
SCAN_VALUE_FAULTS = tuple(k for k in VALUE_FAULTS if k != "negative")
DEFAULT = {"n": 3, "index": 100, "number": 12345, "text": "layer 1", "huge": 3.0e38}


@st.composite
def corruption(draw, kinds: tuple[str, ...]) -> dict:
    kind = draw(st.sampled_from(kinds))
    return {"kind": kind, "n": draw(st.integers(1, 40)), "index": draw(st.integers(0, SHAPE[0] * SHAPE[1] - 1)),
            "number": draw(st.integers(-(2 ** 40), 2 ** 40)),
            "text": draw(st.text(min_size=0, max_size=30)),
            "huge": draw(st.sampled_from([1e7, 1e12, 3.0e38, 2.0 ** 31, -(2.0 ** 63), 1e30]))}


def broken_message(base: np.ndarray, job: str, layer: int, c: dict, too_big: float):
    """A Float32MultiArray derived from a good one, broken as ``c`` says."""
    from std_msgs.msg import MultiArrayDimension
    arr = base.copy()
    kind, i = c["kind"], c["index"]
    if kind in VALUE_FAULTS:
        value = {"nan": np.nan, "inf": np.inf, "-inf": -np.inf, "negative": -abs(float(c["n"])) - 0.5,
                 "huge": max(too_big * 2, abs(c["huge"])), "-huge": -max(too_big * 2, abs(c["huge"])),
                 "int_extreme": float(2 ** 63)}[kind]
        flat = arr.reshape(-1)
        flat[i] = value
        flat[(i * 7 + 3) % flat.size] = value if c["n"] % 2 else flat[(i * 7 + 3) % flat.size]
    if kind == "wrong_grid":
        arr = np.resize(arr, (SHAPE[0], SHAPE[1] + (c["n"] % 5) + 1))
    if kind == "wrong_job":
        job = "job-someone-else"
    msg = ri.grid_to_msg(arr, job, layer + {"future": 1 + c["n"], "zero": -layer, "stale": -1}.get(kind, 0)
                         if kind in ("future", "zero", "stale") else layer)
    dims = msg.layout.dim
    if kind == "drop_dim":
        msg.layout.dim = dims[c["n"] % 3:c["n"] % 3 + 1] if c["n"] % 2 else dims[1:]
    elif kind == "extra_dim":
        msg.layout.dim = list(dims) + [MultiArrayDimension(label="extra", size=1, stride=1)]
    elif kind == "identity_label":
        dims[0].label = c["text"] if not c["text"].startswith("job=") else "x" + c["text"]
    elif kind == "rows_label":
        dims[1].label, dims[2].label = dims[2].label, dims[1].label
    elif kind == "sizes":
        j = c["n"] % 3
        dims[j].size = (dims[j].size + 1 + abs(c["number"])) % (2 ** 32)
    elif kind == "strides":
        j = c["n"] % 3
        dims[j].stride = (dims[j].stride + 1 + abs(c["number"])) % (2 ** 32)
    elif kind == "offset":
        msg.layout.data_offset = 1 + abs(c["number"]) % (2 ** 31)
    elif kind == "short_data":
        msg.data = np.asarray(msg.data, dtype=np.float32)[:-(1 + c["n"])]
    elif kind == "long_data":
        msg.data = np.concatenate([np.asarray(msg.data, dtype=np.float32), np.zeros(c["n"], np.float32)])
    return msg


def _start_graph(procs, ros_env):  # noqa: F811
    printer = procs.start(node_cmd("printer_node", *SMALL, "-p", f"job_id:={JOB_P}", "-p", "layers:=5"), ros_env)
    controller = procs.start(node_cmd("controller_node", *SMALL, "-p", f"job_id:={JOB_C}", "-p", "layers:=5"),
                             ros_env)
    return printer, controller


def _refused_once(p, send, name: str, alive, what: object = "") -> ri.Status:
    before = len(p.errors(name))
    send()
    p.spin_until(lambda: len(p.errors(name)) > before, 20, f"{name} ERROR diagnostic ({what})")
    p.spin_for(0.02)
    assert len(p.errors(name)) == before + 1, p.errors(name)[before:]
    assert alive(), "the node died"
    return p.errors(name)[-1]


def test_printer_refuses_random_bad_maps(procs, ros_domain, ros_env):  # noqa: F811
    printer, _controller = _start_graph(procs, ros_env)
    good = np.full(SHAPE, 600.0, dtype=np.float32)
    with probe() as p:
        p.wait_matched(p.map_pub)
        p.retry_until(lambda: p.publish_map(good, JOB_P, 0), lambda: bool(p.errors(ri.DIAG_PRINTER_INPUT)),
                      "printer handshake", period=0.3)
        p.spin_for(0.5)

        kinds = LAYOUT_FAULTS + VALUE_FAULTS + ("wrong_job", "future", "zero")

        def one(c: dict) -> None:
            msg = broken_message(good, JOB_P, 1, c, too_big=4000.0)
            status = _refused_once(p, lambda: p.map_pub.publish(msg), ri.DIAG_PRINTER_INPUT,
                                   lambda: printer.poll() is None, c)
            assert status.values.get("printed_layers") == "0", status

        for kind in kinds:     # every kind at least once, then random ones
            one({**DEFAULT, "kind": kind})
        SETTINGS(given(corruption(kinds))(one))()
        printed = [s for s in p.statuses if s.name == ri.DIAG_PRINTER_LAYER]
        assert not printed and not [s for s in p.scans if s.job_id == JOB_P and s.layer > 0], printed
        p.publish_map(good, JOB_P, 1)                # still alive and answering: the good map prints layer 1
        p.spin_until(lambda: any(s.job_id == JOB_P and s.layer == 1 for s in p.scans), 20, "scan of layer 1")
    assert printer.poll() is None


def test_controller_refuses_random_bad_scans(procs, ros_domain, ros_env):  # noqa: F811
    printer, controller = _start_graph(procs, ros_env)
    substrate = np.random.default_rng(0).normal(0.0, 15.0, SHAPE).astype(np.float32)
    with probe() as p:
        p.wait_matched(p.scan_pub, 2)
        p.retry_until(lambda: p.scan_pub.publish(ri.grid_to_msg(substrate, JOB_C, 0)),
                      lambda: any(m.job_id == JOB_C for m in p.maps), "controller's layer-1 map", period=0.3)
        p.spin_for(0.3)
        maps_before = len(p.maps)
        scan = substrate + 130.0

        def one(c: dict) -> None:
            msg = broken_message(scan, JOB_C, 1, c, too_big=1e6)
            _refused_once(p, lambda: p.scan_pub.publish(msg), ri.DIAG_CONTROLLER_INPUT,
                          lambda: controller.poll() is None, c)

        kinds = LAYOUT_FAULTS + SCAN_VALUE_FAULTS + ("future",)
        for kind in kinds:
            one({**DEFAULT, "kind": kind})
        SETTINGS(given(corruption(kinds))(one))()
        assert len(p.maps) == maps_before, "a bad scan produced a map"
        assert not [s for s in p.statuses if s.name == ri.DIAG_CONTROLLER_UPDATE]
        p.scan_pub.publish(ri.grid_to_msg(scan, JOB_C, 1))      # the good scan of layer 1 is learned from
        p.spin_until(lambda: any(m.job_id == JOB_C and m.layer == 2 for m in p.maps), 20, "map of layer 2")
    assert controller.poll() is None and printer.poll() is None
