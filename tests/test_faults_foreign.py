"""Untrusted input never changes the outcome: while a real cell runs a job, a foreign participant on the same
domain publishes arbitrary messages (hypothesis) on every topic of the cell: job commands (garbage, and
well-formed stop/start/grant commands of the job), maps and scans of the job's layers (plausible arrays,
NaN/Inf, other grids, broken layouts, forged tags), images, diagnostics that claim to be the printer's or the
controller's, and recorder statuses that claim the bag is complete. The job ends done, no node dies, and the
maps and scans in its bag equal an uninterrupted ``simulate`` run bit for bit.

Before the per-run key (issue #12, defect 2) the first plausible scan of a layer won: a forged scan with the
job's label made the controller learn from it and the supervisor measure it.
"""
from __future__ import annotations

import json
import os
import time

import numpy as np
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from cell_probe import probe
from fault_helpers import GRID, CellRun, assert_job_equals_simulation, cell_args
from silc_ros.cli.cell import merged_record

LAYERS = 8
EXAMPLES = 150            # hypothesis examples, each a few foreign messages published into the running cell
JOB = "job-foreign"
FORGE_S = 0.5             # after the fuzz: the longest time between two forgeries of every layer
FAULT_SEED = int(os.environ.get("SILC_FAULT_SEED", "2026"))
HEX = st.text("0123456789abcdef", min_size=0, max_size=40)


def grids() -> st.SearchStrategy[np.ndarray]:
    shapes = st.sampled_from([GRID, GRID, GRID, (GRID[0], GRID[1] + 1), (50, 50), (1, 1)])
    fills = st.sampled_from([0.0, 150.0, 620.0, 1200.0, -5.0, np.nan, np.inf, 1e9, 4000.5])
    return st.tuples(shapes, fills, st.integers(0, 2**31 - 1)).map(
        lambda t: np.random.default_rng(t[2]).normal(t[1], 5.0, t[0]).astype(np.float32))


