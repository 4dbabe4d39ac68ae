"""Reference bags: read with rosbags, metrics equal ``simulate``; recorded data replayed into fresh nodes."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from msg_tools.bag_reader import read_bag
from ros_cell_helpers import REPO, node_cmd, probe, procs, read_with_rosbags, rosbags_grid  # noqa: F401
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import simulate
from silc_ros.model.plant import PrinterConfig
from silc_ros.ros import interface as ri
from silc_ros.ros.bag_record import read_cell_bag

BAGS = {"test2": REPO / "bags" / "test2_seed0", "test4": REPO / "bags" / "test4_seed0"}
FIELDS = ("layer_error", "total_error", "roughness_nm", "model_uncertainty")
STALE = "reference bag does not match the current core model; after a deliberate plant/law change run " \
        "`python bags/regenerate.py` and commit the new bags"


@pytest.mark.parametrize("test", sorted(BAGS))
def test_reference_bag_decodes_and_matches_simulate(test):
    bag = BAGS[test]
    messages = read_with_rosbags(bag)
    assert len(messages) > 100
    scans = [rosbags_grid(m) for topic, _, m in messages if topic == "/topography_scan"]
    maps = [rosbags_grid(m) for topic, _, m in messages if topic == "/pulse_width_map"]
    assert [s[1] for s in scans] == list(range(26)) and [m[1] for m in maps] == list(range(1, 26))
    assert sum(f.stat().st_size for f in bag.iterdir()) < 3e6
    record = read_cell_bag(bag)
    assert record.layers == 25 and record.job_id == f"ref-{test}-seed0"
    config = PrinterConfig(rows=record.printer_config["rows"], cols=record.printer_config["cols"], seed=record.seed)
    sim = simulate(preset(test), config, 25, keep_maps=True)
    metrics = record.metrics()
    for name in FIELDS:
        np.testing.assert_allclose([getattr(m, name) for m in metrics], sim.series(name), rtol=1e-5,
                                   err_msg=f"{name}: {STALE}")
    for layer in range(1, 26):
        np.testing.assert_array_equal(record.maps[layer], sim.pulse_widths_us[layer - 1], err_msg=STALE)


def _raw(bag: Path, suffix: str) -> dict[int, bytes]:
    """Serialized messages of a cell topic by layer (first occurrence)."""
    from msg_tools.bag_reader import deserialize
    out: dict[int, bytes] = {}
    for message in read_bag(bag, topics=[f"/{suffix}"]):
        out.setdefault(ri.msg_to_grid(deserialize(message)).layer, message.data)
    return out


def test_recorded_scans_into_fresh_controller_reproduce_maps(procs, ros_domain, ros_env):  # noqa: F811
    bag = BAGS["test4"]
    record = read_cell_bag(bag)
    scans = _raw(bag, ri.TOPOGRAPHY_SCAN)
    ctl = procs.start(node_cmd("controller_node", "-p", "preset:=test4", "-p", f"job_id:={record.job_id}",
                               "-p", "layers:=25"), ros_env)
    with probe() as p:
        p.wait_matched(p.scan_pub)
        # the substrate scan until the layer-1 map comes back (duplicates are answered with the same map)
        p.retry_until(lambda: p.scan_pub.publish(scans[0]), lambda: p.maps, "layer-1 map")
        for layer in range(1, 26):
            p.scan_pub.publish(scans[layer])
            if layer < 25:
                p.spin_until(lambda n=layer + 1: any(m.layer == n for m in p.maps), 30, f"map {layer + 1}")
        p.spin_until(lambda: any(s.name == ri.DIAG_CONTROLLER_UPDATE and s.integer("layer") == 25
                                 for s in p.statuses), 30, "last update")
        replayed = {}
        for m in p.maps:
            if m.layer in replayed:
                np.testing.assert_array_equal(replayed[m.layer], m.array)
            replayed.setdefault(m.layer, m.array)
        assert sorted(replayed) == list(range(1, 26))   # none beyond the job's 25 layers
        for layer, array in replayed.items():
            np.testing.assert_array_equal(array, record.maps[layer], err_msg=f"map {layer}")
        assert ctl.poll() is None


def test_recorded_maps_into_fresh_printer_reproduce_scans(procs, ros_domain, ros_env):  # noqa: F811
    bag = BAGS["test4"]
    record = read_cell_bag(bag)
    maps = _raw(bag, ri.PULSE_WIDTH_MAP)
    printer = procs.start(node_cmd("printer_node", "-p", f"seed:={record.seed}", "-p", f"job_id:={record.job_id}",
                                   "-p", "layers:=25"), ros_env)
    with probe() as p:
        p.wait_matched(p.map_pub)
        p.wait_matched(p.command_pub)
        p.retry_until(lambda: p.command("republish", record.job_id, 25, grant=25), lambda: p.scans, "substrate scan")
        for layer in range(1, 26):
            p.map_pub.publish(maps[layer])
            p.spin_until(lambda n=layer: any(s.layer == n for s in p.scans), 30, f"scan {layer}")
        replayed = {s.layer: s.array for s in reversed(p.scans)}
        assert sorted(replayed) == list(range(26))
        for layer, array in replayed.items():
            np.testing.assert_array_equal(array, record.scans[layer], err_msg=f"scan {layer}: {STALE}")
        # every layer's diagnostic, not 25 of them: a layer's status can arrive twice (periodic republish)
        p.spin_until(lambda: {s.integer("layer") for s in p.statuses if s.name == ri.DIAG_PRINTER_LAYER}
                     >= set(range(1, 26)), 30, "diagnostics")
        uncertainty = {s.integer("layer"): s.number("model_uncertainty") for s in p.statuses
                       if s.name == ri.DIAG_PRINTER_LAYER}
        assert uncertainty == record.model_uncertainty
        assert printer.poll() is None
