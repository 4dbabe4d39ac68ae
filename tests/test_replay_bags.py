"""Reference bags: read with rosbags, metrics equal ``simulate``; replays of their nodes (``silc-cell replay``).

``bags/`` holds the bags of this version (job metadata in ``custom_data``, the ``job_reference``
topic); ``tests/data/old_bags/`` the ones the previous version recorded (neither), which the
replay must still handle.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cell_bags import read_with_rosbags, rosbags_grid
from cell_processes import REPO, cell_cmd
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import simulate
from silc_ros.model.plant import PrinterConfig
from silc_ros.ros.bag_record import read_cell_bag
from silc_ros.ros.replay import ReplayError, plan_replay
from silc_ros.testing import assert_bag_replays

BAGS = {"test2": REPO / "bags" / "test2_seed0", "test4": REPO / "bags" / "test4_seed0"}
OLD_BAGS = {"test2": REPO / "tests" / "data" / "old_bags" / "test2_seed0",
            "test4": REPO / "tests" / "data" / "old_bags" / "test4_seed0"}
FIELDS = ("layer_error", "total_error", "roughness_nm", "model_uncertainty")
STALE = "reference bag does not match the current core model; after a deliberate plant/law change run " \
        "`python bags/regenerate.py` and commit the new bags"


@pytest.mark.parametrize("bag", [BAGS["test2"], BAGS["test4"], OLD_BAGS["test2"], OLD_BAGS["test4"]],
                         ids=["test2", "test4", "old-test2", "old-test4"])
def test_reference_bag_decodes_and_matches_simulate(bag):
    test = bag.name.split("_")[0]
    messages = read_with_rosbags(bag)
    assert len(messages) > 100
    scans = [rosbags_grid(m) for topic, _, m in messages if topic == "/topography_scan"]
    maps = [rosbags_grid(m) for topic, _, m in messages if topic == "/pulse_width_map"]
    assert [s[1] for s in scans] == list(range(26)) and [m[1] for m in maps] == list(range(1, 26))
    assert sum(f.stat().st_size for f in bag.iterdir()) < 3e6
    record = read_cell_bag(bag)
    assert record.layers == 25 and record.job_id == f"ref-{test}-seed0"
    if bag in BAGS.values():     # this version's bags know their job by themselves
        assert record.custom_data["job_id"] == record.job_id and record.custom_data["test"] == test
        assert record.custom_data["controller_params"].endswith(f"-p preset:={test}")
        assert [t for t, _, _ in messages].count("/job_reference") == 1 and record.reference is not None
    else:
        assert record.custom_data == {} and record.reference is None
    config = PrinterConfig(rows=record.printer_config["rows"], cols=record.printer_config["cols"], seed=record.seed)
    sim = simulate(preset(test), config, 25, keep_maps=True)
    metrics = record.metrics()
    for name in FIELDS:
        np.testing.assert_allclose([getattr(m, name) for m in metrics], sim.series(name), rtol=1e-5,
                                   err_msg=f"{name}: {STALE}")
    for layer in range(1, 26):
        np.testing.assert_array_equal(record.maps[layer], sim.pulse_widths_us[layer - 1], err_msg=STALE)


def test_recorded_scans_into_a_fresh_controller_reproduce_the_maps(ros_domain):
    result = assert_bag_replays(BAGS["test4"], "controller")
    assert [c.layer for c in result.layers] == list(range(1, 26))
    assert all(c.max_abs_diff == 0 for c in result.layers)


def test_recorded_maps_into_a_fresh_printer_reproduce_the_scans(ros_domain):
    result = assert_bag_replays(BAGS["test2"], "printer")
    assert [c.layer for c in result.layers] == list(range(26)) and all(c.max_abs_diff == 0 for c in result.layers)


def test_bags_of_the_previous_version_replay(ros_domain):
    """The printer's configuration is in every bag; the law of an old bag is given."""
    assert_bag_replays(OLD_BAGS["test4"], "printer")
    assert_bag_replays(OLD_BAGS["test2"], "controller", law=["preset:=test2"])


@pytest.mark.process
def test_a_bag_that_does_not_record_its_law_is_refused_with_one_line():
    with pytest.raises(ReplayError, match="records no controller configuration .* give the law as silc-cell "
                                          "takes it, e.g. --test 4"):
        plan_replay(OLD_BAGS["test2"], "controller")
    proc = subprocess.run(cell_cmd("replay", str(OLD_BAGS["test2"])), cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("silc-cell replay: ") and "Traceback" not in proc.stderr


def test_replay_with_another_law_fails_at_the_first_diverging_layer(ros_env):
    """Test 4's law on test 2's scans: map 1 (the pre-print) agrees, map 2 is the first to differ."""
    proc = subprocess.run(cell_cmd("replay", str(OLD_BAGS["test2"]), "--test", "4", "--tol", "1e-3"), cwd=REPO,
                          env=ros_env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines() if line.split()[:1] and line.split()[0].isdigit()]
    assert [int(r[0]) for r in rows] == list(range(1, 26))
    assert rows[0][2] == "ok" and float(rows[0][1]) == 0.0
    assert all(r[2] == "DIFFERS" and float(r[1]) > 1e-3 for r in rows[1:])
    assert proc.stdout.splitlines()[-1].startswith("FAIL: 24 of 25 pulse-width maps")
    assert proc.stdout.splitlines()[-1].endswith("first diverging layer: 2")


def test_replay_of_a_namespaced_job_directory(ros_env, tmp_path):
    bag = tmp_path / "cell1"
    job = subprocess.run(cell_cmd("--test", "2", "--grid", "24x24", "--layers", "6", "--seed", "5", "--namespace",
                                  "cell1", "--bag", str(bag), "--no-report"), cwd=REPO, env=ros_env,
                         capture_output=True, text=True, timeout=180)
    assert job.returncode == 0, job.stdout + job.stderr
    for node, what in (("controller", "pulse-width maps (layers 1..6)"), ("printer", "scans (layers 0..6)")):
        proc = subprocess.run([sys.executable, "-m", "silc_ros.cli.cell", "replay", str(bag), "--node", node,
                               "--namespace", "cell1"], cwd=REPO, env=ros_env, capture_output=True, text=True,
                              timeout=180)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert f"OK: all {7 if node == 'printer' else 6} {what}" in proc.stdout