@st.composite
def foreign_message(draw, ri) -> tuple[str, object]:
    """``(publisher, message)`` of one foreign message."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from std_msgs.msg import String
    kind = draw(st.sampled_from(["command", "command_json", "map", "scan", "grid_layout", "image", "diagnostics",
                                 "recorder"]))
    layer = draw(st.integers(0, LAYERS + 1))
    if kind == "command":
        return "command", String(data=draw(st.text(max_size=60)))
    if kind == "command_json":
        fields = {"command": draw(st.sampled_from(["start", "grant", "republish", "stop"])), "job_id": JOB,
                  "layers": draw(st.sampled_from([LAYERS, 1, 3])), "grant": draw(st.integers(0, LAYERS)),
                  "seq": draw(st.integers(0, 10**6)), "increment_nm": 150.0, "run_to_run": False}
        if draw(st.booleans()):
            fields["auth"] = draw(HEX)
        return "command", String(data=json.dumps(fields))
    if kind in ("map", "scan"):
        msg = ri.grid_to_msg(draw(grids()), JOB, layer)
        if draw(st.booleans()):
            msg.layout.dim[0].label += f";auth={draw(HEX) or '0'}"
        return kind, msg
    if kind == "grid_layout":
        msg = ri.grid_to_msg(np.full(GRID, 150.0, np.float32), JOB, layer)
        dim = msg.layout.dim[draw(st.integers(0, 2))]
        dim.size, dim.stride = draw(st.integers(0, 1000)), draw(st.integers(0, 1000))
        return draw(st.sampled_from(["map", "scan"])), msg
    if kind == "image":
        return "image", ri.scan_image(draw(grids()))
    if kind == "diagnostics":
        name = draw(st.sampled_from(["printer/layer", "controller/update", "printer/ready", "controller/ready",
                                     "printer/input", "supervisor/summary"]))
        values = {"job": JOB, "layer": str(layer), "model_uncertainty": repr(draw(st.floats(allow_nan=True))),
                  "update_ms": "0.5", "topography_scan": "9", "topography_image": "9", "diagnostics": "9",
                  "pulse_width_map": "9"}
        if draw(st.booleans()):
            values["auth"] = draw(HEX)
        status = DiagnosticStatus(level=bytes([draw(st.sampled_from([0, 1, 2]))]), name=name, message="forged",
                                  hardware_id=draw(st.sampled_from(["/", "/printer_node", "/other"])),
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        return "diagnostics", DiagnosticArray(status=[status])
    claims = {topic: [[draw(st.integers(0, 2**62)), draw(st.integers(0, 10**6))]]
              for topic in ("/topography_scan", "/topography_image", "/pulse_width_map", "/diagnostics")}
    fields = {"seq": 1, "messages": 1, "recorded": claims}
    if draw(st.booleans()):
        fields["auth"] = draw(HEX)
    return "recorder", String(data=json.dumps(fields) if draw(st.booleans()) else draw(st.text(max_size=40)))


def test_foreign_publishers_never_change_the_job(ros_domain, ros_env, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    bag, job_seed = tmp_path / "bag", 12
    sent: dict[str, int] = {}
    with probe() as p:
        ri = p.ri
        pubs = {"command": p.command_pub, "map": p.map_pub, "scan": p.scan_pub,
                "image": p.node.create_publisher(Image, ri.TOPOGRAPHY_IMAGE, ri.data_qos()),
                "diagnostics": p.node.create_publisher(DiagnosticArray, ri.DIAGNOSTICS, ri.data_qos()),
                "recorder": p.node.create_publisher(String, ri.RECORDER_STATUS, ri.data_qos())}

        forged = [0]

        def forge_every_layer() -> None:
            forged[0] += 1
            for layer in range(LAYERS + 1):      # plausible scans and maps of every layer: the job's own label
                p.scan_pub.publish(ri.grid_to_msg(np.full(GRID, 150.0 * layer, np.float32), JOB, layer))
                p.map_pub.publish(ri.grid_to_msg(np.full(GRID, 700.0, np.float32), JOB, layer))

        @seed(FAULT_SEED)
        @settings(max_examples=EXAMPLES, phases=[Phase.generate], deadline=None, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(batch=st.lists(foreign_message(ri), min_size=1, max_size=6))
        def fuzz(batch) -> None:
            """One hypothesis example: a few foreign messages into the running cell."""
            for kind, msg in batch:
                pubs[kind].publish(msg)
                sent[kind] = sent.get(kind, 0) + 1
            forge_every_layer()
            p.spin_for(0.02)

        # the flood loads the box (and the recorder): layers get 6 s, not cell_args' 2 s, before a re-publication
        run = CellRun(ros_env, *cell_args(bag, LAYERS, job_seed, "--pace", "0.4", "--job-id", JOB,
                                          "--layer-timeout", "6"))
        try:
            p.spin_until(lambda: bool(run.layers_seen) or run.proc.poll() is not None, 90, "the first layer")
            # one forgery of every layer on its own first: the nodes log at most 10 refusals a second (Throttle),
            # and in the fuzz the other refusals may take every slot, so the unsigned ones would go unlogged
            p.wait_matched(p.map_pub, 3)           # the printer, the supervisor and the recorder
            p.wait_matched(p.scan_pub, 3)          # the controller, the supervisor and the recorder
            forge_every_layer()
            fuzz()
            # then, until the job ends, plausible forgeries of every layer again as soon as a layer is reported
            # (the next layer's wait starts then) and every FORGE_S in between: the forgeries follow the job's
            # progress, not the clock (every 50 ms, the flood grew with the time a loaded machine takes per layer)
            forged_at, forged_layers = time.monotonic(), len(run.layers_seen)
            while run.proc.poll() is None:
                if len(run.layers_seen) > forged_layers or time.monotonic() - forged_at >= FORGE_S:
                    forged_at, forged_layers = time.monotonic(), len(run.layers_seen)
                    forge_every_layer()
                p.spin_for(0.05)
            code = run.wait(timeout=180)
        finally:
            run.kill()
    print(f"foreign messages sent while the job ran: {sent} (+ forged scans and maps of every layer "
          f"{forged[0]} times over); job layers seen during the fuzz: {run.layers_seen}")
    assert code == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    assert "restarting it" not in run.stderr, run.stderr        # no node died
    assert_job_equals_simulation(bag, LAYERS, job_seed)
    assert "not signed with this cell's key" in run.stderr + run.stdout
    record = merged_record(bag, "")
    assert record.foreign > 0, "no foreign message reached the bag: the fuzz did not run against the cell"
    summary = json.loads((bag / "cell" / "summary.json").read_text())
    assert summary["outcome"] == "done"
    recorded = [m.as_dict() for m in record.metrics()]
    assert [m["layer_error"] for m in summary["metrics"]] == [m["layer_error"] for m in recorded]
    assert [m["model_uncertainty"] for m in summary["metrics"]] == [m["model_uncertainty"] for m in recorded]
    print(f"{record.foreign} foreign messages in the bag, all left out; summary = bag metrics; "
          f"{time.strftime('%H:%M:%S')}")
