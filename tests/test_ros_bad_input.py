"""Bad input over real DDS: the printer refuses it with an ERROR diagnostic and prints nothing."""
from __future__ import annotations

import numpy as np

from ros_cell_helpers import SMALL, node_cmd, probe, procs  # noqa: F401
from silc_ros.model.plant import EjetPrinter, PrinterConfig
from silc_ros.ros import interface as ri

JOB = "job-bad-input"
SHAPE = (24, 24)


def _malformed(kind: str):
    """A Float32MultiArray that breaks the layout convention in one way."""
    from std_msgs.msg import MultiArrayDimension
    good = np.full(SHAPE, 600.0, dtype=np.float32)
    msg = ri.grid_to_msg(good, JOB, 1)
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
    return msg


def _handshake(p, send, name: str) -> None:
    """Send something the node refuses until its diagnostic comes back (all endpoints matched)."""
    p.retry_until(send, lambda: any(s.name == name for s in p.statuses), f"{name} diagnostic", period=0.3)


def test_printer_refuses_bad_maps_and_stays_consistent(procs, ros_domain, ros_env):  # noqa: F811
    printer = procs.start(node_cmd("printer_node", *SMALL, "-p", f"job_id:={JOB}", "-p", "layers:=5",
                                   "-p", "seed:=7"), ros_env)
    reference = EjetPrinter(PrinterConfig(rows=SHAPE[0], cols=SHAPE[1], seed=7))
    good = np.full(SHAPE, 600.0, dtype=np.float32)
    with probe() as p:
        p.wait_matched(p.map_pub)
        _handshake(p, lambda: p.publish_map(good, JOB, 0), ri.DIAG_PRINTER_INPUT)

        def refused_after(send, count_before):
            send()
            p.spin_until(lambda: len(p.errors(ri.DIAG_PRINTER_INPUT)) > count_before, 20, "ERROR diagnostic")
            return p.errors(ri.DIAG_PRINTER_INPUT)[-1]

        cases = []
        for kind in ("two dims", "wrong strides", "no identity", "offset", "short data", "column major"):
            cases.append((f"layout: {kind}", lambda k=kind: p.map_pub.publish(_malformed(k))))
        wrong_size = np.full((24, 23), 600.0, dtype=np.float32)
        bad_values = {"NaN": np.nan, "Inf": np.inf, "negative": -1.0, "over limit": 4000.5}
        cases.append(("wrong size", lambda: p.publish_map(wrong_size, JOB, 1)))
        for name, value in bad_values.items():
            arr = good.copy()
            arr[3, 4] = value
            cases.append((name, lambda a=arr: p.publish_map(a, JOB, 1)))
        cases.append(("wrong job", lambda: p.publish_map(good, "job-other", 1)))
        cases.append(("future layer", lambda: p.publish_map(good, JOB, 3)))
        cases.append(("layer 0", lambda: p.publish_map(good, JOB, 0)))
        for name, send in cases:
            status = refused_after(send, len(p.errors(ri.DIAG_PRINTER_INPUT)))
            assert status.values["printed_layers"] == "0", (name, status)
            assert status.message.startswith("refused"), (name, status)
        assert not [s for s in p.scans if s.layer > 0], "a refused map was printed"

        # the next good map prints layer 1, exactly as the core printer does
        p.publish_map(good, JOB, 1)
        p.spin_until(lambda: any(s.layer == 1 for s in p.scans), 20, "scan of layer 1")
        reference.print_layer(good)
        np.testing.assert_array_equal(next(s.array for s in p.scans if s.layer == 1), reference.scan())

        # duplicate of the last printed layer: refused, its scan re-published (idempotent)
        before = len(p.errors(ri.DIAG_PRINTER_INPUT))
        status = refused_after(lambda: p.publish_map(good * 1.1, JOB, 1), before)
        assert "duplicate" in status.message and status.values["printed_layers"] == "1"
        p.spin_until(lambda: sum(s.layer == 1 for s in p.scans) >= 2, 20, "re-published scan")
        first, again = [s.array for s in p.scans if s.layer == 1][:2]
        np.testing.assert_array_equal(first, again)

        # layer 2, then a stale layer 1
        p.publish_map(good, JOB, 2)
        p.spin_until(lambda: any(s.layer == 2 for s in p.scans), 20, "scan of layer 2")
        status = refused_after(lambda: p.publish_map(good, JOB, 1), len(p.errors(ri.DIAG_PRINTER_INPUT)))
        assert "stale" in status.message and status.values["printed_layers"] == "2"
        reference.print_layer(good)
        np.testing.assert_array_equal(next(s.array for s in p.scans if s.layer == 2), reference.scan())
        printed = [s for s in p.statuses if s.name == ri.DIAG_PRINTER_LAYER and s.values["republished"] == "false"]
        assert [s.integer("layer") for s in printed] == [1, 2]
        assert printer.poll() is None, "the printer crashed"
    code, _out, err = procs.stop(printer)
    assert code == 0
    assert err.count("refused map") >= len(cases) + 2


def test_controller_ignores_bad_scans(procs, ros_domain, ros_env):  # noqa: F811
    ctl = procs.start(node_cmd("controller_node", *SMALL, "-p", f"job_id:={JOB}", "-p", "layers:=3"), ros_env)
    with probe() as p:
        p.wait_matched(p.scan_pub)
        scan = np.zeros(SHAPE, dtype=np.float32)
        _handshake(p, lambda: p.scan_pub.publish(ri.grid_to_msg(scan, "job-other", 0)), ri.DIAG_CONTROLLER_INPUT)
        nan_scan = scan.copy()
        nan_scan[0, 0] = np.nan
        for send in (lambda: p.scan_pub.publish(ri.grid_to_msg(nan_scan, JOB, 0)),
                     lambda: p.scan_pub.publish(ri.grid_to_msg(scan, JOB, 1)),     # before the substrate
                     lambda: p.scan_pub.publish(ri.grid_to_msg(np.zeros((4, 4)), JOB, 0))):
            before = len(p.errors(ri.DIAG_CONTROLLER_INPUT))
            send()
            p.spin_until(lambda n=before: len(p.errors(ri.DIAG_CONTROLLER_INPUT)) > n, 20,
                         f"controller ERROR {p.statuses}")
        assert not p.maps
        p.scan_pub.publish(ri.grid_to_msg(scan, JOB, 0))
        p.spin_until(lambda: len(p.maps) == 1, 20, "layer-1 map")
        assert (p.maps[0].job_id, p.maps[0].layer) == (JOB, 1)
        p.scan_pub.publish(ri.grid_to_msg(scan, JOB, 0))          # duplicate: same map again
        p.spin_until(lambda: len(p.maps) == 2, 20, "re-published map")
        np.testing.assert_array_equal(p.maps[0].array, p.maps[1].array)
        assert ctl.poll() is None
